"""The stimulus layer: the launcher (serves, real rally balls) and the hitting-plane prediction."""
