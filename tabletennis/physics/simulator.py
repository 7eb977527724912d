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
as soon as it is (``tabletennis.physics.decisive`` runs each chunk).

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
from tabletennis.physics.balls import BallFlight, BallStates, initial_ball_states
from tabletennis.physics.constants import TIMESTEP
from tabletennis.physics.decisive import DecisiveChunk, RolloutScene, StrokeWindow, decide_chunk
from tabletennis.physics.outcomes import EpisodeOutcomes, SensorLayout, label_sensordata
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


def _controls_getter(controls: Controls, n: int, nu: int) -> Callable[[int, int], np.ndarray]:
    """The controls of a chunk ``(start, stop)`` of the N episodes (an array checked once)."""
    if callable(controls):
        return controls
    full = _check_controls(controls, n, nu)

    def get(start: int, stop: int) -> np.ndarray:
        return full if full.shape[0] == 1 else full[start:stop]

    return get


def _finite_for(ctrl: np.ndarray, m: int) -> np.ndarray:
    """A chunk's checked controls (m or 1, T, nu), finite, for each of its m episodes."""
    if not np.isfinite(ctrl).all():
        raise ValueError("controls contain non-finite values")
    if ctrl.shape[0] != m:
        ctrl = np.broadcast_to(ctrl, (m,) + ctrl.shape[1:])
    return ctrl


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
        self._ball: RolloutScene | None = None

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
        get = self._controls_of(controls, n)
        parts: list[EpisodeOutcomes] = []
        kept: list[np.ndarray] = []
        warnings: list[str] = []
        nstep = None
        frames = np.zeros(1, dtype=int)
        for start in range(0, n, self.chunk_size):
            stop = min(start + self.chunk_size, n)
            ctrl = _check_controls(get(start, stop), stop - start, self.model.nu)
            if nstep is None:
                nstep = ctrl.shape[1]
                frames = _frame_steps(nstep, state_stride)
            elif ctrl.shape[1] != nstep:
                raise ValueError("every chunk of controls must have the same number of steps")
            ctrl = np.ascontiguousarray(_finite_for(ctrl, stop - start))
            flags = None if invalid is None else np.asarray(invalid, dtype=bool)[start:stop]
            init, states, outcomes, messages = self._run_chunk(
                balls.subset(slice(start, stop)), ctrl, flags
            )
            warnings.extend(messages)
            parts.append(outcomes)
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

    def _controls_of(self, controls: Controls, n: int) -> Callable[[int, int], np.ndarray]:
        """The controls of a chunk of the N episodes; raises if the simulator is closed."""
        if self._runner is None:
            raise RuntimeError("the simulator is closed")
        return _controls_getter(controls, n, self.model.nu)

    def _run_chunk(
        self, balls: BallStates, ctrl: np.ndarray, flags: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, EpisodeOutcomes, list[str]]:
        """One chunk of ``run``: its episodes' initial states, states, outcomes and warnings.

        The states lie in the buffer that the next chunk reuses.
        """
        m, nstep = ctrl.shape[0], ctrl.shape[1]
        state_buf, sensor_buf = self._buffers_for(nstep)
        states, sensordata = state_buf[:m], sensor_buf[:m]
        init = initial_ball_states(self.model, balls)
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
        return init, states, label_sensordata(self.layout, sensordata, invalid=flags), messages

    def _ball_scene(self) -> RolloutScene:
        """The ball-only scene under this simulator's physics profile (compiled once)."""
        if self._ball is None:
            if self.physics not in PROFILES:
                raise ValueError(
                    f"the model's physics ({self.physics!r}) is no known profile, so there is no "
                    "ball-only scene to continue its episodes in: use full_horizon=True"
                )
            model = scene.load_ball_rollout_model(self.physics)
            datas = [mujoco.MjData(model) for _ in range(self.nthread)]
            self._ball = RolloutScene(model, datas, SensorLayout.from_model(model))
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
          before the ball could come within ``decisive.ROBOT_MARGIN`` of the robot at home; at
          launch without a flight). The ball's contacts before it come from the flight.
        - Once the arm's planned path is clear of the table, the net and the floor
          (``window.arm_clear``, never before the planned hit), and the ball is free, more than
          ``ROBOT_MARGIN`` from every part of the planned robot (``arm.robot_gap``: links,
          paddle, pedestal) and moving away from it, the ball flies on alone in ``ball_scene``.
          Its flight is checked against the planned robot wherever it is within the robot's
          reach (``arm_reach``): should it come within the margin again, the episode goes back
          to the full scene from where it left it.
        - An episode stops once its label is final (``outcomes.ball_decided``, and the arm
          collided or is clear), or at the horizon.

        The rollouts run in segments (``decisive.DECISIVE_SEGMENTS``); an episode goes on from
        its last state whose step had no contact, so the result does not depend on which
        episodes share a segment (chunking, threads). Episodes flagged ``invalid`` or
        ``window.skip`` are not simulated (``INVALID``, no hit, min paddle distance inf). No
        states are kept.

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
        get = self._controls_of(controls, n)
        flags = np.zeros(n, dtype=bool) if invalid is None else np.asarray(invalid, dtype=bool)
        flags = flags | np.asarray(window.skip, dtype=bool)
        full = RolloutScene(self.model, self._datas, self.layout)
        parts: list[EpisodeOutcomes] = []
        warnings: list[str] = []
        steps = np.zeros(2, dtype=np.int64)
        for start in range(0, n, self.chunk_size):
            stop = min(start + self.chunk_size, n)
            sl = slice(start, stop)
            ctrl = _check_controls(get(start, stop), stop - start, self.model.nu)
            chunk = DecisiveChunk(
                balls=balls.subset(sl),
                ctrl=_finite_for(ctrl, stop - start),
                start=np.asarray(window.start)[sl],
                arm_clear=np.asarray(window.arm_clear)[sl],
                joints=lambda rows, at, lo=start: window.joints(rows + lo, at),
                flight=None if flight is None else flight.subset(sl),
                flags=flags[sl],
            )
            with capture_mujoco_warnings() as messages:
                outcomes, used = decide_chunk(self._runner, full, self._ball_scene(), chunk)
            warnings.extend(messages)
            steps += used
            parts.append(outcomes)
            if progress is not None:
                progress(stop, n, {})
        outcomes = EpisodeOutcomes.concatenate(parts)
        return SimulationResult(
            outcomes, None, np.zeros(1), tuple(warnings), steps=(int(steps[0]), int(steps[1]))
        )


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
