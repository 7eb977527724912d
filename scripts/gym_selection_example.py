"""Train the gating through the Gymnasium API with REINFORCE, beside REPS on the same budget.

The learner sees only the Gymnasium interface: the vectorised ``tabletennis/PrimitiveSelection-v0``
(``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``), whose observations are
the stimulus features φ(s) and whose actions are primitive indices. It is a softmax policy
π(a | s) = softmax(W φ(s)) trained by REINFORCE (likelihood-ratio policy gradient with the
batch's mean reward as baseline, plain gradient ascent). REPS
(``tabletennis.learning.training.train``)
gets the same number of training balls, in the same batches, from the same initial gating.
Both final policies, and the initial one, are then evaluated by ``evaluate`` on the same fresh
balls (seed ``--eval-seed``).

    PYTHONPATH=. python scripts/gym_selection_example.py --iterations 4 --balls-per-iteration 100
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np

import tabletennis.envs.gym  # noqa: F401  (registers the environments)
from reps.softmax import sample_categorical, softmax_probabilities
from tabletennis.learning.training import TrainingConfig, train
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library
from tabletennis.runs.evaluation import evaluate


def reinforce(
    weights: np.ndarray, iterations: int, balls: int, lr: float, seed: int
) -> tuple[np.ndarray, list[float]]:
    """REINFORCE on the vectorised selection environment; returns W and the batch returns."""
    env = gymnasium.make_vec(
        "tabletennis/PrimitiveSelection-v0",
        num_envs=balls,
        vectorization_mode="vector_entry_point",
    )
    rng = np.random.default_rng([seed, 1])
    W = np.array(weights, dtype=float)
    returns = []
    obs, _ = env.reset(seed=seed)
    for _ in range(iterations):
        probs = softmax_probabilities(W, obs)
        actions = sample_categorical(probs, rng)
        next_obs, rewards, _, _, _ = env.step(actions)
        advantage = rewards - rewards.mean()
        score = -probs
        score[np.arange(len(actions)), actions] += 1.0  # ∇_logits log π(a | s)
        W += lr * (advantage[:, None] * score).T @ obs / len(actions)
        returns.append(float(rewards.mean()))
        obs = next_obs
    env.close()
    return W, returns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--balls-per-iteration", type=int, default=100)
    parser.add_argument("--init", default="uniform", help="initial gating: uniform or distance")
    parser.add_argument("--lr", type=float, default=20.0, help="REINFORCE step size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=500)
    parser.add_argument("--eval-seed", type=int, default=1000)
    args = parser.parse_args()
    library = default_library()
    start = initial_policy(args.init, library)
    budget = args.iterations * args.balls_per_iteration

    W, returns = reinforce(
        start.weights, args.iterations, args.balls_per_iteration, args.lr, args.seed
    )
    pg_policy = start.with_weights(W)
    reps = train(
        TrainingConfig(
            init=args.init,
            iterations=args.iterations,
            episodes_per_iteration=args.balls_per_iteration,
            batch_size=args.balls_per_iteration,
            seed=args.seed,
        ),
        library=library,
    )
    print(f"training budget: {budget} balls ({args.iterations} x {args.balls_per_iteration})")
    print(f"REINFORCE batch success during training: {', '.join(f'{r:.2f}' for r in returns)}")
    print(f"evaluation: {args.eval_episodes} balls, seed {args.eval_seed}, sampled from π")
    for name, policy in (
        (f"initial ({args.init})", start),
        ("REINFORCE (Gymnasium)", pg_policy),
        ("REPS", reps.policy),
    ):
        res = evaluate(policy, episodes=args.eval_episodes, library=library, seed=args.eval_seed)
        lo, hi = res.ci95
        print(f"  {name:<24} success {res.success_rate:.3f}  (95% CI {lo:.3f}-{hi:.3f})")


if __name__ == "__main__":
    main()
