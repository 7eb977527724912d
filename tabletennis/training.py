"""The REPS training loop of the gating network: iterations, metrics, checkpoints, resume.

Each iteration plays ``episodes_per_iteration`` episodes with the current gating (batch b of
iteration k of a run with seed s draws from ``default_rng([s, k, b])``), turns returns into
rewards (1 for a return), and applies ``tabletennis.policy.gating.reps_gating_update``. Optionally
(the remedies for premature convergence) the entropy of the gating may fall by at most
``entropy_loss`` nats per update, and the samples of the last ``reuse`` iterations are re-used
with (truncated) importance weights π_current(a | s) / π_behaviour(a | s).

Files in ``out``: ``metrics.jsonl`` (one line per iteration), ``policy.json`` (the final
gating), ``checkpoints/policy_KKKK.json`` (the gating after each iteration), ``checkpoint.json``
(everything needed to resume: the iteration counter, the gating, the metrics and the re-use
buffer; all randomness is a function of the seed and the iteration, so nothing else is needed),
and ``learning_curve.png``. Every file is written atomically (temp file, fsync, rename), so a run
killed at any moment resumes with ``resume=True`` and gives the same metrics as an uninterrupted
run (timings aside).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from reps.softmax import log_softmax
from tabletennis.backends import Backend
from tabletennis.config import option
from tabletennis.episodes import record_episodes
from tabletennis.errors import UsageError
from tabletennis.evaluation import DEFAULT_BATCH_SIZE, play_policy, wilson_interval
from tabletennis.io.files import atomic_write_text, remove_stale_temporaries
from tabletennis.io.plots import learning_curve
from tabletennis.policy.gating import (
    DEFAULT_TEMPERATURE,
    GatingPolicy,
    initial_policy,
    reps_gating_update,
)
from tabletennis.primitives.library import PrimitiveLibrary, default_library, load_library
from tabletennis.stimulus.source import BallSource

CHECKPOINT_VERSION = 1
#: Importance weights of re-used samples are truncated at this multiple of their mean.
IMPORTANCE_CLIP = 5.0
#: Metrics that measure time; they differ between runs and are not part of the determinism.
TIMING_KEYS = ("seconds", "episodes_per_second")

Progress = Callable[[int, int, dict], None]


@dataclass(frozen=True)
class TrainingConfig:
    """Configuration of a training run (validated on construction).

    Attributes:
        init: initial gating: 'uniform', 'distance' or a policy file.
        iterations: number of REPS iterations K.
        episodes_per_iteration: episodes M per iteration.
        epsilon: KL bound ε of every update.
        out: output folder (None: keep nothing on disk).
        seed: run seed.
        temperature: temperature of the 'distance' prior (m²).
        launcher: launcher preset of the training balls.
        balls_file: ball-state file to train on instead of the launcher (file order).
        library_file: primitive library file (None: the default library).
        l2: L2 strength of the weighted logistic regression.
        entropy_loss: remedy: maximum loss of mean entropy per update (nats); None for plain REPS.
        reuse: remedy: re-use the samples of this many previous iterations (importance weights).
        null_correction: remedy: cancel the sampling noise of the weighted fit (see
            ``reps_gating_update``).
        batch_size: episodes per batch.
        generalize: adapt the chosen primitive to the predicted ball.
        full_horizon: simulate every episode's whole horizon in the full scene (the reference)
            instead of only the steps that decide it.
        record_every: record episodes into out/recordings every this many iterations (0: never).
        record_episodes: episodes per recording.
        resume: continue the run found in ``out``.
    """

    init: str = field(
        default="distance",
        metadata=option("initial gating: uniform, distance or a policy file", metavar="NAME"),
    )
    iterations: int = field(default=30, metadata=option("REPS iterations", check="positive"))
    episodes_per_iteration: int = field(
        default=400, metadata=option("episodes per iteration", check="positive")
    )
    epsilon: float = field(default=0.5, metadata=option("KL bound (> 0)", check="positive"))
    out: str | None = None
    seed: int = 0
    temperature: float = field(
        default=DEFAULT_TEMPERATURE,
        metadata=option("temperature T (m^2) of the distance prior", check="positive"),
    )
    launcher: str = "default"
    balls_file: str | None = None
    library_file: str | None = None
    l2: float = field(
        default=1e-3, metadata=option("L2 of the logistic regression", check="non-negative")
    )
    entropy_loss: float | None = field(
        default=None,
        metadata=option(
            "remedy: the gating's mean entropy may fall by at most NATS per update",
            check="non-negative",
            metavar="NATS",
            kind=float,
        ),
    )
    reuse: int = field(
        default=0,
        metadata=option(
            "remedy: re-use the samples of the K previous iterations (importance weights)",
            check="non-negative",
            metavar="K",
        ),
    )
    null_correction: bool = field(
        default=False,
        metadata=option(
            "remedy: subtract the fit to the unweighted samples (cancels its sampling noise)"
        ),
    )
    batch_size: int = field(
        default=DEFAULT_BATCH_SIZE, metadata=option("episodes per batch", check="positive")
    )
    generalize: bool = True
    full_horizon: bool = False
    record_every: int = field(
        default=0,
        metadata=option(
            "record a few episodes into DIR/recordings every K iterations (0: never)",
            check="non-negative",
            metavar="K",
        ),
    )
    record_episodes: int = 4
    resume: bool = False

    def __post_init__(self) -> None:
        if not (self.epsilon > 0 and np.isfinite(self.epsilon)):
            raise UsageError(f"epsilon must be a positive finite number, got {self.epsilon}")
        for name in ("iterations", "episodes_per_iteration", "batch_size", "record_episodes"):
            if int(getattr(self, name)) <= 0:
                raise UsageError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if self.reuse < 0 or self.record_every < 0:
            raise UsageError("reuse and record_every must be >= 0")
        if self.entropy_loss is not None and not self.entropy_loss >= 0:
            raise UsageError(f"entropy_loss must be >= 0, got {self.entropy_loss}")
        if not (self.temperature > 0 and np.isfinite(self.temperature)):
            raise UsageError(f"temperature must be positive and finite, got {self.temperature}")
        if self.l2 < 0:
            raise UsageError(f"l2 must be >= 0, got {self.l2}")

    @property
    def method(self) -> str:
        """'plain' or a label of the remedies in use."""
        parts = []
        if self.entropy_loss is not None:
            parts.append(f"entropy{self.entropy_loss:g}")
        if self.reuse:
            parts.append(f"reuse{self.reuse}")
        if self.null_correction:
            parts.append("null")
        return "+".join(parts) or "plain"

    def identity(self) -> dict[str, Any]:
        """The fields a resumed run must share with the run it continues."""
        d = asdict(self)
        for key in ("iterations", "out", "resume", "record_every", "record_episodes"):
            d.pop(key)
        return d


@dataclass(frozen=True)
class TrainingResult:
    """The outcome of ``train``.

    Attributes:
        policy: the final gating.
        initial_policy: the gating the run started from.
        metrics: one dict per iteration (see ``metrics.jsonl``).
        out: the output folder (or None).
    """

    policy: GatingPolicy
    initial_policy: GatingPolicy
    metrics: tuple[dict[str, Any], ...] = field(repr=False)
    out: str | None = None


@dataclass
class _State:
    iteration: int
    policy: GatingPolicy
    initial: GatingPolicy
    metrics: list[dict[str, Any]]
    buffer: list[dict[str, np.ndarray]]


def _load_library(config: TrainingConfig) -> PrimitiveLibrary:
    if config.library_file:
        return load_library(config.library_file)
    return default_library()


def _buffer_to_json(buffer: list[dict[str, np.ndarray]]) -> list[dict[str, list]]:
    return [{k: v.tolist() for k, v in entry.items()} for entry in buffer]


def _buffer_from_json(data: list[dict[str, list]]) -> list[dict[str, np.ndarray]]:
    out = []
    for entry in data:
        out.append(
            {
                "phi": np.asarray(entry["phi"], dtype=float),
                "actions": np.asarray(entry["actions"], dtype=np.int64),
                "reward": np.asarray(entry["reward"], dtype=float),
                "log_prob": np.asarray(entry["log_prob"], dtype=float),
            }
        )
    return out


def _write_checkpoint(out: Path, config: TrainingConfig, state: _State) -> None:
    doc = {
        "format": "tabletennis-training-checkpoint",
        "version": CHECKPOINT_VERSION,
        "config": config.identity(),
        "iteration": state.iteration,
        "policy": state.policy.to_dict(),
        "initial_policy": state.initial.to_dict(),
        "metrics": state.metrics,
        "buffer": _buffer_to_json(state.buffer),
    }
    state.policy.save(out / "checkpoints" / f"policy_{state.iteration:04d}.json")
    atomic_write_text(out / "metrics.jsonl", "".join(json.dumps(m) + "\n" for m in state.metrics))
    atomic_write_text(out / "checkpoint.json", json.dumps(doc) + "\n")


def _read_checkpoint(out: Path, config: TrainingConfig) -> _State:
    path = out / "checkpoint.json"
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UsageError(f"checkpoint {path} is truncated or not JSON") from None
    if not isinstance(doc, dict) or doc.get("format") != "tabletennis-training-checkpoint":
        raise UsageError(f"{path} is not a training checkpoint")
    if doc.get("version") != CHECKPOINT_VERSION:
        raise UsageError(f"checkpoint {path} has version {doc.get('version')!r}")
    try:
        saved = dict(doc["config"])
        current = json.loads(json.dumps(config.identity()))
        diff = sorted(k for k in set(saved) | set(current) if saved.get(k) != current.get(k))
        if diff:
            raise UsageError(f"cannot resume {out}: the run used different {', '.join(diff)}")
        return _State(
            iteration=int(doc["iteration"]),
            policy=GatingPolicy.from_dict(doc["policy"], source=str(path)),
            initial=GatingPolicy.from_dict(doc["initial_policy"], source=str(path)),
            metrics=list(doc["metrics"]),
            buffer=_buffer_from_json(doc["buffer"]),
        )
    except (KeyError, TypeError, AttributeError) as exc:
        raise UsageError(f"checkpoint {path} is malformed: missing or bad field {exc}") from None


def _remove_stale_temporaries(out: Path) -> None:
    """Delete the temporary files that a killed run left before their rename."""
    for folder in (out, out / "checkpoints", out / "recordings"):
        remove_stale_temporaries(folder)


def _make_out_folder(out: Path) -> None:
    """Create the output folder (and its parents); ValueError when a file is in the way."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"output folder {out} is a file")
    try:
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), out)
        raise UsageError(f"cannot create output folder {out}: {blocking} is a file") from None


def _update_data(
    state: _State, config: TrainingConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Samples for the update: the current batch, plus re-used ones with importance weights."""
    entries = state.buffer[-(config.reuse + 1) :]
    phi = np.concatenate([e["phi"] for e in entries])
    actions = np.concatenate([e["actions"] for e in entries])
    reward = np.concatenate([e["reward"] for e in entries])
    if len(entries) == 1:
        return phi, actions, reward, None
    behaviour = np.concatenate([e["log_prob"] for e in entries])
    current = log_softmax(phi @ state.policy.weights.T)[np.arange(len(actions)), actions]
    ratio = np.exp(current - behaviour)
    ratio = np.minimum(ratio, IMPORTANCE_CLIP * ratio.mean())
    return phi, actions, reward, ratio / ratio.sum()


def _record(
    config: TrainingConfig, library: PrimitiveLibrary, policy: GatingPolicy, iteration: int
) -> None:
    source = BallSource(config.launcher, config.balls_file)
    rng = np.random.default_rng([config.seed, iteration, 1_000_003])
    incoming = source.draw(iteration * config.record_episodes, config.record_episodes, rng)
    path = Path(config.out) / "recordings" / f"iteration_{iteration:04d}.rrd"
    path.parent.mkdir(parents=True, exist_ok=True)
    record_episodes(
        path,
        library,
        incoming.balls,
        stimulus=incoming.stimulus,
        policy=policy,
        seed=config.seed,
        generalize=config.generalize,
    )


def train(
    config: TrainingConfig,
    progress: Progress | None = None,
    *,
    library: PrimitiveLibrary | None = None,
    backend: Backend | None = None,
    source: BallSource | None = None,
) -> TrainingResult:
    """Train the gating network by REPS as ``config`` says.

    Args:
        config: the run's configuration.
        progress: ``progress(iteration, iterations, {"success_rate": …})`` after each iteration.
        library: the primitive library (default: ``config.library_file`` or the default one).
        backend: runs the batches (default ``LocalBackend()``).
        source: where the balls come from (default: ``config.launcher`` / ``config.balls_file``).

    Returns:
        The ``TrainingResult``.
    """
    library = library if library is not None else _load_library(config)
    source = source or BallSource(config.launcher, config.balls_file)
    source.check()
    out = Path(config.out) if config.out else None
    if out is not None:
        _make_out_folder(out)  # before any work: a bad --out is found at once
    if out is not None and (out / "checkpoint.json").exists() and not config.resume:
        raise UsageError(f"{out} already holds a training run: pass --resume or another --out")
    if out is not None and config.resume:
        _remove_stale_temporaries(out)
    if out is not None and config.resume and (out / "checkpoint.json").exists():
        state = _read_checkpoint(out, config)
        state.policy.check_library(library)
    else:
        policy = initial_policy(config.init, library, temperature=config.temperature)
        state = _State(0, policy, policy, [], [])
    if progress is not None:
        progress(state.iteration, config.iterations, {})

    while state.iteration < config.iterations:
        k = state.iteration
        t0 = time.perf_counter()
        played = play_policy(
            state.policy,
            library,
            episodes=config.episodes_per_iteration,
            source=source,
            seed_key=[config.seed, k],
            start=k * config.episodes_per_iteration,
            batch_size=config.batch_size,
            generalize=config.generalize,
            backend=backend,
            full_horizon=config.full_horizon,
        )
        state.buffer.append(
            {
                "phi": played.phi,
                "actions": played.actions,
                "reward": played.reward,
                "log_prob": played.log_prob,
            }
        )
        state.buffer = state.buffer[-(config.reuse + 1) :]
        phi, actions, reward, q = _update_data(state, config)
        update = reps_gating_update(
            state.policy.weights,
            phi,
            actions,
            reward,
            config.epsilon,
            sample_weights=q,
            constraint_phi=played.phi,
            l2=config.l2,
            entropy_loss=config.entropy_loss,
            null_correction=config.null_correction,
        )
        n = len(played.reward)
        successes = int(played.reward.sum())
        seconds = time.perf_counter() - t0
        metrics = {
            "iteration": k,
            "episodes": n,
            "success_rate": successes / n,
            "ci95": list(wilson_interval(successes, n)),
            "kl": update.reps_kl,
            "eta": None if np.isnan(update.eta) else update.eta,
            "entropy": update.entropy_before,
            "entropy_after": update.entropy_after,
            "gating_kl": update.gating_kl,
            "fit_kl": update.fit_kl,
            "step": update.step,
            "effective_samples": update.effective_samples,
            "update_samples": len(reward),
            "skipped": update.skipped,
            "reason": update.reason,
            "outcomes": played.outcomes,
            "seconds": seconds,
            "episodes_per_second": n / played.seconds if played.seconds > 0 else None,
        }
        state.metrics.append(metrics)
        state.policy = state.policy.with_weights(update.weights)
        state.iteration = k + 1
        if out is not None:
            _write_checkpoint(out, config, state)
            if config.record_every and k % config.record_every == 0:
                _record(config, library, state.policy, k)
        if progress is not None:
            progress(state.iteration, config.iterations, {"success_rate": metrics["success_rate"]})

    if out is not None:
        final = replace(state.policy, name=f"trained({state.initial.name}, {config.method})")
        final.save(out / "policy.json")
        learning_curve(state.metrics, out / "learning_curve.png", title=f"{config.method} REPS")
        state.policy = final
    return TrainingResult(state.policy, state.initial, tuple(state.metrics), config.out)


def strip_timings(metrics: Any) -> Any:
    """``metrics`` without the timing fields (for comparing runs)."""
    return [{k: v for k, v in m.items() if k not in TIMING_KEYS} for m in metrics]
