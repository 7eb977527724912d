"""The physics layer: the MuJoCo scene, the ball's physics and the batched simulator.

The scene and its arm, the physics profiles of the ball's air and table contact, the ball's
flight model and paddle response, the outcome rules and the batched simulator
(``mujoco.rollout``). It knows balls and arm motions, not stimuli, primitives or policies.
"""
