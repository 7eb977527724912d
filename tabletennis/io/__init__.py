"""The io layer: atomic files, Rerun recordings, plots and offscreen pictures."""
