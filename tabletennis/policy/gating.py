"""The gating network π(i | s) = softmax(W φ(s)) and its KL-bounded REPS update.

The gating selects, for each incoming ball s, one primitive i of the library. ``GatingPolicy``
holds W (K primitives × D features), the feature map (``tabletennis.policy.features``) and the
fingerprint of the library it belongs to; it saves to and loads from a versioned JSON file.

The update is contextual episodic REPS: ``reps.contextual.contextual_reps`` gives
sample weights p_n ∝ q_n exp((R_n − V(s_n))/η) under KL(p ‖ q) ≤ ε, and a weighted multinomial
logistic regression (warm-started at the old W, L2 towards it) fits the new W. A weighted fit
from a few hundred samples for K·D parameters can move the gating much further than ε (the
sample weights obey the bound, the fitted policy need not), so the step from the old W towards
the fit is shrunk, by bisection, until the fitted gating's mean KL(new ‖ old) over the batch's
stimuli is within ε. Optionally the same line search also bounds the loss of mean entropy per
update (the remedy for premature convergence, as in hierarchical REPS), and samples from earlier
iterations can be re-used with importance weights (``sample_weights``).

The softmax-policy mathematics (the weighted fit, the KL-bounded step, KL and entropy, sampling)
are the pure functions of ``reps.softmax``, shared with the Mountain Car benchmark; this module
adds the gating's own update (``reps_gating_update``), its priors and its file format.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from reps.contextual import contextual_reps
from reps.expected_reward import expected_reward_reps
from reps.softmax import (
    bounded_step,
    fit_weighted_logistic,
    log_softmax,
    mean_entropy,
    mean_kl,
    sample_categorical,
)
from tabletennis.base.defaults import DEFAULT_TEMPERATURE as DEFAULT_TEMPERATURE  # re-exported
from tabletennis.base.errors import UsageError
from tabletennis.base.files import atomic_write_text
from tabletennis.base.limits import MAX_WEIGHT, strict_json
from tabletennis.base.schema import parse_json, require_array, require_mapping
from tabletennis.physics.constants import HITTING_PLANE_X
from tabletennis.policy.features import AFFINE_COLUMNS, StimulusFeatures
from tabletennis.policy.learner_settings import RepsSettings
from tabletennis.stimulus.types import Stimulus

POLICY_FORMAT = "tabletennis-gating-policy"
POLICY_VERSION = 1

#: Names of the built-in initial policies (anything else is read as a policy file).
INITIAL_POLICIES = ("uniform", "distance")


@dataclass(frozen=True)
class GatingUpdate:
    """The result of one REPS update of the gating.

    Attributes:
        weights: the new W (K, D) (the old one when ``skipped``).
        skipped: True when the update was skipped (all rewards equal, or REPS failed).
        reason: why it was skipped ('' otherwise).
        reps_kl: KL(p ‖ q) achieved by the REPS sample weights.
        eta: the temperature η of the REPS dual.
        gating_kl: mean KL(π_new ‖ π_old) over the constraint stimuli (≤ ε).
        entropy_before: mean entropy of π_old on the constraint stimuli (nats).
        entropy_after: mean entropy of π_new on the constraint stimuli (nats).
        step: the accepted step α from the old W towards the weighted fit.
        fit_kl: mean KL(π_fit ‖ π_old) of the unshrunk fit (what an unbounded update would do).
        effective_samples: 1 / Σ p_n², the effective number of REPS-weighted samples.
    """

    weights: np.ndarray = field(repr=False)
    skipped: bool
    reason: str
    reps_kl: float
    eta: float
    gating_kl: float
    entropy_before: float
    entropy_after: float
    step: float
    fit_kl: float
    effective_samples: float


def _skipped(
    weights: np.ndarray,
    entropy: float,
    samples: int,
    reason: str,
    reps_kl: float = 0.0,
    eta: float = float("nan"),
) -> GatingUpdate:
    """The ``GatingUpdate`` that keeps ``weights`` (mean entropy ``entropy`` on the stimuli)."""
    return GatingUpdate(
        weights=weights.copy(),
        skipped=True,
        reason=reason,
        reps_kl=reps_kl,
        eta=eta,
        gating_kl=0.0,
        entropy_before=entropy,
        entropy_after=entropy,
        step=0.0,
        fit_kl=0.0,
        effective_samples=float(samples),
    )


def _weighted_fit(
    weights: np.ndarray,
    phi: np.ndarray,
    actions: np.ndarray,
    p: np.ndarray,
    sample_weights: np.ndarray | None,
    settings: RepsSettings,
) -> np.ndarray:
    """The logistic fit of the gating to the REPS weights ``p`` (null-corrected if asked)."""
    fit = fit_weighted_logistic(phi, actions, p, weights, l2=settings.l2)
    if settings.null_correction:
        q = np.ones(len(p)) if sample_weights is None else np.asarray(sample_weights, dtype=float)
        fit = fit - fit_weighted_logistic(phi, actions, q, weights, l2=settings.l2) + weights
    return fit


def reps_gating_update(
    weights: np.ndarray,
    phi: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    settings: RepsSettings,
    *,
    sample_weights: np.ndarray | None = None,
    constraint_phi: np.ndarray | None = None,
    baseline_features: np.ndarray | None = None,
) -> GatingUpdate:
    """One KL-bounded REPS update of the gating W from (φ(s_n), a_n, R_n) samples.

    Args:
        weights: the current W (K, D).
        phi: stimulus features of the samples (N, D).
        actions: the primitives played (N,).
        rewards: the returns R_n (N,), e.g. 1 for a return and 0 otherwise.
        settings: the KL bound ε (of the sample weights and of the fitted gating), the fit's L2,
            the entropy bound and the null correction (``RepsSettings``; its ``reuse`` is the
            training loop's, which passes the re-used samples' ``sample_weights``).
        sample_weights: optional importance weights q_n of the samples (re-used samples drawn
            under an older gating); uniform when None.
        constraint_phi: stimuli over which the gating's KL and entropy bounds are measured
            (default ``phi``).
        baseline_features: features of REPS's baseline V(s) = νᵀψ(s), (N, d) (default: the
            affine columns of ``phi``; the RBF columns make the dual slow to solve for no gain).

    Returns:
        A ``GatingUpdate``.
    """
    rewards = np.asarray(rewards, dtype=float)
    actions = np.asarray(actions, dtype=np.int64)
    if not np.all(np.isfinite(rewards)):
        raise UsageError("rewards contain NaN or infinity")
    if len(rewards) == 0:
        raise UsageError("no samples: the batch of the gating update is empty")
    cphi = phi if constraint_phi is None else constraint_phi
    log_old = log_softmax(cphi @ weights.T)
    h_old = mean_entropy(log_old)
    if np.ptp(rewards) == 0.0:
        return _skipped(weights, h_old, len(rewards), "all rewards equal")
    baseline = phi[:, AFFINE_COLUMNS] if baseline_features is None else baseline_features
    result = contextual_reps(rewards, baseline, settings.epsilon, sample_weights=sample_weights)
    p = np.asarray(result.weights, dtype=float)
    if not getattr(result, "success", True) or not np.all(np.isfinite(p)) or p.sum() <= 0:
        reps_kl, eta = float(result.kl), float(result.eta)
        return _skipped(weights, h_old, len(rewards), "REPS dual failed", reps_kl, eta)
    fit = _weighted_fit(weights, phi, actions, p, sample_weights, settings)
    fit_kl = mean_kl(log_softmax(cphi @ fit.T), log_old)
    loss = settings.entropy_loss
    min_entropy = None if loss is None else h_old - loss
    new, step = bounded_step(weights, fit, cphi, settings.epsilon, min_entropy=min_entropy)
    log_new = log_softmax(cphi @ new.T)
    p_norm = p / p.sum()
    return GatingUpdate(
        weights=new,
        skipped=False,
        reason="",
        reps_kl=float(result.kl),
        eta=float(result.eta),
        gating_kl=mean_kl(log_new, log_old),
        entropy_before=h_old,
        entropy_after=mean_entropy(log_new),
        step=step,
        fit_kl=fit_kl,
        effective_samples=float(1.0 / np.sum(p_norm * p_norm)),
    )


def model_reps_update(
    weights: np.ndarray, model: np.ndarray, phi: np.ndarray, settings: RepsSettings
) -> GatingUpdate:
    """One model-based REPS update: the gating tilted by a linear reward model, KL ≤ ε.

    The model predicts the reward of every primitive i in every context s_n of the batch,
    R̂(s_n, i) = m_iᵀ φ(s_n); these artificial samples (all K primitives of all N contexts)
    give the REPS policy p(i | s_n) ∝ π_old(i | s_n) exp(R̂(s_n, i) / η) with η from the dual
    of ``reps.expected_reward``. Because R̂ is linear in φ the tilt is a gating exactly:
    W_new = W + M / η, no fit needed; ``bounded_step`` then keeps the mean KL over the contexts
    within ε (and the entropy bound, if any).

    Args:
        weights: the current W (K, D).
        model: the reward model's weights M (K, D), e.g. a ridge regression's posterior mean.
        phi: the contexts' features (N, D) (the batch's stimuli).
        settings: ε and the entropy bound (``RepsSettings``).

    Returns:
        A ``GatingUpdate`` (``fit_kl`` is the REPS policy's KL: the tilt is its own fit).
    """
    log_old = log_softmax(phi @ weights.T)
    h_old = mean_entropy(log_old)
    tilt = expected_reward_reps(phi @ model.T, log_old, settings.epsilon)
    if not np.isfinite(tilt.eta):
        return _skipped(weights, h_old, len(phi), "the model predicts equal rewards")
    loss = settings.entropy_loss
    min_entropy = None if loss is None else h_old - loss
    target = weights + model / tilt.eta
    new, step = bounded_step(weights, target, phi, settings.epsilon, min_entropy=min_entropy)
    log_new = log_softmax(phi @ new.T)
    return GatingUpdate(
        weights=new,
        skipped=False,
        reason="",
        reps_kl=tilt.kl,
        eta=tilt.eta,
        gating_kl=mean_kl(log_new, log_old),
        entropy_before=h_old,
        entropy_after=mean_entropy(log_new),
        step=step,
        fit_kl=tilt.kl,
        effective_samples=float(len(phi)),
    )


def distance_prior_weights(
    hitting_points: np.ndarray, features: StimulusFeatures, temperature: float
) -> np.ndarray:
    """W such that softmax(W φ(s)) = softmax(−‖p(s) − h_i‖² / T) exactly.

    p(s) = (HITTING_PLANE_X, y, z) is the predicted crossing of the hitting plane and h_i the
    hitting point of primitive i. Expanding the square, −‖p − h_i‖² = 2 p·h_i − ‖h_i‖² − ‖p‖²;
    the last term is the same for every i and cancels in the softmax, and the rest is affine in
    the normalised (y_n, z_n) of ``features``.
    """
    if not temperature > 0 or not np.isfinite(temperature):
        raise UsageError(f"temperature must be a positive finite number, got {temperature}")
    h = np.asarray(hitting_points, dtype=float).reshape(-1, 3)
    c, s = features.centre, features.scale
    W = np.zeros((len(h), features.dim))
    W[:, 0] = -((HITTING_PLANE_X - h[:, 0]) ** 2) - h[:, 1] ** 2 - h[:, 2] ** 2
    W[:, 0] += 2.0 * (c[0] * h[:, 1] + c[1] * h[:, 2])
    W[:, 1] = 2.0 * s[0] * h[:, 1]
    W[:, 2] = 2.0 * s[1] * h[:, 2]
    return W / temperature


# ---------------------------------------------------------------------------------------------
# The policy object and its file
# ---------------------------------------------------------------------------------------------


def library_fingerprint(library: Any) -> str:
    """The fingerprint string of a primitive library (attribute or method ``fingerprint``)."""
    fp = library.fingerprint
    return str(fp() if callable(fp) else fp)


@dataclass(frozen=True, eq=False)
class GatingPolicy:
    """π(i | s) = softmax(W φ(s)) over the K primitives of one library.

    Attributes:
        weights: W, shape (K, D).
        features: the feature map φ.
        library_fingerprint: fingerprint of the library the primitives index into.
        name: a label (the initial policy it came from, or a file name).
        physics: the physics profile it was trained under ("" for an untrained policy or a
            file written before profiles existed); for the record.
    """

    weights: np.ndarray
    features: StimulusFeatures = field(default_factory=StimulusFeatures)
    library_fingerprint: str = ""
    name: str = ""
    physics: str = ""

    def __post_init__(self) -> None:
        W = np.array(self.weights, dtype=float)
        if W.ndim != 2 or W.shape[1] != self.features.dim or W.shape[0] < 1:
            raise UsageError(
                f"gating weights must have shape (K, {self.features.dim}), got {W.shape}"
            )
        if not np.all(np.isfinite(W)):
            raise UsageError("gating weights contain NaN or infinity")
        W.setflags(write=False)
        object.__setattr__(self, "weights", W)

    @property
    def num_primitives(self) -> int:
        """K, the number of primitives the gating selects among."""
        return int(self.weights.shape[0])

    def with_weights(self, weights: np.ndarray) -> GatingPolicy:
        """The same policy with new weights W."""
        return replace(self, weights=weights)

    def phi(self, stimulus: Stimulus) -> np.ndarray:
        """Features φ(s) of a batch of stimuli, (N, D)."""
        return self.features(stimulus)

    def log_probabilities(self, stimulus: Stimulus) -> np.ndarray:
        """Log-probabilities log π(· | s) for a batch of stimuli, (N, K)."""
        return log_softmax(self.phi(stimulus) @ self.weights.T)

    def probabilities(self, stimulus: Stimulus) -> np.ndarray:
        """π(· | s) for a batch of stimuli, (N, K); every row sums to one."""
        return np.exp(self.log_probabilities(stimulus))

    def sample(self, stimulus: Stimulus, rng: np.random.Generator) -> np.ndarray:
        """Draw one primitive per stimulus, (N,) int; one uniform draw per stimulus from ``rng``."""
        return sample_categorical(self.probabilities(stimulus), rng)

    def greedy(self, stimulus: Stimulus) -> np.ndarray:
        """The most probable primitive per stimulus, (N,) int."""
        return np.argmax(self.log_probabilities(stimulus), axis=1)

    def check_library(self, library: Any) -> None:
        """Raise ValueError unless this policy belongs to ``library`` (fingerprint and size)."""
        fp = library_fingerprint(library)
        if self.library_fingerprint != fp:
            raise UsageError(
                f"policy {self.name or ''} belongs to library {self.library_fingerprint[:12]!r}, "
                f"not to the library in use {fp[:12]!r}"
            )
        if len(library) != self.num_primitives:
            raise UsageError(
                f"policy has {self.num_primitives} primitives, the library {len(library)}"
            )

    # -- file -------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of the policy file."""
        return {
            "format": POLICY_FORMAT,
            "version": POLICY_VERSION,
            "library_fingerprint": self.library_fingerprint,
            "num_primitives": self.num_primitives,
            "name": self.name,
            **({"physics": self.physics} if self.physics else {}),
            "features": self.features.to_dict(),
            "weights": self.weights.tolist(),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the policy file atomically (JSON; floats round-trip exactly)."""
        atomic_write_text(path, strict_json(self.to_dict()) + "\n")

    @classmethod
    def from_dict(cls, data: Any, source: str = "policy") -> GatingPolicy:
        """Rebuild from ``to_dict`` output; ValueError naming the problem otherwise."""
        if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
            raise UsageError(f"{source} is not a gating policy file")
        if data.get("version") != POLICY_VERSION:
            raise UsageError(
                f"{source} has policy file version {data.get('version')!r}, "
                f"this program reads version {POLICY_VERSION}"
            )
        features = StimulusFeatures.from_dict(
            require_mapping(data.get("features"), "features", source), source
        )
        weights = require_array(
            data.get("weights"), "weights", source, (None, features.dim), max_abs=MAX_WEIGHT
        )
        for key in ("library_fingerprint", "name"):
            if not isinstance(data.get(key), str):
                raise UsageError(f"{source} is malformed: field {key!r} must be a string")
        physics = data.get("physics", "")
        if not isinstance(physics, str):
            raise UsageError(f"{source} is malformed: field 'physics' must be a string")
        policy = cls(weights, features, data["library_fingerprint"], data["name"], physics)
        if policy.num_primitives != data.get("num_primitives"):
            raise UsageError(f"{source} is malformed: weights do not match num_primitives")
        return policy

    @classmethod
    def load(cls, path: str | os.PathLike) -> GatingPolicy:
        """Read a policy file; ValueError for a missing, truncated or wrong-version file."""
        path = Path(path)
        try:
            text = path.read_text()
        except (FileNotFoundError, NotADirectoryError):
            raise UsageError(f"policy file {path} does not exist") from None
        except IsADirectoryError:
            raise UsageError(f"policy file {path} is a folder") from None
        except UnicodeDecodeError:
            raise UsageError(f"policy file {path} is not a text (JSON) file") from None
        try:
            data = parse_json(text, f"policy file {path}")
        except json.JSONDecodeError:
            raise UsageError(f"policy file {path} is truncated or not JSON") from None
        return cls.from_dict(data, source=f"policy file {path}")


def initial_policy(
    name: str,
    library: Any,
    *,
    features: StimulusFeatures | None = None,
    temperature: float = DEFAULT_TEMPERATURE,
) -> GatingPolicy:
    """An initial gating for ``library``: 'uniform', 'distance', or a saved policy file.

    Args:
        name: 'uniform' (W = 0), 'distance' (π(i | s) ∝ exp(−‖p(s) − h_i‖² / T), the primitive
            whose hitting point is closest gets most probability) or the path of a policy file
            (which must belong to ``library``).
        library: the primitive library (``hitting_points`` (K, 3), ``fingerprint``, ``len``).
        features: the feature map (default ``StimulusFeatures()``).
        temperature: T of the distance prior (m²).

    Returns:
        The policy.
    """
    features = features or StimulusFeatures()
    fp = library_fingerprint(library)
    if name == "uniform":
        return GatingPolicy(np.zeros((len(library), features.dim)), features, fp, "uniform")
    if name == "distance":
        W = distance_prior_weights(library.hitting_points, features, temperature)
        return GatingPolicy(W, features, fp, f"distance(T={temperature:g})")
    path = Path(name)
    if not path.exists():
        raise UsageError(
            f"unknown initial policy {name!r}: expected one of {', '.join(INITIAL_POLICIES)} "
            "or a policy file"
        )
    policy = GatingPolicy.load(path)
    policy.check_library(library)
    return policy
