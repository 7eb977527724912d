"""Relative Entropy Policy Search (Peters, Mülling, Altun, AAAI 2010): the library.

The REPS duals (``reps.dual``), contextual episodic REPS (``reps.contextual``), the model-based
update (``reps.model_based``, Table 1), sample-based policy iteration (``reps.policy_iteration``,
Table 2), tabular MDPs with exact evaluation (``reps.mdp``), softmax-policy mathematics
(``reps.softmax``) and the input checks (``reps.validation``). The paper's benchmark problems and
baselines are in :mod:`reps.benchmarks`, which this package does not import.

Importing the package defaults the BLAS libraries to one thread (:mod:`reps.threads`) and
loads nothing else: the names below, and those modules as attributes (``reps.dual``), are
imported on first use, so ``import reps`` (and ``import tabletennis``, which shares the thread
default) neither loads numpy before the default is set nor pays for scipy.

The function ``reps.softmax.softmax`` is not re-exported here: ``reps.softmax`` would then be the
function rather than the module.

numpy and scipy only: this package never imports tabletennis, mujoco, dm_control or rerun.
"""

import importlib

from reps.threads import limit_blas_threads

limit_blas_threads()

#: Each re-exported name and the module that defines it.
_EXPORTS = {
    "ContextualResult": "reps.contextual",
    "contextual_reps": "reps.contextual",
    "DualSolution": "reps.dual",
    "actor_update": "reps.dual",
    "contextual_dual": "reps.dual",
    "reps_dual": "reps.dual",
    "solve_dual": "reps.dual",
    "TabularMDP": "reps.mdp",
    "Transitions": "reps.mdp",
    "average_reward": "reps.mdp",
    "optimal_average_reward": "reps.mdp",
    "sample_stationary": "reps.mdp",
    "simulate": "reps.mdp",
    "state_action_distribution": "reps.mdp",
    "stationary_distribution": "reps.mdp",
    "stationary_distributions": "reps.mdp",
    "uniform_policy": "reps.mdp",
    "ModelBasedResult": "reps.model_based",
    "model_based_update": "reps.model_based",
    "BellmanDualResult": "reps.policy_iteration",
    "PolicyIterationResult": "reps.policy_iteration",
    "REPSLearner": "reps.policy_iteration",
    "Samples": "reps.policy_iteration",
    "policy_iteration_update": "reps.policy_iteration",
    "solve_bellman_dual": "reps.policy_iteration",
    "FitOptions": "reps.softmax",
    "bounded_logit_step": "reps.softmax",
    "bounded_step": "reps.softmax",
    "chosen_statistics": "reps.softmax",
    "fit_weighted_logistic": "reps.softmax",
    "gumbel_max_sample": "reps.softmax",
    "inverse_cdf_sample": "reps.softmax",
    "largest_feasible_step": "reps.softmax",
    "log_softmax": "reps.softmax",
    "mean_entropy": "reps.softmax",
    "mean_kl": "reps.softmax",
    "sample_categorical": "reps.softmax",
    "softmax_probabilities": "reps.softmax",
    "weighted_log_likelihood": "reps.softmax",
    "weighted_log_partition": "reps.softmax",
    "check_distribution": "reps.validation",
    "check_epsilon": "reps.validation",
    "check_finite_array": "reps.validation",
    "check_matrix": "reps.validation",
    "check_sample_weights": "reps.validation",
}

#: The library's modules, reachable as attributes of the package.
_MODULES = ("contextual", "dual", "mdp", "model_based", "policy_iteration", "softmax", "validation")

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> object:
    """Import a re-exported name, or one of the library's modules, on first use."""
    if name in _MODULES:
        return importlib.import_module(f"reps.{name}")
    if name not in _EXPORTS:
        raise AttributeError(f"module 'reps' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS, *_MODULES})
