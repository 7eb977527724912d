"""The base layer: errors, defaults, option metadata, atomic files and JSON schema checks.

Everything here depends on the standard library and numpy only, so every other layer (and the
command line's parser, which must start without the simulator) can import it.
"""
