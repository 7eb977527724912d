"""Rerun recordings of table-tennis episodes: written headlessly, read back, shown in a viewer.

The only package of the project that imports ``rerun``. A recording is one ``.rrd`` file that
holds, per episode, the static scene (table, net), the arm's links and the paddle as posed
bodies, the ball and its trail, the events (serve, bounces, hit, landing, outcome) as a text log,
and the gating probabilities π(·|s) as a bar chart with the chosen primitive.

Modules:

- :mod:`~tabletennis.io.recording.spec`: format marker, timelines and entity paths.
- :mod:`~tabletennis.io.recording.summary`: what a recording holds, as a reader returns it.
- :mod:`~tabletennis.io.recording.scene`: the model's geometry and body poses as Rerun entities,
  and the default blueprint.
- :mod:`~tabletennis.io.recording.events`: the event log of an episode (pure).
- :mod:`~tabletennis.io.recording.writer`: :func:`~.writer.write_recording`, states simulated
  elsewhere (``tabletennis.runs.episodes.record_episodes`` simulates and calls it).
- :mod:`~tabletennis.io.recording.reader`: :func:`~.reader.summarize_recording`,
  :func:`~.reader.read_episode_paths` and :func:`~.reader.read_events`
  (``rerun.chunk.RrdReader``).
- :mod:`~tabletennis.io.recording.viewer`: the Rerun viewer or web viewer process for a file.
"""
