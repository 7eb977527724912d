"""What a recording file holds: its format marker, its timelines and its entity paths.

Timelines: ``episode`` (sequence: the episode's index) and ``sim_time`` (duration). ``sim_time``
runs on across the episodes of a recording: episode ``k`` starts at ``k * span`` where ``span`` is
the longest episode rounded up to a whole second, so scrubbing ``sim_time`` plays the episodes one
after another and the ``episode`` timeline jumps between them. The times stored in the summary
(hit times) are seconds since the episode's launch.

Entities (all poses in the world frame; quaternions are xyzw in Rerun, wxyz in MuJoCo):

- ``world/table/<geom>``, ``world/net/<geom>``, ``world/scene/<geom>``: static geometry.
- ``world/arm/<body>`` and ``world/paddle``: a ``Transform3D`` per kept frame, with the body's
  geoms below it as static shapes in the body frame.
- ``world/ball``: ``Points3D`` per kept frame; ``world/ball/trail``: the episode's whole path.
- ``events``: ``TextLog``; ``gating/probabilities``: ``BarChart``; ``episodes``: one row per
  episode of machine-readable values (label, hit time, landing point, primitive, ...) that
  ``tabletennis.io.recording.reader.summarize_recording`` reads back; ``recording``: static
  format marker.
"""

#: Format marker and version stored in every recording (entity ``recording``).
FORMAT = "tabletennis-recording"
FORMAT_VERSION = 1
APPLICATION_ID = "tabletennis"

SIM_TIME = "sim_time"
EPISODE = "episode"

ENTITY_INFO = "recording"
ENTITY_EPISODES = "episodes"
ENTITY_EVENTS = "events"
ENTITY_GATING = "gating/probabilities"
ENTITY_BALL = "world/ball"
ENTITY_TRAIL = "world/ball/trail"
ENTITY_PADDLE = "world/paddle"
ENTITY_ARM = "world/arm"
