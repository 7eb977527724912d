"""The environments layer: the simulator as dm_control and Gymnasium environments.

``control`` is a dm_control ``Environment`` of the whole scene; ``gym`` registers the
Gymnasium environments of primitive selection and of striking.
"""
