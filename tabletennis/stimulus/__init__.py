"""The stimulus layer: where incoming balls come from and what the gating sees of them.

The launcher's presets, real rally balls and ball files give balls at launch; a ball-only
rollout predicts their crossing of the hitting plane (``types.Stimulus``), which the gating sees.
"""
