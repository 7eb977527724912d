"""The folder of a training run: its checkpoint, the files of each iteration, and resuming it.

Files in the run's folder: ``metrics.jsonl`` (one line per iteration), ``policy.json`` (the
final gating), ``checkpoints/policy_KKKK.json`` (the gating after each iteration),
``checkpoint.json`` (everything needed to resume: the iteration counter, the gating, the
metrics, the re-use buffer and the learner's state; all randomness is a function of the seed and
the iteration, so nothing else is needed), ``learning_curve.png`` and ``recordings/``. Every file
is written atomically (temp file, fsync, rename), so a run killed at any moment resumes and gives
the same metrics as an uninterrupted run (timings aside). ``checkpoint.json`` is written once
before the first iteration too, so a folder with a run in it is always recognisable; it holds
the run's options (``TrainingConfig.options``, the flat form; ``resume_config`` rebuilds the
configuration from it) and the sha256 of its input files (balls, library, initial policy),
which a resume checks.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tabletennis.base.errors import UsageError
from tabletennis.base.files import (
    atomic_write_text,
    check_writable_folder,
    remove_stale_temporaries,
)
from tabletennis.base.limits import MAX_COUNT, check_episodes, strict_json
from tabletennis.base.schema import (
    parse_json,
    require_array,
    require_list,
    require_mapping,
    require_number,
)
from tabletennis.learning.config import FLAT_ORDER, RESUMABLE_CHANGES, TrainingConfig
from tabletennis.physics.profiles import LEGACY_PROFILE
from tabletennis.policy.gating import GatingPolicy
from tabletennis.policy.learners import state_from_json, state_to_json

CHECKPOINT_VERSION = 1


#: What a checkpoint that lacks an option was trained with: runs from before the physics
#: profiles ran under ``ittf``, runs from before REPS's reward model were sample-based REPS.
LEGACY_OPTIONS = {"physics": LEGACY_PROFILE, "reps_model": "none"}


@dataclass
class RunState:
    """Where a run stands after ``iteration`` iterations: what a checkpoint holds.

    Attributes:
        iteration: the iterations done.
        policy: the current gating.
        initial: the gating the run started from.
        metrics: one dict per iteration done.
        buffer: the samples of the last iterations (for re-use), one dict of arrays each.
        learner_state: the learner's state (e.g. a posterior).
    """

    iteration: int
    policy: GatingPolicy
    initial: GatingPolicy
    metrics: list[dict[str, Any]]
    buffer: list[dict[str, np.ndarray]]
    learner_state: dict[str, np.ndarray] = field(default_factory=dict)


def _buffer_to_json(buffer: list[dict[str, np.ndarray]]) -> list[dict[str, list]]:
    return [{k: v.tolist() for k, v in entry.items()} for entry in buffer]


def _buffer_from_json(
    data: Any, source: str, policy: GatingPolicy, keep: int
) -> list[dict[str, np.ndarray]]:
    """The re-use buffer of a checkpoint, every field checked (``UsageError`` naming it).

    Each entry holds the samples of one iteration: features of the policy's dimension, actions
    that index its primitives, finite rewards and log-probabilities ≤ 0; at most ``keep``
    entries (the run's re-use plus one).
    """
    entries = require_list(data, "buffer", source)
    if len(entries) > keep:
        raise UsageError(
            f"{source} is malformed: field 'buffer' holds {len(entries)} iterations, the run "
            f"keeps at most {keep}"
        )
    out = []
    for i, entry in enumerate(entries):
        entry = require_mapping(entry, f"buffer[{i}]", source)
        phi = require_array(
            entry.get("phi"), f"buffer[{i}].phi", source, (None, policy.features.dim)
        )
        n = len(phi)
        actions = require_array(
            entry.get("actions"), f"buffer[{i}].actions", source, (n,), integer=True
        )
        if n and not (actions.min() >= 0 and actions.max() < policy.num_primitives):
            raise UsageError(
                f"{source} is malformed: field 'buffer[{i}].actions' must be primitives 0 to "
                f"{policy.num_primitives - 1}, found {actions.min()}..{actions.max()}"
            )
        reward = require_array(entry.get("reward"), f"buffer[{i}].reward", source, (n,))
        log_prob = require_array(entry.get("log_prob"), f"buffer[{i}].log_prob", source, (n,))
        if np.any(log_prob > 0):
            raise UsageError(
                f"{source} is malformed: field 'buffer[{i}].log_prob' must be <= 0 "
                "(log-probabilities)"
            )
        out.append({"phi": phi, "actions": actions, "reward": reward, "log_prob": log_prob})
    return out


def check_run_size(config: TrainingConfig, feature_dim: int, source: str) -> None:
    """Refuse, before any work, a run whose counts exceed ``MAX_COUNT`` or the memory.

    An iteration holds its episodes and those of the ``reuse`` iterations before it.

    Args:
        config: the run's configuration.
        feature_dim: the gating's feature dimension D.
        source: where the counts come from, for the message (an option or a checkpoint).
    """
    for name in ("iterations", "episodes_per_iteration", "batch_size", "record_episodes"):
        value = getattr(config, name)
        if value > MAX_COUNT:
            raise UsageError(f"{source}: {name} must be at most {MAX_COUNT}, got {value}")
    held = config.episodes_per_iteration * (config.reps.reuse + 1)
    what = f"{source}: {config.episodes_per_iteration} episodes per iteration"
    check_episodes(held, feature_dim, what)


def file_fingerprint(path: str | Path) -> str:
    """The sha256 of a file's content (hex)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def input_fingerprints(config: TrainingConfig) -> dict[str, str]:
    """The sha256 of each input file of the run: balls file, library file, initial policy file."""
    files = {
        "balls_file": config.balls_file,
        "library_file": config.library_file,
        "init": config.init if config.init not in ("uniform", "distance") else None,
    }
    return {
        key: file_fingerprint(path) for key, path in files.items() if path and Path(path).is_file()
    }


def write_checkpoint(
    out: Path, config: TrainingConfig, state: RunState, inputs: dict[str, str]
) -> None:
    """Write ``checkpoint.json`` and, after an iteration, its policy and ``metrics.jsonl``."""
    doc = {
        "format": "tabletennis-training-checkpoint",
        "version": CHECKPOINT_VERSION,
        "config": config.options(),
        "inputs": inputs,
        "iteration": state.iteration,
        "policy": state.policy.to_dict(),
        "initial_policy": state.initial.to_dict(),
        "metrics": state.metrics,
        "buffer": _buffer_to_json(state.buffer),
        "learner_state": state_to_json(state.learner_state),
    }
    if state.iteration > 0:  # the first checkpoint only marks the folder as a run's
        state.policy.save(out / "checkpoints" / f"policy_{state.iteration:04d}.json")
        atomic_write_text(
            out / "metrics.jsonl", "".join(strict_json(m) + "\n" for m in state.metrics)
        )
    atomic_write_text(out / "checkpoint.json", strict_json(doc) + "\n")


def checkpoint_document(out: Path) -> dict[str, Any]:
    """The parsed ``checkpoint.json`` of ``out`` (format and version checked)."""
    path = out / "checkpoint.json"
    if not out.is_dir():
        raise UsageError(f"cannot resume {out}: no such folder")
    if not path.is_file():
        raise UsageError(f"cannot resume {out}: it holds no training run (no checkpoint.json)")
    try:
        doc = parse_json(path.read_text(), f"checkpoint {path}")
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UsageError(f"checkpoint {path} is truncated or not JSON") from None
    if not isinstance(doc, dict) or doc.get("format") != "tabletennis-training-checkpoint":
        raise UsageError(f"{path} is not a training checkpoint")
    if doc.get("version") != CHECKPOINT_VERSION:
        raise UsageError(f"checkpoint {path} has version {doc.get('version')!r}")
    if not isinstance(doc.get("config"), dict):
        raise UsageError(f"checkpoint {path} is malformed: missing or bad field 'config'")
    return doc


def _differences(saved: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """``name (run: X, now: Y)`` for each key whose value differs (missing keys: defaults)."""
    defaults = {name: f.default for name, f in TrainingConfig.flat_fields().items()}
    current = json.loads(json.dumps(current))
    out = []
    for key in sorted(current):
        was = saved.get(key, defaults.get(key))
        if was != current[key]:
            out.append(f"{key} (run: {was!r}, now: {current[key]!r})")
    return out


def resume_config(out: str | Path, given: dict[str, Any]) -> TrainingConfig:
    """The configuration of the run in ``out``, with the options given again checked.

    Args:
        out: the run's folder.
        given: the options given explicitly (by flat name, ``TrainingConfig.flat``); those a resume
            may change (``RESUMABLE_CHANGES``) replace the run's, every other one must equal it.

    Returns:
        The run's ``TrainingConfig`` with ``resume=True``.

    Raises:
        UsageError: no run in ``out``, a damaged checkpoint, or an option that differs.
    """
    out = Path(out)
    saved = LEGACY_OPTIONS | checkpoint_document(out)["config"]
    known = set(FLAT_ORDER) - {"out", "resume"}
    options = {k: v for k, v in saved.items() if k in known}
    fixed = {k: v for k, v in given.items() if k not in RESUMABLE_CHANGES}
    diff = _differences(options, fixed)
    if diff:
        raise UsageError(f"cannot resume {out}: the run used different {'; '.join(diff)}")
    try:
        return TrainingConfig.from_flat(options | given | {"out": str(out), "resume": True})
    except TypeError as exc:
        raise UsageError(f"checkpoint {out / 'checkpoint.json'} is malformed: {exc}") from None


def read_checkpoint(out: Path, config: TrainingConfig) -> RunState:
    """The state of the run in ``out``, checked against ``config`` (``UsageError`` naming why)."""
    path = out / "checkpoint.json"
    doc = checkpoint_document(out)
    try:
        saved = LEGACY_OPTIONS | dict(doc["config"])
        diff = _differences(saved, config.identity())
        if diff:
            raise UsageError(f"cannot resume {out}: the run used different {'; '.join(diff)}")
        inputs = doc.get("inputs", {})
        for key, digest in sorted(input_fingerprints(config).items()):
            if key in inputs and inputs[key] != digest:
                raise UsageError(
                    f"cannot resume {out}: the {key.replace('_', ' ')} "
                    f"{getattr(config, key)} changed since the run started (its sha256 differs)"
                )
        source = f"checkpoint {path}"
        iteration = int(require_number(doc.get("iteration"), "iteration", source, low=0,
                                       integer=True))  # fmt: skip
        policy = GatingPolicy.from_dict(doc.get("policy"), source=f"{source} (field 'policy')")
        initial = GatingPolicy.from_dict(
            doc.get("initial_policy"), source=f"{source} (field 'initial_policy')"
        )
        metrics = require_list(doc.get("metrics"), "metrics", source)
        if len(metrics) != iteration or not all(
            isinstance(m, dict) and m.get("iteration") == k for k, m in enumerate(metrics)
        ):
            raise UsageError(
                f"{source} is malformed: field 'metrics' must hold one object per iteration "
                f"({iteration}), numbered from 0"
            )
        check_run_size(config, policy.features.dim, source)
        template = config.learner().initial_state(policy.weights)
        return RunState(
            iteration=iteration,
            policy=policy,
            initial=initial,
            metrics=metrics,
            buffer=_buffer_from_json(doc.get("buffer"), source, policy, config.reps.reuse + 1),
            learner_state=state_from_json(doc.get("learner_state", {}), template, source),
        )
    except (KeyError, TypeError, AttributeError) as exc:
        raise UsageError(f"checkpoint {path} is malformed: missing or bad field {exc}") from None


def remove_run_temporaries(out: Path) -> None:
    """Delete the temporary files that a killed run left before their rename (only ours)."""
    for folder in (out, out / "checkpoints", out / "recordings"):
        remove_stale_temporaries(folder)


def make_run_folder(out: Path) -> None:
    """Create the output folder (and its parents); ValueError when a file is in the way."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"output folder {out} is a file")
    blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise UsageError(f"cannot create output folder {out}: {blocking} is a file")
    check_writable_folder(out, f"output folder {out}")
    try:
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), out)
        raise UsageError(f"cannot create output folder {out}: {blocking} is a file") from None
    check_writable_folder(out / "checkpoints", f"output folder {out}")
