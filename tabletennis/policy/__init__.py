"""The policy layer: stimulus features and the gating network over the primitives."""
