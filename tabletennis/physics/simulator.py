"""Batched episodes in MuJoCo's C rollout, chunked, one thread per core; the mj_step reference.

An episode starts at the model's ``home`` keyframe (the arm at rest at its home posture) with the
ball set to its launch state at t = 0, and runs ``T`` physics steps with the actuator targets
``controls[i, t]`` applied at step t. ``mujoco.rollout`` runs the episodes of a chunk on a
persistent pool of threads, each with its own ``MjData``; outputs go to buffers reused from
chunk to chunk, so memory is bounded by ``chunk_size`` whatever the number of episodes
(``chunk_size * T * (nstate + nsensordata) * 8`` bytes, about 110 MB for 256 episodes of 2.0 s).
Outcomes come from the contact sensors (``tabletennis.physics.outcomes``); an episode whose
simulation blew up (MuJoCo resets the state, the clock sensor jumps) or went non-finite is
``INVALID``.
MuJoCo's warnings about it are caught (``capture_mujoco_warnings``) and returned with the result,
not printed to stderr nor appended to ``MUJOCO_LOG.TXT`` in the working directory.

``run`` simulates every episode's whole horizon in the full scene (the reference, and what
recordings need). ``run_decisive`` gives the same labels (scripts/check_decisive.py measures it)
from only the steps that decide them: the full scene from the stroke's start (the ball's state
there from the prediction's kept ball-only flight) until the arm can no longer touch the ball
or the table, then the ball alone in ``ball_scene`` until the label is final; an episode stops
as soon as it is.

``simulate_reference`` runs the same episodes one step at a time with plain ``mj_step``; it
gives identical outcomes to ``run`` (tests/test_simulator.py checks it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import mujoco
import numpy as np
from mujoco import rollout

from tabletennis.physics import scene
from tabletennis.physics.arm import (
    HOME_QPOS,
    arm_base_position,
    arm_reach,
    blade_centre,
    robot_gap,
)
from tabletennis.physics.balls import FLIGHT_STRIDE, BallFlight, BallStates, initial_ball_states
from tabletennis.physics.constants import BALL_RADIUS, TIMESTEP
from tabletennis.physics.outcomes import (
    EpisodeOutcomes,
    SensorLayout,
    ball_decided,
    label_outcomes,
    label_sensordata,
)
from tabletennis.physics.profiles import PROFILES, get_profile
from tabletennis.physics.runtime import capture_mujoco_warnings, default_threads

#: Controls: an array (N or 1, T, nu), or a function ``(start, stop) -> (stop - start, T, nu)``
#: that builds the controls of a chunk of episodes on demand (bounded memory for huge runs).
Controls = np.ndarray | Callable[[int, int], np.ndarray]

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclasses.dataclass(frozen=True)
class SimulationResult:
    """What a batch of simulated episodes gives.

    Attributes:
        outcomes: the labels and diagnostics of the N episodes.
        states: (N, T', nstate) full physics state (``mjSTATE_FULLPHYSICS``) at ``times``, or
            None unless ``keep_states``.
        times: (T',) seconds after launch of the kept frames: 0, stride, 2 stride, ... steps.
        warnings: MuJoCo's warnings during the run (its episodes that blew up are ``INVALID``).
        steps: physics steps simulated in the full scene and in the ball-only scene, in all.
    """

    outcomes: EpisodeOutcomes
    states: np.ndarray | None
    times: np.ndarray
    warnings: tuple[str, ...] = ()
    steps: tuple[int, int] = (0, 0)


#: Steps of each later segment of a decisive run in the full scene and in the ball scene
#: (``run_decisive``; the first full-scene segment reaches the chunk's earliest clear arm, the
#: first ball-scene one is ``4 *`` its later ones).
DECISIVE_SEGMENTS = (32, 64)
#: The ball flies alone only while its surface stays this far (m) from the planned robot (the
#: covering spheres and capsules of ``arm.robot_gap``): 6x the servos' largest tracking error
#: measured at the blade (3 mm; the links nearer the base move less) plus the blade's motion in
#: a step.
ROBOT_MARGIN = 0.02


@dataclasses.dataclass(frozen=True)
class StrokeWindow:
    """Where the full scene is needed in each episode of a decisive run (steps after launch).

    Attributes:
        start: (N,) the step from which the full scene runs: the arm holds home at rest before
            it (its controls there are the home targets).
        arm_clear: (N,) the step from which the arm cannot touch the table, the net or the
            floor any more (``tabletennis.primitives.strokes.clear_from_step``); never before
            the planned hit.
        skip: (N,) bool, episodes not to simulate at all (flagged ``INVALID`` anyway).
        joints: ``joints(episodes, steps)``: the planned joint angles (a, L, 7) of the
            episodes (indices into the N) at ``steps`` (a, L), from ``arm_clear`` on.
    """

    start: np.ndarray
    arm_clear: np.ndarray
    skip: np.ndarray
    joints: Callable[[np.ndarray, np.ndarray], np.ndarray]


def _last_free(busy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per row, the last index in [lo, hi) where ``busy`` (a, T) is False (lo if none)."""
    t = busy.shape[1]
    steps = np.arange(t)[None, :]
    free = ~busy & (steps >= lo[:, None]) & (steps < hi[:, None])
    last = t - 1 - np.argmax(free[:, ::-1], axis=1)
    return np.where(free.any(axis=1), last, lo)


def _frame_steps(nstep: int, stride: int) -> np.ndarray:
    if stride < 1:
        raise ValueError(f"state_stride must be >= 1, got {stride}")
    return np.arange(0, nstep + 1, stride)


def _check_controls(controls: np.ndarray, n: int, nu: int) -> np.ndarray:
    controls = np.asarray(controls, dtype=np.float64)
    if controls.ndim != 3 or controls.shape[0] not in (1, n) or controls.shape[2] != nu:
        raise ValueError(f"controls must have shape ({n} or 1, T, {nu}), got {controls.shape}")
    if controls.shape[1] < 1:
        raise ValueError("controls must have at least one step")
    return controls


def _kept_frames(init: np.ndarray, states: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """States at the frame steps: step 0 is the initial state, step j > 0 is ``states[j - 1]``."""
    out = np.empty((init.shape[0], len(frames), init.shape[1]))
    out[:, 0] = init
    out[:, 1:] = states[:, frames[1:] - 1]
    return out


def _scene_under(model: mujoco.MjModel | None, physics: str | None) -> tuple[mujoco.MjModel, str]:
    """The model to simulate and the name of its physics profile.

    Without a model, the scene compiled under ``physics`` (default profile if None); with one,
    its profile is read from its values and must be ``physics`` when that is given.
    """
    if model is None:
        name = get_profile(physics).name
        return scene.load_model("scene", name), name
    found = scene.model_profile(model)
    if physics is not None and found != get_profile(physics).name:
        raise ValueError(f"the model is under physics profile {found!r}, not {physics!r}")
    return model, found or "custom"


class BatchSimulator:
    """Runs batches of episodes with ``mujoco.rollout`` on a persistent thread pool.

    Args:
        model: the scene (default: ``scene.load_model("scene", physics)``); it needs the
            ``home`` keyframe, the ball's free joint ``ball_free`` and the sensors of
            ``tabletennis.physics.outcomes``.
        nthread: simulation threads (default: one per core).
        chunk_size: episodes per rollout call; bounds the memory of the output buffers.
        physics: the physics profile (default ``profiles.DEFAULT_PROFILE``); with a ``model``,
            the profile it must be under (read from it when None).

    Attributes:
        physics: the name of the model's physics profile (``"custom"`` if it matches none).
    """

    def __init__(
        self,
        model: mujoco.MjModel | None = None,
        nthread: int | None = None,
        chunk_size: int = 256,
        physics: str | None = None,
    ) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        self.model, self.physics = _scene_under(model, physics)
        if abs(self.model.opt.timestep - TIMESTEP) > 1e-12:
            raise ValueError(f"model timestep {self.model.opt.timestep} != {TIMESTEP}")
        self.nthread = default_threads() if nthread is None else int(nthread)
        if self.nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {self.nthread}")
        self.chunk_size = int(chunk_size)
        self.layout = SensorLayout.from_model(self.model)
        self.nstate = mujoco.mj_stateSize(self.model, _FULL)
        self._datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        self._runner: rollout.Rollout | None = rollout.Rollout(
            nthread=self.nthread if self.nthread > 1 else 0
        )
        self._buffers: tuple[np.ndarray, np.ndarray] | None = None
        self._ball: tuple[mujoco.MjModel, list[mujoco.MjData], SensorLayout] | None = None

    def close(self) -> None:
        """Stop the thread pool (also done when the simulator is garbage collected)."""
        if self._runner is not None:
            self._runner.close()
            self._runner = None

    def __enter__(self) -> BatchSimulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    def _buffers_for(self, nstep: int) -> tuple[np.ndarray, np.ndarray]:
        shape = (self.chunk_size, nstep)
        if self._buffers is None or self._buffers[0].shape[:2] != shape:
            self._buffers = (
                np.empty(shape + (self.nstate,)),
                np.empty(shape + (self.model.nsensordata,)),
            )
        return self._buffers

    def run(
        self,
        balls: BallStates,
        controls: Controls,
        *,
        keep_states: bool = False,
        state_stride: int = 1,
        invalid: np.ndarray | None = None,
        progress: Callable[[int, int, dict], None] | None = None,
    ) -> SimulationResult:
        """Simulate one episode per ball.

        Args:
            balls: the N balls at launch.
            controls: actuator targets at every physics step: an array (N or 1, T, nu) or a
                function ``(start, stop) -> (stop - start, T, nu)`` called once per chunk.
            keep_states: also return the full physics states (memory: N * T' * nstate floats).
            state_stride: keep every ``state_stride``-th step (and the initial state).
            invalid: (N,) bool, episodes to label ``INVALID`` (e.g. strokes outside the limits).
            progress: optional callback ``progress(done, total, info)`` after every chunk.

        Returns:
            The outcomes of the N episodes (and their states if asked for).
        """
        n = len(balls)
        nu = self.model.nu
        if self._runner is None:
            raise RuntimeError("the simulator is closed")
        if callable(controls):
            get = controls
        else:
            full = _check_controls(controls, n, nu)

            def get(start: int, stop: int) -> np.ndarray:
                return full if full.shape[0] == 1 else full[start:stop]

        parts: list[EpisodeOutcomes] = []
        kept: list[np.ndarray] = []
        warnings: list[str] = []
        nstep = None
        frames = np.zeros(1, dtype=int)
        for start in range(0, n, self.chunk_size):
            stop = min(start + self.chunk_size, n)
            m = stop - start
            ctrl = _check_controls(get(start, stop), m, nu)
            if nstep is None:
                nstep = ctrl.shape[1]
                frames = _frame_steps(nstep, state_stride)
            elif ctrl.shape[1] != nstep:
                raise ValueError("every chunk of controls must have the same number of steps")
            if not np.isfinite(ctrl).all():
                raise ValueError("controls contain non-finite values")
            if ctrl.shape[0] != m:
                ctrl = np.broadcast_to(ctrl, (m,) + ctrl.shape[1:])
            ctrl = np.ascontiguousarray(ctrl)
            state_buf, sensor_buf = self._buffers_for(nstep)
            states, sensordata = state_buf[:m], sensor_buf[:m]
            init = initial_ball_states(self.model, balls.subset(slice(start, stop)))
            with capture_mujoco_warnings() as messages:
                self._runner.rollout(
                    self.model,
                    self._datas,
                    init,
                    ctrl,
                    state=states,
                    sensordata=sensordata,
                    initial_warmstart=np.zeros((m, self.model.nv)),
                )
            warnings.extend(messages)
            flags = None if invalid is None else np.asarray(invalid, dtype=bool)[start:stop]
            parts.append(label_sensordata(self.layout, sensordata, invalid=flags))
            if keep_states:
                kept.append(_kept_frames(init, states, frames))
            if progress is not None:
                progress(stop, n, {})
        outcomes = EpisodeOutcomes.concatenate(parts)
        states_out = None
        if keep_states:
            states_out = np.concatenate(kept) if kept else np.zeros((0, len(frames), self.nstate))
        steps = (n * (nstep or 0), 0)
        return SimulationResult(outcomes, states_out, frames * TIMESTEP, tuple(warnings), steps)

    def _ball_model(self) -> tuple[mujoco.MjModel, list[mujoco.MjData], SensorLayout]:
        """The ball-only scene under this simulator's physics profile (compiled once)."""
        if self._ball is None:
            if self.physics not in PROFILES:
                raise ValueError(
                    f"the model's physics ({self.physics!r}) is no known profile, so there is no "
                    "ball-only scene to continue its episodes in: use full_horizon=True"
                )
            model = scene.load_ball_rollout_model(self.physics)
            datas = [mujoco.MjData(model) for _ in range(self.nthread)]
            self._ball = (model, datas, SensorLayout.from_model(model))
        return self._ball

    def run_decisive(
        self,
        balls: BallStates,
        controls: Controls,
        window: StrokeWindow,
        *,
        flight: BallFlight | None = None,
        invalid: np.ndarray | None = None,
        progress: Callable[[int, int, dict], None] | None = None,
    ) -> SimulationResult:
        """Simulate only the steps that decide each episode's outcome (the labels of ``run``).

        - Before ``window.start`` the arm holds home at rest and the ball flies free: the
          full-scene rollout starts there, from the home state and the ball's state in the
          prediction's ``flight`` (its last contact-free kept state at or before the start, and
          before the ball could come within ``ROBOT_MARGIN`` of the robot at home; at launch
          without a flight). The ball's contacts before it come from the flight.
        - Once the arm's planned path is clear of the table, the net and the floor
          (``window.arm_clear``, never before the planned hit), and the ball is free, more than
          ``ROBOT_MARGIN`` from every part of the planned robot (``arm.robot_gap``: links,
          paddle, pedestal) and moving away from it, the ball flies on alone in ``ball_scene``.
          Its flight is checked against the planned robot wherever it is within the robot's
          reach (``arm_reach``): should it come within the margin again, the episode goes back
          to the full scene from where it left it.
        - An episode stops once its label is final (``outcomes.ball_decided``, and the arm
          collided or is clear), or at the horizon.

        The rollouts run in segments (``DECISIVE_SEGMENTS``); an episode goes on from its last
        state whose step had no contact, so the result does not depend on which episodes share
        a segment (chunking, threads). Episodes flagged ``invalid`` or ``window.skip`` are not
        simulated (``INVALID``, no hit, min paddle distance inf). No states are kept.

        Args:
            balls: the N balls at launch.
            controls: as for ``run``; T steps fix the horizon.
            window: the stroke's start and the arm's clear step per episode.
            flight: the balls' predicted ball-only flight (``Stimulus.flight``), if kept.
            invalid: (N,) bool, episodes labelled ``INVALID``.
            progress: optional callback ``progress(done, total, info)`` after every chunk.

        Returns:
            The outcomes of the N episodes (``states`` None) and the physics steps simulated
            (``steps``: full scene and ball scene).
        """
        n = len(balls)
        if self._runner is None:
            raise RuntimeError("the simulator is closed")
        if callable(controls):
            get = controls
        else:
            full = _check_controls(controls, n, self.model.nu)

            def get(start: int, stop: int) -> np.ndarray:
                return full if full.shape[0] == 1 else full[start:stop]

        flags = np.zeros(n, dtype=bool) if invalid is None else np.asarray(invalid, dtype=bool)
        flags = flags | np.asarray(window.skip, dtype=bool)
        parts: list[EpisodeOutcomes] = []
        warnings: list[str] = []
        steps = np.zeros(2, dtype=np.int64)
        for start in range(0, n, self.chunk_size):
            stop = min(start + self.chunk_size, n)
            sl = slice(start, stop)
            ctrl = _check_controls(get(start, stop), stop - start, self.model.nu)
            if ctrl.shape[0] != stop - start:
                ctrl = np.broadcast_to(ctrl, (stop - start,) + ctrl.shape[1:])
            if not np.isfinite(ctrl).all():
                raise ValueError("controls contain non-finite values")
            with capture_mujoco_warnings() as messages:
                outcomes, used = self._decisive_chunk(
                    balls.subset(sl),
                    ctrl,
                    np.asarray(window.start)[sl],
                    np.asarray(window.arm_clear)[sl],
                    lambda rows, at, lo=start: window.joints(rows + lo, at),
                    None if flight is None else flight.subset(sl),
                    flags[sl],
                )
            warnings.extend(messages)
            steps += used
            parts.append(outcomes)
            if progress is not None:
                progress(stop, n, {})
        outcomes = EpisodeOutcomes.concatenate(parts)
        return SimulationResult(
            outcomes, None, np.zeros(1), tuple(warnings), steps=(int(steps[0]), int(steps[1]))
        )

    def _decisive_chunk(
        self,
        balls: BallStates,
        ctrl: np.ndarray,
        start: np.ndarray,
        arm_clear: np.ndarray,
        joints: Callable[[np.ndarray, np.ndarray], np.ndarray],
        flight: BallFlight | None,
        flags: np.ndarray,
    ) -> tuple[EpisodeOutcomes, np.ndarray]:
        """One chunk of ``run_decisive``: the outcomes and the (full, ball) steps simulated."""
        m, horizon = ctrl.shape[0], ctrl.shape[1]
        ball_model, ball_datas, ball_layout = self._ball_model()
        qpos_idx, qvel_idx = scene.ball_state_indices(self.model)
        ball_cols = np.concatenate([[0], qpos_idx, qvel_idx])  # time, qpos, qvel of the ball
        layout = self.layout
        # the start: the last contact-free kept flight state at or before the stroke's start
        begin = np.zeros(m, dtype=np.int64)
        full_state = initial_ball_states(self.model, balls)
        # paddle, own, opponent, net, floor, robot (but the blade), face (the blade's normal)
        contact = np.zeros((7, m, horizon), dtype=bool)
        near = BALL_RADIUS + ROBOT_MARGIN  # a ball closer than this to the robot: full scene
        if flight is not None:
            kept = flight.states.shape[1]
            limit = np.clip(np.asarray(start, dtype=np.int64), 0, horizon - 1) // FLIGHT_STRIDE
            # no kept state from where the ball may have come near the robot at home (it moves
            # less than speed x stride between two of them)
            home = np.broadcast_to(HOME_QPOS, flight.states.shape[:2] + (7,))
            with np.errstate(invalid="ignore"):
                speed = np.linalg.norm(flight.states[..., 7:10], axis=2)
                clear = robot_gap(flight.states[..., :3], home) > (
                    near + speed * FLIGHT_STRIDE * TIMESTEP
                )
            steps_k = np.arange(kept)[None, :]
            first_near = np.where(~clear.all(axis=1), np.argmax(~clear, axis=1), kept)
            limit = np.minimum(limit, first_near - 1)
            usable = flight.free & (steps_k <= limit[:, None])
            has = usable.any(axis=1)
            j = np.where(has, kept - 1 - np.argmax(usable[:, ::-1], axis=1), 0)
            begin = np.where(has, j * FLIGHT_STRIDE, 0)
            rows = np.flatnonzero(has)
            full_state[rows, 0] = begin[rows] * TIMESTEP
            full_state[rows[:, None], np.concatenate([qpos_idx, qvel_idx])[None, :]] = (
                flight.states[rows, j[rows]]
            )
            before = np.arange(min(horizon, flight.contacts.shape[2]))[None, :] < begin[:, None]
            span = before.shape[1]
            contact[1:5, :, :span] = flight.contacts[:, :, :span].transpose(1, 0, 2) & before
        arm = np.zeros((m, horizon), dtype=bool)
        position = np.zeros((m, horizon, 3))
        distance = np.full((m, horizon), np.inf)
        bad = np.zeros(m, dtype=bool)
        # phase: 0 full scene, 1 ball alone, 2 finished
        phase = np.where(flags, 2, 0)
        restart = begin.copy()
        frontier = begin.copy()
        ball_state = np.zeros((m, len(ball_cols)))
        base = arm_base_position()
        reach = arm_reach() + near
        left = np.zeros(m, dtype=np.int64)  # where each ball-alone flight left the full scene
        left_state = np.zeros_like(full_state)
        hold = np.zeros(m, dtype=np.int64)  # no flying alone before this step
        seg_len = dict(enumerate(DECISIVE_SEGMENTS))
        # no episode can leave the full scene before its arm is clear: run to the earliest
        todo = phase == 0
        first = int(np.min(arm_clear[todo] - begin[todo])) if todo.any() else 0
        grow = {0: max(first, seg_len[0]), 1: 4 * seg_len[1]}
        used = np.zeros(2, dtype=np.int64)
        ball_names = ("ball_own", "ball_opponent", "ball_net", "ball_floor")
        contacts = slice(0, 6)  # the channels that are contacts (face qualifies the blade's)
        while (phase < 2).any():
            for ph in (0, 1):
                ids = np.flatnonzero(phase == ph)
                if not ids.size:
                    continue
                r = restart[ids]
                length = int(min(np.max(frontier[ids] - r) + grow[ph], np.max(horizon - r)))
                grow[ph] = seg_len[ph]
                if ph == 0:
                    cols = np.minimum(r[:, None] + np.arange(length)[None, :], horizon - 1)
                    states, sensors = self._runner.rollout(
                        self.model, self._datas, full_state[ids], ctrl[ids[:, None], cols],
                        initial_warmstart=np.zeros((ids.size, self.model.nv)),
                    )  # fmt: skip
                    lay = layout
                else:
                    states, sensors = self._runner.rollout(
                        ball_model, ball_datas, ball_state[ids], nstep=length,
                        initial_warmstart=np.zeros((ids.size, ball_model.nv)),
                    )  # fmt: skip
                    lay = ball_layout
                used[ph] += ids.size * length
                rr = r[:, None] + np.arange(length)[None, :]
                keep = rr < horizon
                ii = np.broadcast_to(ids[:, None], rr.shape)[keep]
                jj = rr[keep]
                vals = sensors[keep]
                for c, name in enumerate(ball_names, start=1):
                    contact[c, ii, jj] = lay.channel(vals, name) > 0
                position[ii, jj] = vals[:, lay.ball_position]
                if ph == 0:
                    contact[0, ii, jj] = lay.channel(vals, "ball_paddle") > 0
                    contact[5, ii, jj], contact[6, ii, jj] = lay.robot_contacts(vals)
                    arm[ii, jj] = (lay.channel(vals, "arm_table") > 0) | (
                        lay.channel(vals, "arm_net") > 0
                    )
                    distance[ii, jj] = np.nan_to_num(vals[:, layout.paddle_distance], nan=np.inf)
                clock = sensors[..., lay.clock]
                expected = rr * TIMESTEP
                wrong = (np.abs(clock - expected) > 0.5 * TIMESTEP) & keep
                wrong |= ~np.isfinite(sensors).all(axis=2) & keep
                bad[ids] |= wrong.any(axis=1)
                frontier[ids] = np.minimum(r + length, horizon)
                # where each goes on from: its last state whose step had no contact (the
                # columns of this segment only: the rest cannot change the answer)
                lo, hi = int(r.min()), int(frontier[ids].max())
                busy = contact[contacts, ids, lo:hi].any(axis=0) | arm[ids, lo:hi]
                nxt = _last_free(busy, r - lo, frontier[ids] - lo) + lo
                at = nxt - r - 1  # row of that state in ``states`` (-1: the initial state)
                got = at >= 0
                if ph == 0:
                    full_state[ids[got]] = states[np.flatnonzero(got), at[got]]
                else:
                    ball_state[ids[got]] = states[np.flatnonzero(got), at[got]]
                restart[ids] = nxt
                if ph == 1:
                    self._check_flights(
                        ids, r, left, frontier, position, joints, base, reach, near, horizon,
                        back=(phase, restart, full_state, left_state, hold, contact, arm,
                              distance),
                    )  # fmt: skip
            active = np.flatnonzero(phase < 2)
            f = frontier[active]
            seen = slice(0, int(f.max()))  # the columns simulated so far (the rest are False)
            decided, _, by_touch = ball_decided(
                *(contact[c, active, seen] for c in range(5)),
                f,
                robot=contact[5, active, seen],
                face=contact[6, active, seen],
            )
            collided = arm[active, seen].any(axis=1)
            arm_done = collided | (f >= arm_clear[active]) | (phase[active] == 1)
            # a ball that touched the robot goes on until it flies alone (its blade distance)
            decided &= ~by_touch | (phase[active] == 1)
            finished = bad[active] | (f >= horizon) | (decided & arm_done)
            phase[active[finished]] = 2
            # full-scene episodes whose arm is done and whose ball is clear of the robot
            cand = active[(phase[active] == 0) & ~finished]
            r = restart[cand]
            cand = cand[(collided[np.searchsorted(active, cand)] | (r >= arm_clear[cand]))
                        & (r >= hold[cand])]  # fmt: skip
            if cand.size:
                r = restart[cand]
                s = full_state[cand]
                p, v = s[:, qpos_idx[:3]], s[:, qvel_idx[:3]]
                # clear of the planned robot now, moving away from it (the gap grows) and from
                # the blade (whose distance the ball-only scene does not measure)
                q = joints(cand, np.stack([r, r + 1], axis=1))
                gap = robot_gap(np.stack([p, p + v * TIMESTEP], axis=1), q)
                centres, _ = blade_centre(q)
                off = p - centres[:, 0]
                opening = np.einsum("ij,ij->i", off, v - (centres[:, 1] - centres[:, 0]) / TIMESTEP)
                go = cand[(gap[:, 0] > near) & (gap[:, 1] > gap[:, 0]) & (opening > 0)]
                left[go] = restart[go]
                left_state[go] = full_state[go]
                ball_state[go] = full_state[go][:, ball_cols]
                phase[go] = 1
                frontier[go] = restart[go]
        outcomes = label_outcomes(
            *(contact[c] for c in range(5)),
            arm,
            position,
            distance,
            robot=contact[5],
            face=contact[6],
            invalid=bad | flags,
        )
        return outcomes, used

    @staticmethod
    def _check_flights(
        ids, seg, left, frontier, position, joints, base, reach, near, horizon, back
    ):
        """Send ball-alone episodes back to the full scene if the ball came near the robot.

        ``near``: the closest (m) that the ball's centre may come to the planned robot
        (``arm.robot_gap`` at ``joints(episodes, steps)``) while it flies alone.

        Rows ``seg`` … frontier of the episodes ``ids`` (the last segment) are checked; an
        episode sent back goes on from the state where it left the full scene (its later rows
        cleared) and may not fly alone again before it has passed the close row.
        """
        phase, restart, full_state, left_state, hold, contact, arm, distance = back
        lo, hi = seg, frontier[ids]
        span = int(np.max(hi - lo)) if ids.size else 0
        if span <= 0:
            return
        steps = lo[:, None] + np.arange(span)[None, :]
        inside = steps < hi[:, None]
        at = np.minimum(steps, horizon - 1)
        p = position[ids[:, None], at]  # (a, span, 3)
        inside &= np.linalg.norm(p - base, axis=2) <= reach
        rows = np.flatnonzero(inside.any(axis=1))
        if not rows.size:
            return
        close = (robot_gap(p[rows], joints(ids[rows], at[rows])) <= near) & inside[rows]
        hit = close.any(axis=1)
        for k in np.flatnonzero(hit):
            i = ids[rows[k]]
            first = int(at[rows[k], np.argmax(close[k])])
            phase[i], restart[i], frontier[i] = 0, left[i], left[i]
            full_state[i] = left_state[i]
            hold[i] = first + 1
            contact[:, i, left[i] :] = False
            arm[i, left[i] :] = False
            distance[i, left[i] :] = np.inf
            position[i, left[i] :] = 0.0


def simulate_reference(
    balls: BallStates,
    controls: np.ndarray,
    *,
    model: mujoco.MjModel | None = None,
    physics: str | None = None,
    keep_states: bool = False,
    state_stride: int = 1,
) -> SimulationResult:
    """The same episodes as ``BatchSimulator.run``, one ``mj_step`` at a time (slow; for tests).

    Args:
        balls: the N balls at launch.
        controls: (N or 1, T, nu) actuator targets at every physics step.
        model: the scene (default: ``scene.load_model("scene", physics)``).
        physics: the physics profile (as for ``BatchSimulator``).
        keep_states: also return the full physics states.
        state_stride: keep every ``state_stride``-th step (and the initial state).

    Returns:
        The outcomes (and states) of the N episodes.
    """
    model, _ = _scene_under(model, physics)
    n = len(balls)
    controls = _check_controls(controls, n, model.nu)
    nstep = controls.shape[1]
    frames = _frame_steps(nstep, state_stride)
    nstate = mujoco.mj_stateSize(model, _FULL)
    init = initial_ball_states(model, balls)
    sensordata = np.empty((n, nstep, model.nsensordata))
    states = np.empty((n, nstep, nstate)) if keep_states else None
    data = mujoco.MjData(model)
    for i in range(n):
        mujoco.mj_resetData(model, data)
        mujoco.mj_setState(model, data, init[i], _FULL)
        ctrl = controls[0 if controls.shape[0] == 1 else i]
        for t in range(nstep):
            data.ctrl[:] = ctrl[t]
            mujoco.mj_step(model, data)
            sensordata[i, t] = data.sensordata
            if states is not None:
                mujoco.mj_getState(model, data, states[i, t], _FULL)
    outcomes = label_sensordata(SensorLayout.from_model(model), sensordata)
    kept = _kept_frames(init, states, frames) if states is not None else None
    return SimulationResult(outcomes, kept, frames * TIMESTEP)
