"""Mountain Car (Sutton & Barto 1998, Example 8.2), vectorised over many cars at once.

The dynamics, for action ``a`` in {-1, 0, +1} (full reverse, zero, full forward throttle)::

    v' = bound(v + 0.001 a - 0.0025 cos(3 x)),   -0.07 <= v' <= 0.07
    x' = bound(x + v'),                          -1.2  <= x' <= 0.5

When ``x'`` reaches the left bound, ``v'`` is reset to zero; when it reaches the right bound
(``x' >= 0.5``) the goal is reached and the episode ends. The reward is -1 on every step.

Start distributions: ``"uniform"`` (the 1998 edition cited by the REPS paper: position and
velocity uniform over the whole state space) and ``"valley"`` (the 2018 edition and gym:
position uniform in [-0.6, -0.4), zero velocity). Actions are indexed 0, 1, 2 for throttle
-1, 0, +1 everywhere in this package.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reps.benchmarks.tile_coding import TileCoder

POSITION_MIN = -1.2
POSITION_MAX = 0.5
VELOCITY_MAX = 0.07
GOAL_POSITION = POSITION_MAX
THROTTLE = np.array([-1.0, 0.0, 1.0])
N_ACTIONS = 3
STATE_LOW = np.array([POSITION_MIN, -VELOCITY_MAX])
STATE_HIGH = np.array([POSITION_MAX, VELOCITY_MAX])
VALLEY_LOW = -0.6
VALLEY_HIGH = -0.4
START_DISTRIBUTIONS = ("uniform", "valley")


@dataclass(frozen=True)
class Transition:
    """One vectorised step: next states and whether each car reached the goal.

    Attributes:
        position: (N,) positions after the step.
        velocity: (N,) velocities after the step.
        at_goal: (N,) bool, True where the car reached the goal (the episode ends).
    """

    position: np.ndarray
    velocity: np.ndarray
    at_goal: np.ndarray


def step(position: np.ndarray, velocity: np.ndarray, action: np.ndarray) -> Transition:
    """Advance every car by one step of Sutton & Barto's dynamics.

    Args:
        position: (N,) positions in [-1.2, 0.5].
        velocity: (N,) velocities in [-0.07, 0.07].
        action: (N,) action indices in {0, 1, 2} (throttle -1, 0, +1).

    Returns:
        The next positions and velocities and the goal mask.
    """
    position = np.asarray(position, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    action = np.asarray(action)
    if np.any((action < 0) | (action >= N_ACTIONS)):
        raise ValueError("actions must be indices in {0, 1, 2}")
    v = np.clip(velocity + 0.001 * (action - 1) - 0.0025 * np.cos(3.0 * position), -0.07, 0.07)
    x = position + v
    left = x <= POSITION_MIN
    x = np.clip(x, POSITION_MIN, POSITION_MAX)
    v = np.where(left, 0.0, v)
    return Transition(position=x, velocity=v, at_goal=x >= GOAL_POSITION)


def sample_starts(
    n: int, rng: np.random.Generator, start: str = "uniform"
) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``n`` start states.

    Args:
        n: number of states.
        rng: the random generator.
        start: ``"uniform"`` (whole state space, goal excluded) or ``"valley"``.

    Returns:
        (positions, velocities), each (n,).
    """
    if start == "uniform":
        x = rng.uniform(POSITION_MIN, POSITION_MAX, n)
        v = rng.uniform(-VELOCITY_MAX, VELOCITY_MAX, n)
    elif start == "valley":
        x = rng.uniform(VALLEY_LOW, VALLEY_HIGH, n)
        v = np.zeros(n)
    else:
        raise ValueError(
            f"unknown start distribution {start!r}; expected one of {START_DISTRIBUTIONS}"
        )
    return x, v


def start_quadrature(start: str = "uniform", points: int = 101) -> np.ndarray:
    """Deterministic midpoint-rule nodes of the start distribution, (K, 2) states.

    The mean of any function over these nodes approximates its expectation under the start
    distribution (for piecewise-constant tile features the error is O(1 / points)).

    Args:
        start: the start distribution's name.
        points: nodes per dimension.

    Returns:
        (K, 2) array of (position, velocity).
    """
    u = (np.arange(points) + 0.5) / points
    if start == "uniform":
        x = POSITION_MIN + u * (POSITION_MAX - POSITION_MIN)
        v = -VELOCITY_MAX + u * 2 * VELOCITY_MAX
        grid = np.stack(np.meshgrid(x, v, indexing="ij"), axis=-1).reshape(-1, 2)
    elif start == "valley":
        x = VALLEY_LOW + u * (VALLEY_HIGH - VALLEY_LOW)
        grid = np.stack([x, np.zeros(points)], axis=-1)
    else:
        raise ValueError(
            f"unknown start distribution {start!r}; expected one of {START_DISTRIBUTIONS}"
        )
    return grid


@dataclass(frozen=True)
class BatchStep:
    """What a step of :class:`VectorMountainCar` returns.

    Attributes:
        states: (N, 2) states before the step.
        actions: (N,) actions taken.
        next_states: (N, 2) true successor states (before any reset).
        at_goal: (N,) bool, the goal was reached (the episode terminated).
        truncated: (N,) bool, the step limit was hit without reaching the goal.
        lengths: (N,) int, the episode's length where it ended (goal or limit), else 0.
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    at_goal: np.ndarray
    truncated: np.ndarray
    lengths: np.ndarray


class VectorMountainCar:
    """``n`` independent cars, each restarted from the start distribution when its episode ends.

    Args:
        n: number of cars.
        rng: the random generator for start states.
        max_steps: the step limit per episode (the episode is truncated there).
        start: the start distribution's name.
    """

    def __init__(
        self, n: int, rng: np.random.Generator, max_steps: int = 1000, start: str = "uniform"
    ) -> None:
        if n <= 0 or max_steps <= 0:
            raise ValueError("n and max_steps must be positive")
        self.n = n
        self.rng = rng
        self.max_steps = max_steps
        self.start = start
        x, v = sample_starts(n, rng, start)
        self.states = np.stack([x, v], axis=1)
        self.elapsed = np.zeros(n, dtype=np.int64)

    def step(self, actions: np.ndarray) -> BatchStep:
        """Step every car; cars whose episode ended restart from the start distribution."""
        states = self.states
        tr = step(states[:, 0], states[:, 1], actions)
        next_states = np.stack([tr.position, tr.velocity], axis=1)
        self.elapsed = self.elapsed + 1
        truncated = ~tr.at_goal & (self.elapsed >= self.max_steps)
        done = tr.at_goal | truncated
        lengths = np.where(done, self.elapsed, 0)
        new_states = next_states.copy()
        if done.any():
            x, v = sample_starts(int(done.sum()), self.rng, self.start)
            new_states[done, 0] = x
            new_states[done, 1] = v
            self.elapsed = np.where(done, 0, self.elapsed)
        self.states = new_states
        return BatchStep(states, np.asarray(actions), next_states, tr.at_goal, truncated, lengths)


def default_tile_coder(n_tilings: int = 10, intervals: int = 8) -> TileCoder:
    """Sutton & Barto's Mountain Car features: ``n_tilings`` (intervals+1)^2 grid tilings.

    The same coder serves REPS (the value function and the policy) and SARSA (action values).
    """
    return TileCoder(
        low=tuple(STATE_LOW), high=tuple(STATE_HIGH), n_tilings=n_tilings, intervals=intervals
    )


@dataclass(frozen=True)
class EpisodeLog:
    """The episodes a learner completed, per independent lane (run), in order of completion.

    Attributes:
        lengths: per lane, (E_l,) int steps of each completed episode.
        end_steps: per lane, (E_l,) int environment steps of that lane when the episode ended.
        at_goal: per lane, (E_l,) bool, the episode reached the goal (else it was truncated).
        total_steps: environment steps taken by each lane.
    """

    lengths: tuple[np.ndarray, ...]
    end_steps: tuple[np.ndarray, ...]
    at_goal: tuple[np.ndarray, ...]
    total_steps: int


class EpisodeRecorder:
    """Accumulates :class:`BatchStep` episode ends into an :class:`EpisodeLog`.

    Args:
        lanes: number of independent lanes.
        cars_per_lane: consecutive cars of a step that belong to one lane.
    """

    def __init__(self, lanes: int, cars_per_lane: int = 1) -> None:
        self.lanes = lanes
        self.cars_per_lane = cars_per_lane
        self._lengths: list[list[int]] = [[] for _ in range(lanes)]
        self._ends: list[list[int]] = [[] for _ in range(lanes)]
        self._goal: list[list[bool]] = [[] for _ in range(lanes)]
        self.steps = 0

    def add(self, batch: BatchStep) -> None:
        """Record one step of all cars (a lane takes ``cars_per_lane`` environment steps)."""
        self.steps += self.cars_per_lane
        ended = np.flatnonzero(batch.lengths)
        for car in ended:
            lane = car // self.cars_per_lane
            self._lengths[lane].append(int(batch.lengths[car]))
            self._ends[lane].append(self.steps)
            self._goal[lane].append(bool(batch.at_goal[car]))

    def log(self) -> EpisodeLog:
        """The episodes so far."""
        return EpisodeLog(
            lengths=tuple(np.array(x, dtype=np.int64) for x in self._lengths),
            end_steps=tuple(np.array(x, dtype=np.int64) for x in self._ends),
            at_goal=tuple(np.array(x, dtype=bool) for x in self._goal),
            total_steps=self.steps,
        )


def curve_by_episode(lengths: list[np.ndarray], n_episodes: int) -> np.ndarray:
    """Steps to goal of episode 1..n_episodes for each run, (R, n_episodes), NaN past the end."""
    out = np.full((len(lengths), n_episodes), np.nan)
    for r, x in enumerate(lengths):
        k = min(n_episodes, x.size)
        out[r, :k] = x[:k]
    return out


def curve_by_steps(
    at_goal: list[np.ndarray], end_steps: list[np.ndarray], bin_edges: np.ndarray
) -> np.ndarray:
    """Environment steps per goal-reaching episode in each bin of environment steps.

    Steps in the bin divided by the episodes that reached the goal in it: the inverse of the
    success rate per step, which (unlike the mean length of the episodes that happen to end in a
    bin) is not biased towards short episodes, and which charges truncated episodes their steps.

    Args:
        at_goal: per run, whether each episode reached the goal.
        end_steps: per run, the step count at which each episode ended.
        bin_edges: (B + 1,) increasing step counts.

    Returns:
        (R, B) steps per goal episode, NaN where no episode reached the goal in a bin.
    """
    out = np.full((len(at_goal), len(bin_edges) - 1), np.nan)
    width = np.diff(bin_edges).astype(float)
    for r, (g, e) in enumerate(zip(at_goal, end_steps, strict=True)):
        b = np.searchsorted(bin_edges, e, side="left") - 1
        ok = (b >= 0) & (b < out.shape[1]) & g
        counts = np.bincount(b[ok], minlength=out.shape[1])
        with np.errstate(divide="ignore"):
            out[r] = np.where(counts > 0, width / np.maximum(counts, 1), np.nan)
    return out
