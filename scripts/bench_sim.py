"""Benchmark the batched simulator and the whole episode pipeline against the physics limit.

In one run, on the arm scene and ``EPISODE_STEPS`` steps per episode, on one core and on all
cores (the process is pinned to one core, then to all of them, before anything that starts
threads is built, so the one-core run really has one):

- the physics limit: raw ``mujoco.rollout`` steps per second with zero controls (persistent
  pool, preallocated outputs), the issue's definition; also the raw rollout of the pipeline's own
  controls (the same strokes, so the same contacts), which separates the cost of the physics of
  real strokes from the pipeline's own overhead;
- the batched simulator: ``BatchSimulator.run`` (initial states, chunked rollouts, labels) on
  those same controls;
- the pipeline: ``tabletennis.runs.evaluation.play_policy`` with the distance prior on the local
  backend (launch with its ball-only hitting-plane prediction, features, gating, stroke planning
  with generalisation, controls, batched simulation, labelling) in episodes and arm-scene steps
  per second, in both simulation modes side by side: the decisive one (the default: the full
  scene only from the stroke's start until the ball is out of the arm's way, then the ball alone
  until the label is final) and ``full_horizon`` (every episode's whole horizon in the full
  scene, the reference); the limit stays the raw rollout of the zero-control full-horizon
  episode, so ``pipeline_over_limit`` can exceed 1;
- the physics steps per episode of each mode (full scene, ball scene);
- the ratios pipeline / limit and all cores / one core, the CPU time of each pipeline stage per
  episode (one core), the ratio the pipeline would reach if all its Python were free (the limit
  against the launch's and the stroke's physics: ``physics_bound_over_limit``), and the peak
  resident memory of the process.

Repeats interleave the measurements so that load from other processes hits them alike; rates
are the best of ``--repeats`` (also the median), and the ``_paired`` ratios are the median of
each repeat's own ratio (its two measurements ran minutes apart at most, not a whole run).
Wall-clock ratios on a machine that others load are noisy: the CPU-time ratios are steadier.

    python scripts/bench_sim.py [--episodes 250] [--batch-size 250] [--repeats 3]
        [--chunk-size 256] [--json]
"""

from __future__ import annotations

import os
import resource
import statistics
import sys
import time

import mujoco
import numpy as np
from mujoco import rollout

from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_int,
    positive_int,
    run_script,
)
from tabletennis.physics import scene
from tabletennis.physics.balls import initial_ball_states
from tabletennis.physics.constants import EPISODE_STEPS
from tabletennis.physics.outcomes import SensorLayout, label_sensordata
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library
from tabletennis.runs.backends import LocalBackend, ProcessBackend
from tabletennis.runs.episodes import (
    controls_from_plan,
    plan_strokes,
    simulate_episodes,
    stroke_window,
)
from tabletennis.runs.evaluation import BallSource, play_policy
from tabletennis.runs.options import EpisodeDraw, EpisodeOptions
from tabletennis.stimulus.prediction import predict_hitting_plane

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


def pin(cores: set[int]) -> None:
    """Restrict this thread (and the threads it starts from now on) to ``cores``."""
    os.sched_setaffinity(0, cores)


class Rig:
    """Everything one thread count needs, built once while pinned to its cores.

    Every repeat reuses it (outputs preallocated and touched, pools started), so that repeats
    after the first measure the steady state.
    """

    def __init__(self, model, n: int, nthread: int, chunk_size: int) -> None:
        self.model, self.nthread = model, nthread
        self.state = np.zeros((n, EPISODE_STEPS, mujoco.mj_stateSize(model, _FULL)))
        self.sensordata = np.zeros((n, EPISODE_STEPS, model.nsensordata))
        self.zero_ctrl = np.zeros((n, EPISODE_STEPS, model.nu))
        self.state.fill(0.0)
        self.sensordata.fill(0.0)
        self.datas = [mujoco.MjData(model) for _ in range(nthread)]
        self.runner = rollout.Rollout(nthread=nthread if nthread > 1 else 0)
        self.sim = BatchSimulator(model, nthread=nthread, chunk_size=chunk_size)
        # one core: this process; several: a worker process per core (``ProcessBackend``), so
        # that stroke planning and the decisive checks run on every core too; the threaded
        # local backend is measured beside it
        self.threaded = LocalBackend(threads=nthread)
        self.threaded.simulator()
        self.backend = self.threaded if nthread == 1 else ProcessBackend(workers=nthread)

    def warm_up(self, policy, library, seed: int) -> None:
        """Start the worker processes (imports, contact fit) before anything is timed."""
        if self.backend is not self.threaded:
            n = 4 * self.nthread
            play_policy(
                policy,
                library,
                EpisodeDraw(BallSource(), n, [seed, 99]),
                backend=self.backend,
                options=EpisodeOptions(batch_size=n),
            )

    def close(self) -> None:
        """Stop the pools."""
        self.runner.close()
        self.sim.close()
        self.backend.close()
        self.threaded.close()


def raw_rollout(rig: Rig, init: np.ndarray, ctrl: np.ndarray | None) -> dict:
    """One bare ``mujoco.rollout`` call: steps per wall and per CPU second."""
    ctrl = rig.zero_ctrl if ctrl is None else ctrl
    t0, c0 = time.perf_counter(), time.process_time()
    rig.runner.rollout(rig.model, rig.datas, init, ctrl, state=rig.state, sensordata=rig.sensordata)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = init.shape[0] * EPISODE_STEPS
    return {"wall": steps / wall, "cpu": steps / cpu}


def pipeline(
    rig: Rig,
    policy,
    library,
    episodes: int,
    batch_size: int,
    seed: int,
    full_horizon: bool,
    threaded: bool = False,
) -> dict:
    """``play_policy`` on the rig's backend (or its threaded local one): episodes per second.

    Per wall second, and per CPU second of this process (None with worker processes, whose
    CPU this process does not see).
    """
    backend = rig.threaded if threaded else rig.backend
    t0, c0 = time.perf_counter(), time.process_time()
    played = play_policy(
        policy,
        library,
        EpisodeDraw(BallSource(), episodes, [seed]),
        backend=backend,
        options=EpisodeOptions(batch_size=batch_size, full_horizon=full_horizon),
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    own = backend is rig.threaded
    return {
        "wall": episodes / wall,
        "cpu": episodes / cpu if own else None,
        "success": float(played.reward.mean()),
    }


def stages(policy, library, episodes: int, seed: int, model) -> tuple[dict, np.ndarray, tuple]:
    """CPU seconds per episode of each pipeline stage on the current core(s), in order.

    Returns the stage costs, the controls of the episodes and their (balls, initial states,
    plan).
    """
    source = BallSource()
    rng = np.random.default_rng([seed, 0])
    cost = {}

    def timed(name, fn):
        c0 = time.process_time()
        out = fn()
        cost[name] = (time.process_time() - c0) / episodes
        return out

    balls = timed("launch", lambda: source.draw(0, episodes, rng)).balls
    stimulus = timed("predict", lambda: predict_hitting_plane(balls))
    phi = timed("features", lambda: policy.phi(stimulus))
    indices = timed("gating", lambda: policy.sample(stimulus, rng))
    plan = timed("plan_strokes", lambda: plan_strokes(library, indices, stimulus))
    ctrl = timed("controls", lambda: controls_from_plan(plan))
    init = timed("initial_states", lambda: initial_ball_states(model, balls))
    del phi
    with BatchSimulator(model, nthread=1) as sim:
        invalid = stimulus.valid & ~plan.feasible
        timed("stroke_window", lambda: stroke_window(plan, stimulus, sim, invalid))
        decisive = timed(
            "decisive_simulation",
            lambda: simulate_episodes(library, balls, indices, stimulus=stimulus, simulator=sim),
        )
    # (the decisive simulation plans its strokes, controls and window again: its cost here is
    # the whole stroke side of an episode, not only its physics)
    cost["decisive_steps_per_episode"] = [s / episodes for s in decisive.steps]
    return cost, ctrl, (balls, init, plan)


def simulator_rate(rig: Rig, balls, ctrl, invalid) -> dict:
    """``BatchSimulator.run`` on precomputed controls: episodes per wall and per CPU second."""
    t0, c0 = time.perf_counter(), time.process_time()
    rig.sim.run(balls, ctrl, invalid=invalid)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"wall": len(balls) / wall, "cpu": len(balls) / cpu}


def summary(values: list[float]) -> dict:
    """Best and median of repeated rates."""
    return {"best": max(values), "median": statistics.median(values)}


def paired(rates: list[float], references: list[float]) -> float:
    """The median over repeats of each repeat's rate over its reference rate."""
    return statistics.median(a / b for a, b in zip(rates, references, strict=True))


def main() -> None:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=positive_int, default=250)
    parser.add_argument("--batch-size", type=positive_int, default=250)
    parser.add_argument("--repeats", type=positive_int, default=3)
    parser.add_argument("--chunk-size", type=positive_int, default=256)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    all_cores = set(os.sched_getaffinity(0))
    one_core = {min(all_cores)}
    modes = {"1_core": one_core} if len(all_cores) == 1 else {"1_core": one_core, "all": all_cores}
    model = scene.load_model("scene")
    library = default_library()
    policy = initial_policy("distance", library)

    # Stage costs and the pipeline's own controls, on one core.
    pin(one_core)
    stage_cost, ctrl, (balls, init, plan) = stages(policy, library, args.episodes, args.seed, model)
    invalid = ~plan.feasible
    layout = SensorLayout.from_model(model)
    zero_init = init
    runs: dict[str, dict[str, list[float]]] = {
        m: {
            k: []
            for k in (
                "zero",
                "zero_cpu",
                "same",
                "same_cpu",
                "sim",
                "sim_cpu",
                "pipe",
                "pipe_cpu",
                "full_pipe",
                "full_pipe_cpu",
                "threaded_pipe",
            )  # fmt: skip
        }
        for m in modes
    }
    label_cost = []
    rigs = {}
    for mode, cores in modes.items():
        pin(cores)
        rigs[mode] = Rig(model, args.episodes, len(cores), args.chunk_size)
        rigs[mode].warm_up(policy, library, args.seed)
    for _ in range(args.repeats):
        for mode, cores in modes.items():
            pin(cores)
            rig = rigs[mode]
            zero = raw_rollout(rig, zero_init, None)
            same = raw_rollout(rig, init, ctrl)
            if mode == "1_core":
                c0 = time.process_time()
                label_sensordata(layout, rig.sensordata, invalid=invalid)
                label_cost.append((time.process_time() - c0) / args.episodes)
            sim = simulator_rate(rig, balls, ctrl, invalid)
            full_pipe = pipeline(
                rig, policy, library, args.episodes, args.batch_size, args.seed, True
            )
            pipe = pipeline(rig, policy, library, args.episodes, args.batch_size, args.seed, False)
            if rig.backend is not rig.threaded:
                threaded = pipeline(
                    rig, policy, library, args.episodes, args.batch_size, args.seed, False, True
                )
                runs[mode]["threaded_pipe"].append(threaded["wall"])
            if pipe["success"] != full_pipe["success"]:
                print(f"note: success {pipe['success']} != full horizon {full_pipe['success']}")
            r = runs[mode]
            r["zero"].append(zero["wall"])
            r["zero_cpu"].append(zero["cpu"])
            r["same"].append(same["wall"])
            r["same_cpu"].append(same["cpu"])
            r["sim"].append(sim["wall"] * EPISODE_STEPS)
            r["sim_cpu"].append(sim["cpu"] * EPISODE_STEPS)
            r["pipe"].append(pipe["wall"] * EPISODE_STEPS)
            r["pipe_cpu"].append(pipe["cpu"] and pipe["cpu"] * EPISODE_STEPS)
            r["full_pipe"].append(full_pipe["wall"] * EPISODE_STEPS)
            r["full_pipe_cpu"].append(full_pipe["cpu"] and full_pipe["cpu"] * EPISODE_STEPS)
    for rig in rigs.values():
        rig.close()
    pin(all_cores)

    decisive_steps = stage_cost.pop("decisive_steps_per_episode")
    decisive_cost = stage_cost.pop("decisive_simulation")
    window_cost = stage_cost.pop("stroke_window")
    stage_cost["simulation"] = EPISODE_STEPS / max(runs["1_core"]["same_cpu"])
    stage_cost["labels"] = min(label_cost)
    total = sum(stage_cost.values())
    results: dict = {
        "episodes": args.episodes,
        "batch_size": args.batch_size,
        "steps_per_episode": EPISODE_STEPS,
        "repeats": args.repeats,
        "cores": len(all_cores),
        "success_rate": pipe["success"],
        "full_horizon_success_rate": full_pipe["success"],
        "physics_steps_per_episode": {
            "full_horizon": {"full_scene": EPISODE_STEPS, "ball_scene": 0},
            "decisive": {"full_scene": decisive_steps[0], "ball_scene": decisive_steps[1]},
        },
    }
    for mode in modes:
        r = runs[mode]
        limit, same, pipe_steps, full_steps = (
            max(r[k]) for k in ("zero", "same", "pipe", "full_pipe")
        )
        cpu = None not in r["pipe_cpu"]  # the CPU time of this process is all of it

        def cpu_ratio(a: str, b: str, r=r, cpu=cpu) -> float | None:
            return max(r[a]) / max(r[b]) if cpu else None

        results[mode] = {
            "threads": len(modes[mode]),
            "backend": "local" if cpu else f"processes ({len(modes[mode])} workers)",
            "limit_steps_per_second": summary(r["zero"]),
            "same_controls_steps_per_second": summary(r["same"]),
            "simulator_steps_per_second": summary(r["sim"]),
            "pipeline_steps_per_second": summary(r["pipe"]),
            "pipeline_episodes_per_second": pipe_steps / EPISODE_STEPS,
            "full_horizon_pipeline_episodes_per_second": full_steps / EPISODE_STEPS,
            "pipeline_speedup_over_full_horizon": pipe_steps / full_steps,
            "pipeline_speedup_over_full_horizon_cpu": cpu_ratio("pipe_cpu", "full_pipe_cpu"),
            "pipeline_speedup_over_full_horizon_median": statistics.median(r["pipe"])
            / statistics.median(r["full_pipe"]),
            # each repeat's two modes ran back to back: the median of their ratios is the
            # least sensitive to the machine's speed drifting between repeats
            "pipeline_speedup_over_full_horizon_paired": paired(r["pipe"], r["full_pipe"]),
            "pipeline_over_limit_paired": paired(r["pipe"], r["zero"]),
            "full_horizon_pipeline_over_limit": full_steps / limit,
            "limit_episodes_per_second": limit / EPISODE_STEPS,
            "pipeline_over_limit": pipe_steps / limit,
            "pipeline_over_same_controls": pipe_steps / same,
            "same_controls_over_limit": same / limit,
            "simulator_over_same_controls": max(r["sim"]) / same,
            # CPU time: less sensitive to other processes (one core: a fraction of the work)
            "pipeline_over_limit_cpu": cpu_ratio("pipe_cpu", "zero_cpu"),
            "pipeline_over_same_controls_cpu": cpu_ratio("pipe_cpu", "same_cpu"),
            "simulator_over_same_controls_cpu": max(r["sim_cpu"]) / max(r["same_cpu"]),
        }
    if "all" in modes:
        one, many = results["1_core"], results["all"]
        # the same decisive pipeline on this process's threads (the local backend)
        threaded = max(runs["all"]["threaded_pipe"])
        many["threaded_local_pipeline_episodes_per_second"] = threaded
        many["threaded_local_pipeline_over_limit"] = (
            threaded * EPISODE_STEPS / max(runs["all"]["zero"])
        )
        results["speedup_limit"] = (
            many["limit_steps_per_second"]["best"] / one["limit_steps_per_second"]["best"]
        )
        results["speedup_simulator"] = (
            many["simulator_steps_per_second"]["best"] / one["simulator_steps_per_second"]["best"]
        )
        results["speedup_pipeline"] = (
            many["pipeline_steps_per_second"]["best"] / one["pipeline_steps_per_second"]["best"]
        )
    # What the pipeline could reach if all its Python were free: the limit against the physics
    # an episode needs (the launcher's ball-only rollouts and the stroke's own).
    limit_seconds = EPISODE_STEPS / max(runs["1_core"]["zero_cpu"])
    results["physics_bound_over_limit"] = limit_seconds / (
        stage_cost["launch"] + stage_cost["simulation"]
    )
    results["stage_cpu_ms_per_episode"] = {k: 1e3 * v for k, v in stage_cost.items()}
    results["stage_fraction"] = {k: v / total for k, v in stage_cost.items()}
    # the decisive pipeline: the launch and the policy as above, the stroke side as measured
    results["decisive_stage_cpu_ms_per_episode"] = {
        "stroke_window": 1e3 * window_cost,
        "plan_controls_window_simulation_labels": 1e3 * decisive_cost,
    }
    results["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    results["load_average_1min"] = os.getloadavg()[0]
    if args.json:
        print(strict_json(results))
        return
    print(
        f"{args.episodes} episodes of {EPISODE_STEPS} steps (batches of {args.batch_size}), "
        f"best of {args.repeats}, load average {results['load_average_1min']:.1f}"
    )

    def cpu(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.2f}"

    for mode in modes:
        r = results[mode]
        print(
            f"  {mode} ({r['threads']} thread(s)): limit "
            f"{r['limit_steps_per_second']['best']:,.0f} steps/s, same controls "
            f"{r['same_controls_steps_per_second']['best']:,.0f}, simulator "
            f"{r['simulator_steps_per_second']['best']:,.0f}, pipeline "
            f"{r['pipeline_steps_per_second']['best']:,.0f} steps/s = "
            f"{r['pipeline_episodes_per_second']:.1f} episodes/s; pipeline/limit "
            f"{r['pipeline_over_limit']:.3f} (CPU {cpu(r['pipeline_over_limit_cpu'])}), "
            f"pipeline/same controls {r['pipeline_over_same_controls']:.3f}; full-horizon "
            f"pipeline {r['full_horizon_pipeline_episodes_per_second']:.1f} episodes/s "
            f"(pipeline/limit {r['full_horizon_pipeline_over_limit']:.3f}); decisive/full "
            f"x{r['pipeline_speedup_over_full_horizon']:.2f} "
            f"(paired x{r['pipeline_speedup_over_full_horizon_paired']:.2f}, "
            f"CPU x{cpu(r['pipeline_speedup_over_full_horizon_cpu'])}), {r['backend']}"
        )
    if "speedup_limit" in results:
        print(
            f"  all cores / one core: limit x{results['speedup_limit']:.2f}, simulator "
            f"x{results['speedup_simulator']:.2f}, pipeline x{results['speedup_pipeline']:.2f}"
        )
    print("  CPU ms per episode (one core): " + ", ".join(
        f"{k} {v:.2f}" for k, v in results["stage_cpu_ms_per_episode"].items()
    ))  # fmt: skip
    print(
        "  pipeline/limit with all Python free (one core, CPU): "
        f"{results['physics_bound_over_limit']:.3f}"
    )
    print(f"  peak memory {results['peak_rss_mb']:.0f} MB")


if __name__ == "__main__":
    sys.exit(run_script(main))
