"""The io layer: recordings, plots, pictures and videos, written and read back.

Rerun recordings (writer, reader and summary, viewer process), plots and figures, offscreen
pictures and videos. The only layer that imports Rerun.
"""
