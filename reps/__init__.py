"""Relative Entropy Policy Search (Peters, Mülling, Altun, AAAI 2010): the library.

The REPS duals (``reps.dual``), contextual episodic REPS (``reps.contextual``), the model-based
update (``reps.model_based``, Table 1), sample-based policy iteration (``reps.policy_iteration``,
Table 2), tabular MDPs with exact evaluation (``reps.mdp``), softmax-policy mathematics
(``reps.softmax``) and the input checks (``reps.validation``). The paper's benchmark problems and
baselines are in :mod:`reps.benchmarks`, which this package does not import.

The function ``reps.softmax.softmax`` is not re-exported here: ``reps.softmax`` would then be the
function rather than the module.

numpy and scipy only: this package never imports tabletennis, mujoco, dm_control or rerun.
"""

import os as _os

# One BLAS thread unless the caller chose otherwise (set before numpy is first imported): with
# OpenBLAS a product such as (3000, 810) @ (810, 3) rounds differently on 1 and 2 threads, so a
# seeded run (e.g. Mountain Car REPS) would depend on the machine's core count.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from reps.contextual import ContextualResult, contextual_reps
from reps.dual import DualSolution, actor_update, contextual_dual, reps_dual, solve_dual
from reps.mdp import (
    TabularMDP,
    Transitions,
    average_reward,
    optimal_average_reward,
    sample_stationary,
    simulate,
    state_action_distribution,
    stationary_distribution,
    stationary_distributions,
    uniform_policy,
)
from reps.model_based import ModelBasedResult, model_based_update
from reps.policy_iteration import (
    BellmanDualResult,
    PolicyIterationResult,
    REPSLearner,
    Samples,
    policy_iteration_update,
    solve_bellman_dual,
)
from reps.softmax import (
    bounded_logit_step,
    bounded_step,
    chosen_statistics,
    fit_weighted_logistic,
    gumbel_max_sample,
    inverse_cdf_sample,
    largest_feasible_step,
    log_softmax,
    mean_entropy,
    mean_kl,
    sample_categorical,
    softmax_probabilities,
    weighted_log_likelihood,
    weighted_log_partition,
)
from reps.validation import (
    check_distribution,
    check_epsilon,
    check_finite_array,
    check_matrix,
    check_sample_weights,
)

__all__ = [
    "BellmanDualResult",
    "ContextualResult",
    "DualSolution",
    "ModelBasedResult",
    "PolicyIterationResult",
    "REPSLearner",
    "Samples",
    "TabularMDP",
    "Transitions",
    "actor_update",
    "average_reward",
    "bounded_logit_step",
    "bounded_step",
    "check_distribution",
    "check_epsilon",
    "check_finite_array",
    "check_matrix",
    "check_sample_weights",
    "chosen_statistics",
    "contextual_dual",
    "contextual_reps",
    "fit_weighted_logistic",
    "gumbel_max_sample",
    "inverse_cdf_sample",
    "largest_feasible_step",
    "log_softmax",
    "mean_entropy",
    "mean_kl",
    "model_based_update",
    "optimal_average_reward",
    "policy_iteration_update",
    "reps_dual",
    "sample_categorical",
    "sample_stationary",
    "simulate",
    "softmax_probabilities",
    "solve_bellman_dual",
    "solve_dual",
    "state_action_distribution",
    "stationary_distribution",
    "stationary_distributions",
    "uniform_policy",
    "weighted_log_likelihood",
    "weighted_log_partition",
]
