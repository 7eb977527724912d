"""Unstable simulations: labelled ``INVALID``, MuJoCo's warnings caught, nothing crashes.

Balls launched with absurd states (speeds or spins far beyond MuJoCo's 1e10 limit, a position
1e11 m away, a speed that is finite but blows the contact solver up later, NaN and Inf) make
MuJoCo warn and reset the episode's data. The simulator must label exactly those episodes
``INVALID``, leave the others of the same batch bit for bit as they are alone, whatever the
threads and chunking, and keep MuJoCo's warnings out of stderr and out of a ``MUJOCO_LOG.TXT``
in the working directory. Through the command line, ``evaluate`` and ``train`` on a ball file
with such balls finish normally and count them as ``INVALID``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tabletennis.physics import scene
from tabletennis.physics.balls import BallStates
from tabletennis.physics.constants import EPISODE_STEPS
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import BatchSimulator, capture_mujoco_warnings
from tabletennis.stimulus import launcher, prediction, rally

#: Row i of the batch gets the i-th disturbance (None: a normal serve).
DISTURBANCES = [
    None,
    ("velocity", 1e12),  # far beyond mjMAXVAL: reset at the first step
    None,
    ("velocity", 1e8),  # 5e8 m/s: finite and below the limit, blows up at the first contact
    ("position", 1e11),
    ("spin", 1e11),
    None,
    ("position", np.nan),
    ("velocity", np.inf),
]
WILD = np.array([d is not None for d in DISTURBANCES])


def disturbed_balls(seed: int = 9) -> tuple[BallStates, BallStates]:
    """(normal serves, the same serves with ``DISTURBANCES`` applied)."""
    balls = launcher.launch_balls("default", len(DISTURBANCES), seed)
    arrays = {"position": balls.position.copy(), "velocity": balls.velocity.copy(),
              "spin": balls.spin.copy()}  # fmt: skip
    for i, d in enumerate(DISTURBANCES):
        if d is None:
            continue
        name, value = d
        if name == "velocity" and np.isfinite(value):
            arrays[name][i] *= value  # scale the serve's own velocity
        else:
            arrays[name][i] = value
    return balls, BallStates(**arrays)


@pytest.fixture(scope="module")
def runs():
    """Home-posture episodes of the calm and disturbed balls, for two thread/chunk layouts."""
    calm, wild = disturbed_balls()
    out = {}
    for nthread, chunk in ((1, 256), (2, 2)):
        with BatchSimulator(nthread=nthread, chunk_size=chunk) as sim:
            ctrl = np.tile(scene.home_ctrl(sim.model), (1, EPISODE_STEPS, 1))
            out[nthread, chunk] = (sim.run(calm, ctrl), sim.run(wild, ctrl, keep_states=True))
    return out


def test_unstable_episodes_are_invalid_and_the_others_untouched(runs):
    for calm, wild in runs.values():
        labels = wild.outcomes.label
        assert np.all(labels[WILD] == Outcome.INVALID), [Outcome(x).name for x in labels]
        assert np.all(calm.outcomes.label != Outcome.INVALID)
        np.testing.assert_array_equal(labels[~WILD], calm.outcomes.label[~WILD])
        np.testing.assert_array_equal(
            wild.outcomes.min_paddle_distance[~WILD], calm.outcomes.min_paddle_distance[~WILD]
        )
        assert np.all(wild.outcomes.reward[WILD] == 0.0)
        # the diagnostics stay usable: no NaN distance, no hit and no landing point
        assert not np.any(np.isnan(wild.outcomes.min_paddle_distance))
        assert np.all(np.isnan(wild.outcomes.landing_point[WILD]))
        assert np.all(np.isnan(wild.outcomes.hit_time[WILD]))
        assert np.all(np.isfinite(wild.states[~WILD]))


def test_results_do_not_depend_on_threads_or_chunks(runs):
    (calm_a, wild_a), (calm_b, wild_b) = runs.values()
    np.testing.assert_array_equal(wild_a.outcomes.label, wild_b.outcomes.label)
    np.testing.assert_array_equal(wild_a.states[~WILD], wild_b.states[~WILD])
    np.testing.assert_array_equal(calm_a.outcomes.label, calm_b.outcomes.label)


def test_mujoco_warnings_are_returned_not_printed(runs, capfd, tmp_path, monkeypatch):
    for calm, wild in runs.values():
        assert calm.warnings == ()
        assert len(wild.warnings) >= WILD.sum()
        assert all("unstable" in w for w in wild.warnings)
    # run again here: nothing on stdout or stderr, no MUJOCO_LOG.TXT in the working directory
    monkeypatch.chdir(tmp_path)
    _, wild = disturbed_balls()
    with BatchSimulator(nthread=2, chunk_size=4) as sim:
        ctrl = np.tile(scene.home_ctrl(sim.model), (1, 200, 1))
        result = sim.run(wild, ctrl)
    stimulus = prediction.predict_hitting_plane(wild)  # the ball-only prediction warns too
    assert not np.any(stimulus.valid[WILD] & ~np.isfinite(stimulus.time[WILD]))
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == "", captured.err[:300]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert result.warnings and np.all(result.outcomes.label[WILD] == Outcome.INVALID)


def test_warning_handler_is_restored():
    import mujoco

    def mine(message):
        pass

    mujoco.set_mju_user_warning(mine)
    try:
        with capture_mujoco_warnings() as messages:
            model = mujoco.MjModel.from_xml_string(
                "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
            )
            data = mujoco.MjData(model)
            data.qvel[0] = 1e30
            mujoco.mj_step(model, data)
        assert len(messages) == 1 and "QVEL" in messages[0]
        assert mujoco.get_mju_user_warning() is mine
    finally:
        mujoco.set_mju_user_warning(None)


def test_cli_counts_absurd_balls_as_invalid(tmp_path):
    """evaluate and train on a ball file with three absurd balls: exit 0, one JSON object."""
    rows = json.loads(rally.RALLY_DATA.read_text())[:4]  # real rally balls, --balls format
    rows[1] = dict(rows[1], vel_x=1e12)
    rows[2] = dict(rows[2], w_vel_x=1e12)
    rows[3] = dict(rows[3], pos_z=1e11)
    balls = tmp_path / "absurd.json"
    balls.write_text(json.dumps(rows))
    common = ["--balls", str(balls), "--threads", "1", "--json"]
    commands = {
        "evaluate": ["evaluate", "--episodes", "4", *common],
        "train": ["train", "--iterations", "1", "--episodes-per-iteration", "4",
                  "--batch-size", "4", "--out", "run", *common],
    }  # fmt: skip
    procs = {
        name: subprocess.Popen([sys.executable, "-m", "tabletennis.cli", *argv], cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name, argv in commands.items()
    }  # fmt: skip
    results = {}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        assert "WARNING" not in err and "Traceback" not in err, err
        results[name] = json.loads(out)  # exactly one JSON object
    assert results["evaluate"]["outcomes"]["INVALID"] >= 3
    metrics = json.loads((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()[0])
    assert metrics["outcomes"]["INVALID"] >= 3
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
