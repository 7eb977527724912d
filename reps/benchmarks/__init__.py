"""The paper's benchmark problems and the methods REPS is compared with, apart from the library.

The toy problems of Figure 1 and random MDPs (``toy``), the learning-curve harness
(``learning_curves``), vanilla policy gradient and Natural Actor-Critic (``baselines``, tuned
meta-parameters in ``tuned_baselines.json``), Mountain Car (``mountain_car``) with its tile coder
(``tile_coding``), SARSA(λ) (``sarsa``) and REPS policy iteration on Mountain Car
(``mountain_car_reps``). Built on :mod:`reps`; numpy and scipy only.
"""

from reps.benchmarks.baselines import (
    TUNED_PATH,
    GradientConfig,
    NaturalActorCritic,
    VanillaPolicyGradient,
    tuned_config,
)
from reps.benchmarks.learning_curves import Learner, learning_curves
from reps.benchmarks.mountain_car import VectorMountainCar, default_tile_coder
from reps.benchmarks.mountain_car import step as mountain_car_step
from reps.benchmarks.mountain_car_reps import RepsMountainCarConfig, reps_mountain_car
from reps.benchmarks.sarsa import SarsaConfig, sarsa_lambda
from reps.benchmarks.tile_coding import TileCoder
from reps.benchmarks.toy import double_chain, random_mdp, random_policies, single_chain, two_state

__all__ = [
    "TUNED_PATH",
    "GradientConfig",
    "Learner",
    "NaturalActorCritic",
    "RepsMountainCarConfig",
    "SarsaConfig",
    "TileCoder",
    "VanillaPolicyGradient",
    "VectorMountainCar",
    "default_tile_coder",
    "double_chain",
    "learning_curves",
    "mountain_car_step",
    "random_mdp",
    "random_policies",
    "reps_mountain_car",
    "sarsa_lambda",
    "single_chain",
    "tuned_config",
    "two_state",
]
