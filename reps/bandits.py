"""Linear contextual bandits: per-arm Bayesian linear regression and Thompson sampling.

Each arm i (a primitive) has a reward model R = θ_iᵀ φ(s) + noise, noise ~ N(0, σ²), with the
prior θ_i ~ N(m_i, λ⁻¹ I). The posterior is Gaussian with precision A_i = λ I + Σ φ φᵀ / σ²
and A_i μ_i = b_i = λ m_i + Σ φ R / σ² (sums over the samples in which arm i was played); it
is kept in this natural form (A, b), so an update is a sum and sequential updates equal one
batch update exactly. Thompson sampling plays the arm that is best under a draw
θ̃ ~ N(μ, A⁻¹) of the posterior.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reps.validation import check_finite_array, check_positive


@dataclass(frozen=True)
class LinearPosterior:
    """The Gaussian posterior of K arms' linear reward models in natural form.

    Attributes:
        precision: A, shape (K, D, D), symmetric positive definite.
        shift: b = A μ, shape (K, D).
    """

    precision: np.ndarray = field(repr=False)
    shift: np.ndarray = field(repr=False)

    @classmethod
    def prior(cls, mean: np.ndarray, prior_precision: float) -> LinearPosterior:
        """The prior θ_i ~ N(mean_i, λ⁻¹ I) of every arm; ``mean`` is (K, D)."""
        prior_precision = check_positive("prior precision", prior_precision)
        mean = check_finite_array("mean", mean, 2)
        k, d = mean.shape
        return cls(np.tile(prior_precision * np.eye(d), (k, 1, 1)), prior_precision * mean)

    @property
    def mean(self) -> np.ndarray:
        """The posterior means μ_i = A_i⁻¹ b_i, shape (K, D)."""
        return np.linalg.solve(self.precision, self.shift[..., None])[..., 0]

    def update(
        self, phi: np.ndarray, arms: np.ndarray, rewards: np.ndarray, noise_variance: float
    ) -> LinearPosterior:
        """The posterior after observing rewards R_n of arms a_n in contexts φ_n (conjugate).

        Args:
            phi: contexts (N, D).
            arms: arms played (N,) in [0, K).
            rewards: rewards (N,).
            noise_variance: σ² > 0.

        Returns:
            The new ``LinearPosterior``.
        """
        noise_variance = check_positive("noise variance", noise_variance)
        k, d = self.shift.shape
        phi = check_finite_array("phi", phi, 2)
        rewards = check_finite_array("rewards", rewards, 1)
        arms = np.asarray(arms)
        if phi.shape[1] != d or arms.shape != (len(phi),) or rewards.shape != (len(phi),):
            raise ValueError(
                f"phi {phi.shape}, arms {arms.shape} and rewards {rewards.shape} disagree (D = {d})"
            )
        if arms.size and not (
            np.issubdtype(arms.dtype, np.integer) and arms.min() >= 0 and arms.max() < k
        ):
            raise ValueError(f"arms must be integers in [0, {k})")
        onehot = np.zeros((len(arms), k))
        onehot[np.arange(len(arms)), arms] = 1.0
        gram = np.einsum("nk,nd,ne->kde", onehot, phi, phi)
        moment = onehot.T @ (phi * np.asarray(rewards, dtype=float)[:, None])
        return LinearPosterior(
            self.precision + gram / noise_variance, self.shift + moment / noise_variance
        )

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One draw θ̃_i ~ N(μ_i, A_i⁻¹) per arm, shape (K, D) (K·D standard normals)."""
        chol = np.linalg.cholesky(self.precision)  # A = L Lᵀ, so L⁻ᵀ z ~ N(0, A⁻¹)
        z = rng.standard_normal(self.shift.shape)
        noise = np.linalg.solve(np.swapaxes(chol, 1, 2), z[..., None])[..., 0]
        return self.mean + noise

    def predictive_std(self, phi: np.ndarray) -> np.ndarray:
        """√(φᵀ A_i⁻¹ φ), the posterior std of each arm's mean reward, (N, K)."""
        cov = np.linalg.inv(self.precision)
        return np.sqrt(np.einsum("nd,kde,ne->nk", phi, cov, phi))

    def selection_probabilities(
        self, phi: np.ndarray, rng: np.random.Generator, draws: int = 256
    ) -> np.ndarray:
        """Monte-Carlo estimate of Thompson's P(i = argmax_j θ̃_jᵀ φ) per context, (N, K).

        Args:
            phi: contexts (N, D).
            rng: the generator of the draws.
            draws: number of posterior draws.

        Returns:
            The estimated selection probabilities (rows sum to one).
        """
        k = self.shift.shape[0]
        counts = np.zeros((len(phi), k))
        rows = np.arange(len(phi))
        for _ in range(draws):
            counts[rows, np.argmax(phi @ self.sample(rng).T, axis=1)] += 1.0
        return counts / draws
