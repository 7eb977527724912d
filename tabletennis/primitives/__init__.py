"""The primitives layer: striking DMPs, kinematics, aiming, stroke plans and the library."""
