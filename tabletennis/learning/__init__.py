"""The learning layer: training the gating network, its configuration and checkpoints.

One nested configuration per learner, the training loop that plays episodes and updates the
gating, and the checkpoints that let a killed run resume.
"""
