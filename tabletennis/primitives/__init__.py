"""The primitives layer: striking movements and how they are fitted to a ball.

Striking movements as DMPs, the arm's kinematics, the aiming of a return, the stroke plans
that generalise a primitive to a ball, and the primitive library.
"""
