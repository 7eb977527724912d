"""Outcome labels of table-tennis episodes from contact sensors, vectorised over a batch.

An episode is labelled from the ordered sequence of the ball's contacts (docs/outcomes.md), read
from the contact sensors of the scene at every physics step (``found`` counts, row ``t`` of
sensordata is the state at time ``t * timestep``):

- The *bounce* is the ball's first contact with the table, the net or the floor; the *hit* is
  the first touch of the blade's face. A hit is legal when the bounce is on the robot's half
  (``table_own``) and the hit comes after it and before the ball's next contact.
- ``MISS``: no legal hit (the paddle never touched the ball, or touched it only after the ball's
  second contact, i.e. too late).
- ``INVALID``: the paddle touched the ball before the bounce (a volley, against the rules), or
  the caller flags the episode (the simulation became unstable, or the stroke broke joint or
  velocity limits).
- After a legal hit, the *landing* is the ball's first later contact with a table half or the
  floor (net contacts on the way are noted, not landings):
  ``RETURNED`` (reward 1) when it lands on the opponent's half (touching the net on the way is
  allowed); otherwise ``NET`` when it touched the net (it ends on the net or falls back),
  ``OWN_HALF`` when it lands on the robot's half, ``OUT`` when it lands on the floor, and
  ``TIMEOUT`` when the horizon ends first.
- ``DOUBLE_TOUCH``: the paddle touches the ball again after the hit and before the landing.
  Touches closer than ``merge_gap`` seconds count as one (a stiff contact can flicker).
- ``ARM_COLLISION``: the arm or the paddle touches the table or the net at any time.
- ``ROBOT_TOUCH``: the ball touches the robot anywhere but the blade's face (a link, the hand,
  the handle, the blade's rim, the pedestal) before its label is final, i.e. at or before the
  step from which no later contact can change it (the landing or second touch after a legal
  hit; the step that made a legal hit impossible). A touch after that changes nothing (a
  returned ball that then hits the robot is still ``RETURNED``; a volley stays ``INVALID``).
  The blade's touches are told apart by their contact normal at the touch's first step: the
  face's lies within ``FACE_ANGLE`` of the blade's axis, the rim's does not; a touch
  (contacts closer than ``merge_gap``) is the face's or the rim's as a whole. Only the face's
  touches are hits (``hit_time``, double touches).

Precedence: ``INVALID`` (flagged or unstable) > ``ARM_COLLISION`` > ``ROBOT_TOUCH`` > a volley's
``INVALID`` > ``DOUBLE_TOUCH`` > the rest (docs/outcomes.md). Every episode also carries the
landing point (ball position at the landing, NaN without a landing after a hit), the hit time
(of the first touch of the face, NaN without one) and the minimum ball-blade distance (>= 0).
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence

import mujoco
import numpy as np

from tabletennis.physics.constants import TIMESTEP


class Outcome(enum.IntEnum):
    """The outcome of an episode; only ``RETURNED`` earns reward 1."""

    RETURNED = 0
    MISS = 1
    NET = 2
    OUT = 3
    OWN_HALF = 4
    DOUBLE_TOUCH = 5
    ARM_COLLISION = 6
    INVALID = 7
    TIMEOUT = 8
    ROBOT_TOUCH = 9


#: The contact sensors of the scenes, by channel (see assets/tabletennis/*.xml).
CONTACT_SENSORS = (
    "ball_paddle",
    "ball_own",
    "ball_opponent",
    "ball_net",
    "ball_floor",
    "arm_table",
    "arm_net",
    "ball_robot",
)
BALL_POSITION_SENSOR = "ball_pos"
PADDLE_DISTANCE_SENSOR = "ball_paddle_distance"
PADDLE_AXIS_SENSOR = "paddle_axis"
CLOCK_SENSOR = "clock"
#: A blade touch is the face's when its contact normal is within this angle (rad) of the blade's
#: axis at the touch's first step, the rim's otherwise. A sphere on the flat face has its normal
#: along the axis (0); on the rounded edge the normal turns towards the radial direction, and at
#: 45 degrees the ball's centre is already 14 mm beyond the face's rim (ball radius 20 mm).
FACE_ANGLE = np.pi / 4


@dataclasses.dataclass(frozen=True)
class EpisodeOutcomes:
    """The outcomes of a batch of N episodes.

    Attributes:
        label: (N,) int, values of ``Outcome``.
        landing_point: (N, 3) ball position at the landing after a legal hit (NaN otherwise).
        hit_time: (N,) seconds after launch of the first paddle touch (NaN without one).
        min_paddle_distance: (N,) minimum ball-blade distance over the episode (m, >= 0).
    """

    label: np.ndarray
    landing_point: np.ndarray
    hit_time: np.ndarray
    min_paddle_distance: np.ndarray

    def __len__(self) -> int:
        return int(self.label.shape[0])

    @property
    def reward(self) -> np.ndarray:
        """(N,) float: 1 for ``RETURNED``, else 0."""
        return (self.label == Outcome.RETURNED).astype(float)

    def counts(self) -> dict[str, int]:
        """The number of episodes per label, every label included (zeros too)."""
        counts = np.bincount(self.label, minlength=len(Outcome))
        return {outcome.name: int(counts[outcome]) for outcome in Outcome}

    def subset(self, idx: np.ndarray | Sequence[int] | slice) -> EpisodeOutcomes:
        """The outcomes of the episodes ``idx`` (an index array, a mask or a slice)."""
        return EpisodeOutcomes(
            label=self.label[idx],
            landing_point=self.landing_point[idx],
            hit_time=self.hit_time[idx],
            min_paddle_distance=self.min_paddle_distance[idx],
        )

    @classmethod
    def concatenate(cls, parts: Sequence[EpisodeOutcomes]) -> EpisodeOutcomes:
        """Join the outcomes of several batches, in order."""
        if not parts:
            return cls.empty()
        return cls(
            label=np.concatenate([p.label for p in parts]),
            landing_point=np.concatenate([p.landing_point for p in parts]),
            hit_time=np.concatenate([p.hit_time for p in parts]),
            min_paddle_distance=np.concatenate([p.min_paddle_distance for p in parts]),
        )

    @classmethod
    def empty(cls) -> EpisodeOutcomes:
        """Outcomes of zero episodes."""
        return cls(
            label=np.zeros(0, dtype=np.int64),
            landing_point=np.zeros((0, 3)),
            hit_time=np.zeros(0),
            min_paddle_distance=np.zeros(0),
        )


@dataclasses.dataclass(frozen=True)
class BallContacts:
    """The ball's contacts in a batch of N episodes at each of T steps (bool or contact counts).

    Attributes:
        paddle: (N, T) ball-blade contact.
        own: (N, T) ball-robot's-half contact.
        opponent: (N, T) ball-opponent's-half contact.
        net: (N, T) ball-net contact.
        floor: (N, T) ball-floor contact.
        robot: (N, T) ball contact with any part of the robot but the blade (None: none).
        face: (N, T) whether the blade contact's normal is the face's (``FACE_ANGLE``) at
            every step (None: every blade contact is the face's).
    """

    paddle: np.ndarray
    own: np.ndarray
    opponent: np.ndarray
    net: np.ndarray
    floor: np.ndarray
    robot: np.ndarray | None = None
    face: np.ndarray | None = None

    def as_bool(self) -> BallContacts:
        """The same contacts as bool arrays (a count above 0 is a contact)."""
        paddle, own, opponent, net, floor = (
            np.asarray(a) > 0 for a in (self.paddle, self.own, self.opponent, self.net, self.floor)
        )
        robot = None if self.robot is None else np.asarray(self.robot) > 0
        face = None if self.face is None else np.asarray(self.face) > 0
        return BallContacts(paddle, own, opponent, net, floor, robot=robot, face=face)


def _onsets(contact: np.ndarray, gap: int) -> np.ndarray:
    """Where a touch starts: in contact now and not during the previous ``gap`` steps."""
    if gap == 1:  # not in contact the step before (no running sums needed)
        on = contact.copy()
        on[:, 1:] &= ~contact[:, :-1]
        return on
    c = contact.astype(np.int32)
    n, t = c.shape
    csum = np.zeros((n, t + 1), dtype=np.int32)
    np.cumsum(c, axis=1, out=csum[:, 1:])
    idx = np.arange(t)
    before = csum[:, idx] - csum[:, np.maximum(idx - gap, 0)]
    return contact & (before == 0)


def _first(mask: np.ndarray, after: np.ndarray | None = None) -> np.ndarray:
    """Index of the first True per row (strictly after ``after``), T where there is none."""
    t = mask.shape[1]
    if after is not None:
        mask = mask & (np.arange(t)[None, :] > after[:, None])
    found = mask.any(axis=1)
    return np.where(found, mask.argmax(axis=1), t)


def _events(contacts: BallContacts, timestep: float, merge_gap: float) -> dict[str, np.ndarray]:
    """The ball's events (step indices, T where none yet) from (N, T) bool ``contacts``.

    ``paddle`` are the ball's contacts with the blade, ``face`` (None: all of them) whether the
    contact normal at a step is the face's, ``robot`` (None: none) the ball's contacts with the
    rest of the robot. A blade touch (contacts closer than ``merge_gap`` merged) is the face's
    when its first step is; the rim's touches count with ``robot``.

    Every event at step j depends on the rows up to j only, so on a partly simulated episode
    (rows from some frontier on still False) an event before the frontier is final.
    """
    paddle, robot, face = contacts.paddle, contacts.robot, contacts.face
    own, opponent, net, floor = contacts.own, contacts.opponent, contacts.net, contacts.floor
    for name, a in (("own", own), ("opponent", opponent), ("net", net), ("floor", floor)):
        if a.shape != paddle.shape:
            raise ValueError(f"{name} contacts have shape {a.shape}, expected {paddle.shape}")
    n, t = paddle.shape
    rows = np.arange(n)
    gap = max(1, round(merge_gap / timestep))
    onset = _onsets(paddle, gap)
    if face is None:
        face_touch, rim = onset, np.zeros_like(paddle)
    else:
        # every blade contact belongs to the touch that began last at or before it
        began = np.maximum.accumulate(np.where(onset, np.arange(t)[None, :], -1), axis=1)
        from_face = face[rows[:, None], np.maximum(began, 0)] & (began >= 0)
        face_touch, rim = onset & from_face, paddle & ~from_face
    touched = rim if robot is None else rim | robot
    own_on, opp_on, net_on, floor_on = (_onsets(a, 1) for a in (own, opponent, net, floor))
    ball_event = own_on | opp_on | net_on | floor_on
    first_event = _first(ball_event)
    second_event = _first(ball_event, first_event)
    bounced_own = (first_event < t) & own_on[rows, np.minimum(first_event, t - 1)]
    hit = _first(face_touch)
    legal = bounced_own & (hit > first_event) & (hit < second_event)
    hit_at = np.where(legal, hit, t)
    landing = _first(own_on | opp_on | floor_on, hit_at)
    second_touch = _first(face_touch, hit_at)
    # the step from which the ball's label is final: no legal hit can come any more (the
    # first contact was not the own half, the second came without a hit between, the face
    # touched at or before the bounce), or after a legal hit it landed or was touched again
    no_hit = np.minimum.reduce(
        [
            np.where(bounced_own, t, first_event),
            np.where((hit > first_event) & (hit < second_event), t, second_event),
            np.where(hit <= first_event, hit, t),
        ]
    )
    final = np.where(legal, np.minimum(landing, second_touch), no_hit)
    robot_touch = _first(touched)
    return {
        "own_on": own_on,
        "opp_on": opp_on,
        "net_on": net_on,
        "floor_on": floor_on,
        "first_event": first_event,
        "second_event": second_event,
        "bounced_own": bounced_own,
        "hit": hit,
        "volley": hit < first_event,
        "legal": legal,
        "hit_at": hit_at,
        "landing": landing,
        "second_touch": second_touch,
        "final": final,
        "robot_touch": (robot_touch < t) & (robot_touch <= final),
        "robot_first": robot_touch,
    }


def ball_decided(
    contacts: BallContacts,
    frontier: np.ndarray,
    *,
    timestep: float = TIMESTEP,
    merge_gap: float = 0.005,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whether the ball's part of each label is final, from the rows simulated so far.

    Args:
        contacts: the ball's (N, T) contacts, simulated for the rows before ``frontier``
            (later rows False), as ``label_outcomes`` takes them.
        frontier: (N,) the first row not yet simulated.
        timestep: seconds per step.
        merge_gap: as in ``label_outcomes``.

    Returns:
        ``(decided, hit_legal, by_touch)``: (N,) bool, no later contact can change the label
        (apart from arm collisions, which the caller follows); (N,) bool, a legal hit is known
        (its landing may still be to come); (N,) bool, decided only by a touch of the robot
        (``ROBOT_TOUCH``: the ball may still be near the blade, whose distance goes on).
    """
    ev = _events(contacts.as_bool(), timestep, merge_gap)
    f = np.asarray(frontier)
    # final: the ball's label was decided, or it touched the robot (then or after: unchanged)
    final = ev["final"] < f
    touched = ev["robot_first"] < f
    return final | touched, ev["legal"] & (ev["hit"] < f), touched & ~final


def label_outcomes(
    contacts: BallContacts,
    arm: np.ndarray,
    ball_position: np.ndarray,
    paddle_distance: np.ndarray,
    *,
    timestep: float = TIMESTEP,
    invalid: np.ndarray | None = None,
    merge_gap: float = 0.005,
) -> EpisodeOutcomes:
    """Label a batch of episodes from their per-step contacts (module docstring: the rules).

    Args:
        contacts: the ball's (N, T) contacts at every step.
        arm: (N, T) contact of the arm or paddle with the table or the net.
        ball_position: (N, T, 3) ball position at every step.
        paddle_distance: (N, T) ball-blade distance at every step.
        timestep: seconds per step (row t is at time t * timestep).
        invalid: (N,) bool, episodes to label ``INVALID`` regardless (unstable, limits).
        merge_gap: touches of the paddle closer than this (s) count as one.

    Returns:
        The outcomes of the N episodes.
    """
    contacts = contacts.as_bool()
    arm = np.asarray(arm) > 0
    n, t = contacts.paddle.shape
    ev = _events(contacts, timestep, merge_gap)
    rows = np.arange(n)
    own_on, opp_on, floor_on = ev["own_on"], ev["opp_on"], ev["floor_on"]
    volley, legal, landing = ev["volley"], ev["legal"], ev["landing"]
    hit, second_touch, touched = ev["hit"], ev["second_touch"], ev["robot_touch"]
    landed = legal & (landing < t)
    land_idx = np.minimum(landing, t - 1)
    steps = np.arange(t)[None, :]
    net_after_hit = (
        ev["net_on"] & (steps > ev["hit_at"][:, None]) & (steps < landing[:, None])
    ).any(axis=1)

    label = np.full(n, Outcome.MISS, dtype=np.int64)
    label[legal] = Outcome.TIMEOUT
    label[legal & net_after_hit] = Outcome.NET
    label[landed & floor_on[rows, land_idx] & ~net_after_hit] = Outcome.OUT
    label[landed & own_on[rows, land_idx] & ~net_after_hit] = Outcome.OWN_HALF
    label[landed & opp_on[rows, land_idx]] = Outcome.RETURNED
    label[legal & (second_touch < landing)] = Outcome.DOUBLE_TOUCH
    label[touched] = Outcome.ROBOT_TOUCH
    label[arm.any(axis=1)] = Outcome.ARM_COLLISION
    label[volley & ~touched] = Outcome.INVALID
    if invalid is not None:
        label[np.asarray(invalid, dtype=bool)] = Outcome.INVALID

    landing_point = np.full((n, 3), np.nan)
    landing_point[landed] = ball_position[rows[landed], land_idx[landed]]
    hit_time = np.where(hit < t, hit * timestep, np.nan)
    min_distance = np.maximum(np.min(paddle_distance, axis=1), 0.0)
    return EpisodeOutcomes(label, landing_point, hit_time, min_distance)


@dataclasses.dataclass(frozen=True)
class SensorLayout:
    """Where the labeller's sensors sit in a model's sensordata (columns)."""

    contacts: dict[str, int]
    ball_position: slice
    paddle_distance: int | None
    clock: int
    paddle_axis: slice | None = None

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> SensorLayout:
        """Find the sensors by name; a scene without a paddle has no paddle channels."""

        def adr(name: str) -> int | None:
            sensor_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
            return None if sensor_id < 0 else int(model.sensor_adr[sensor_id])

        contacts = {name: adr(name) for name in CONTACT_SENSORS}
        pos = adr(BALL_POSITION_SENSOR)
        clock = adr(CLOCK_SENSOR)
        axis = adr(PADDLE_AXIS_SENSOR)
        if pos is None or clock is None:
            raise ValueError("the model lacks the ball_pos or clock sensor")
        paddle = contacts["ball_paddle"]
        if paddle is not None and axis is not None:
            sensor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "ball_paddle")
            if model.sensor_dim[sensor] != 4:
                raise ValueError("the ball_paddle sensor must report data='found normal', num=1")
        return cls(
            contacts={k: v for k, v in contacts.items() if v is not None},
            ball_position=slice(pos, pos + 3),
            paddle_distance=adr(PADDLE_DISTANCE_SENSOR),
            clock=clock,
            paddle_axis=None if axis is None or paddle is None else slice(axis, axis + 3),
        )

    def channel(self, sensordata: np.ndarray, name: str) -> np.ndarray:
        """The (N, T) contact counts of one channel (zeros where the model lacks it)."""
        if name in self.contacts:
            return sensordata[..., self.contacts[name]]
        return np.zeros(sensordata.shape[:-1])

    def robot_contacts(self, sensordata: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ball's robot contacts: elsewhere than the blade, and the blade's face or rim.

        Returns ``(robot, face)``: (N, T) bool, the ball touches the robot elsewhere than the
        blade, and the blade contact's normal is within ``FACE_ANGLE`` of the blade's axis.
        Without the sensors (a scene without a robot) there are no robot contacts and every
        blade contact is the face's.
        """
        shape = sensordata.shape[:-1]
        blade = self.channel(sensordata, "ball_paddle")
        robot = (self.channel(sensordata, "ball_robot") - blade) > 0
        if self.paddle_axis is None:
            return robot, np.ones(shape, dtype=bool)
        at = self.contacts["ball_paddle"]
        normal = sensordata[..., at + 1 : at + 4]
        axis = sensordata[..., self.paddle_axis]
        along = np.abs(np.einsum("...i,...i->...", normal, axis))
        return robot, along >= np.cos(FACE_ANGLE)


def unstable_episodes(
    layout: SensorLayout, sensordata: np.ndarray, timestep: float = TIMESTEP
) -> np.ndarray:
    """(N,) bool: episodes whose simulation went bad.

    MuJoCo resets the data (time back to 0) when the state blows up (``mjWARN_BADQACC``); the
    clock sensor then disagrees with the step count. Non-finite sensor values also count.
    """
    t = sensordata.shape[1]
    clock = sensordata[..., layout.clock]
    expected = clock[:, :1] + np.arange(t)[None, :] * timestep
    bad_clock = np.abs(clock - expected).max(axis=1) > 0.5 * timestep
    return bad_clock | ~np.isfinite(sensordata).all(axis=(1, 2))


def label_sensordata(
    layout: SensorLayout,
    sensordata: np.ndarray,
    *,
    timestep: float = TIMESTEP,
    invalid: np.ndarray | None = None,
) -> EpisodeOutcomes:
    """Label episodes from their sensordata, (N, T, nsensordata), unstable ones ``INVALID``."""
    bad = unstable_episodes(layout, sensordata, timestep)
    if invalid is not None:
        bad = bad | np.asarray(invalid, dtype=bool)
    if layout.paddle_distance is None:
        distance = np.full(sensordata.shape[:2], np.inf)
    else:
        distance = sensordata[..., layout.paddle_distance]
    ch = layout.channel
    arm = (ch(sensordata, "arm_table") > 0) | (ch(sensordata, "arm_net") > 0)
    robot, face = layout.robot_contacts(sensordata)
    # Positions of unstable episodes may be garbage; keep the labeller's arithmetic finite.
    position = np.nan_to_num(sensordata[..., layout.ball_position])
    contacts = BallContacts(
        ch(sensordata, "ball_paddle"),
        ch(sensordata, "ball_own"),
        ch(sensordata, "ball_opponent"),
        ch(sensordata, "ball_net"),
        ch(sensordata, "ball_floor"),
        robot=robot,
        face=face,
    )
    return label_outcomes(
        contacts,
        arm,
        position,
        np.nan_to_num(distance, nan=np.inf),
        timestep=timestep,
        invalid=bad,
    )
