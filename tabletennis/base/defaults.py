"""Defaults shared by the library and the command line, in a module of the standard library only.

The command line builds its parser (``--help`` included) from these values and from the config
dataclasses' fields (``tabletennis.learning.config``) without importing the simulator, so each
default is stated once, here, and the modules that use it (``tabletennis.policy.gating``,
``tabletennis.policy.learners``, ``tabletennis.runs.evaluation``, ``tabletennis.io.recording``)
import it from here and re-export it under its old name.
"""

from __future__ import annotations

import json
from pathlib import Path

#: Default temperature (m²) of the distance-based prior: π(i | s) ∝ exp(−d_i(s)² / T).
DEFAULT_TEMPERATURE = 0.01
#: Episodes per batch handed to a backend.
DEFAULT_BATCH_SIZE = 250
#: The learners ``tabletennis train --method`` offers (``tabletennis.policy.learners``).
METHODS = ("reps", "reinforce", "enac", "thompson", "linucb")
#: The tuning record whose chosen values are the learners' meta-parameter defaults.
TUNED_PATH = Path(__file__).parents[1] / "policy" / "tuned_learners.json"
#: Physics steps per kept frame in a recording (5 ms at the 1 ms timestep: 200 frames a second).
DEFAULT_STATE_STRIDE = 5
#: Ports of ``rerun --serve-web``: the web viewer (HTTP) and the gRPC proxy that holds the data.
WEB_VIEWER_PORT = 9090
GRPC_PORT = 9876


def tuned_default(method: str, name: str, path: Path = TUNED_PATH) -> float:
    """The meta-parameter ``name`` of ``method`` chosen by ``scripts/tune_learners.py``."""
    record = json.loads(Path(path).read_text())
    try:
        return float(record["chosen"][method][name])
    except KeyError:
        raise ValueError(f"no tuned value of {name!r} for {method!r} in {path}") from None
