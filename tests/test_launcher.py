"""The launcher: seeded serves that bounce once on the robot's half and reach the hitting region."""

from __future__ import annotations

import hashlib
import json

import mujoco
import numpy as np
import pytest
from mujoco import rollout

from tabletennis.physics import scene
from tabletennis.physics.balls import BallStates, initial_ball_states
from tabletennis.physics.constants import (
    HITTING_PLANE_X,
    HITTING_REGION_Y,
    HITTING_REGION_Z,
    MAX_ARRIVAL_TIME,
    TABLE_HEIGHT,
    TABLE_LENGTH,
    TIMESTEP,
)
from tabletennis.physics.outcomes import SensorLayout
from tabletennis.stimulus import launcher, prediction, rally


def check_serves(balls: BallStates) -> None:
    """Independent check in the ball-only scene: one bounce on the robot's half, then the plane."""
    model = scene.load_model("ball_scene")
    init = initial_ball_states(model, balls)
    nstep = round(MAX_ARRIVAL_TIME / TIMESTEP) + 2
    datas = [mujoco.MjData(model) for _ in range(2)]
    states, sensordata = rollout.rollout(model, datas, init, nstep=nstep)
    layout = SensorLayout.from_model(model)
    qpos_idx, _ = scene.ball_state_indices(model)
    pos = states[..., qpos_idx[:3]]
    names = ("ball_own", "ball_opponent", "ball_net", "ball_floor")
    contact = {name: layout.channel(sensordata, name) > 0 for name in names}
    for i in range(len(balls)):
        # first step at or past the plane (state row k is at time (k + 1) * TIMESTEP)
        k = int(np.argmax(pos[i, :, 0] >= HITTING_PLANE_X))
        assert pos[i, k, 0] >= HITTING_PLANE_X, f"ball {i} never reaches the plane"
        before = slice(0, k + 1)
        own = contact["ball_own"][i, before]
        onsets = np.flatnonzero(own & ~np.r_[False, own[:-1]])
        assert len(onsets) == 1, f"ball {i} bounces {len(onsets)} times on the robot's half"
        for other in names[1:]:
            assert not contact[other][i, before].any(), f"ball {i} touches {other}"
        bounce_x = pos[i, onsets[0], 0]
        assert 0.0 < bounce_x < TABLE_LENGTH / 2
        y, z = pos[i, k, 1], pos[i, k, 2]
        assert HITTING_REGION_Y[0] - 0.02 <= y <= HITTING_REGION_Y[1] + 0.02
        assert HITTING_REGION_Z[0] - 0.02 <= z <= HITTING_REGION_Z[1] + 0.02


def test_same_seed_same_serves_and_different_seeds_differ():
    a = launcher.launch_balls("default", 20, 7)
    b = launcher.launch_balls("default", 20, 7)
    c = launcher.launch_balls("default", 20, 8)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.velocity, b.velocity)
    np.testing.assert_array_equal(a.spin, b.spin)
    assert not np.allclose(a.velocity, c.velocity)
    d = launcher.launch_balls("default", 20, np.random.default_rng([7, 0]))
    e = launcher.launch_balls("default", 20, [7, 0])
    np.testing.assert_array_equal(d.velocity, e.velocity)


def test_default_serves_bounce_once_on_the_robots_half_and_reach_the_region():
    balls = launcher.launch_balls("default", 120, 1)
    assert len(balls) == 120
    check_serves(balls)
    speed = np.linalg.norm(prediction.predict_hitting_plane(balls).velocity, axis=1)
    assert speed.min() > 2.5 and speed.max() < 8.0


@pytest.mark.slow
def test_thousands_of_serves_bounce_once_and_reach_the_region():
    for preset in ("default", "fast", "slow"):
        check_serves(launcher.launch_balls(preset, 2000, 123))


@pytest.mark.parametrize(
    "preset", [p for p, v in launcher.PRESETS.items() if v.source is None and not v.mixture]
)
def test_every_parametric_preset(preset):
    balls = launcher.launch_balls(preset, 20, 3)
    check_serves(balls)
    assert launcher.PRESETS[preset].description


def test_spin_presets_spin_the_right_way():
    top = launcher.launch_balls("topspin", 20, 0)
    back = launcher.launch_balls("backspin", 20, 0)
    # topspin for a ball flying along +x is about +y (omega x v points down)
    assert np.all(np.cross(top.spin, top.velocity)[:, 2] < 0)
    assert np.all(np.cross(back.spin, back.velocity)[:, 2] > 0)


def test_prediction_matches_the_full_scene_with_the_arm_still():
    from tabletennis.physics.simulator import BatchSimulator

    balls = launcher.launch_balls("default", 6, 2)
    stim = prediction.predict_hitting_plane(balls)
    assert stim.valid.all()
    np.testing.assert_allclose(stim.position[:, 0], HITTING_PLANE_X)
    with BatchSimulator(chunk_size=6) as sim:
        nstep = round(MAX_ARRIVAL_TIME / TIMESTEP) + 5
        ctrl = np.tile(scene.home_ctrl(sim.model), (1, nstep, 1))
        result = sim.run(balls, ctrl, keep_states=True)
    qpos_idx, qvel_idx = scene.ball_state_indices(sim.model)
    for i in range(len(balls)):
        x = result.states[i, :, qpos_idx[0]]
        k = int(np.argmax(x >= HITTING_PLANE_X))  # first frame at or past the plane
        assert result.times[k - 1] <= stim.time[i] <= result.times[k]
        w = (HITTING_PLANE_X - x[k - 1]) / (x[k] - x[k - 1])
        p = result.states[i, k - 1, qpos_idx[:3]] * (1 - w) + result.states[i, k, qpos_idx[:3]] * w
        np.testing.assert_allclose(stim.position[i], p, atol=1e-9)


def test_invalid_prediction_for_a_ball_that_never_arrives():
    balls = BallStates(
        np.array([[-1.6, 0.0, 1.0], [-1.6, 0.0, 1.0]]),
        np.array([[-3.0, 0.0, 0.0], [2.0, 0.0, 0.5]]),  # away from the robot; too short
        np.zeros((2, 3)),
    )
    stim = prediction.predict_hitting_plane(balls)
    assert not stim.valid.any()
    assert np.isnan(stim.time).all()


def test_unknown_preset_and_bad_counts():
    with pytest.raises(ValueError, match="unknown launcher preset"):
        launcher.launch_balls("nope", 3, 0)
    with pytest.raises(ValueError):
        launcher.launch_balls("default", -1, 0)
    assert len(launcher.launch_balls("default", 0, 0)) == 0


def test_ball_states_shapes_and_subset():
    b = launcher.launch_balls("default", 5, 0)
    assert len(b.subset([0, 2])) == 2
    np.testing.assert_array_equal(b.subset(slice(1, 3)).position, b.position[1:3])
    with pytest.raises(ValueError):
        BallStates(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        BallStates(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)))


def _record(**overrides):
    base = dict(id=0, pos_x=0.1, pos_y=1.2, pos_z=0.3, vel_x=0.5, vel_y=-5.0, vel_z=1.0,
                w_vel_x=10.0, w_vel_y=-20.0, w_vel_z=3.0)  # fmt: skip
    base.update(overrides)
    return base


def test_load_ball_states_converts_to_the_world_frame(tmp_path):
    path = tmp_path / "balls.json"
    path.write_text(json.dumps([_record()]))
    b = rally.load_ball_states(path)
    np.testing.assert_allclose(b.position, [[-1.2, 0.1, 0.3 + TABLE_HEIGHT]])
    np.testing.assert_allclose(b.velocity, [[5.0, 0.5, 1.0]])  # towards the robot (+x)
    np.testing.assert_allclose(b.spin, [[20.0, 10.0, 3.0]])


@pytest.mark.parametrize(
    "content, message",
    [
        ("not json", "not a JSON"),
        ("[]", "non-empty"),
        ('{"pos_x": 1}', "non-empty JSON list"),
        (json.dumps([{"pos_x": 1.0}]), "numeric fields"),
        (json.dumps([_record(vel_x="fast")]), "numeric fields"),
        (json.dumps([_record(vel_x=float("nan"))]), "non-finite"),
    ],
)
def test_load_ball_states_rejects_bad_files(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=message):
        rally.load_ball_states(path)


def test_load_ball_states_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        rally.load_ball_states(tmp_path / "missing.json")


def test_packaged_rally_data_is_the_unmodified_data_set():
    readme = (rally.RALLY_DATA.parent / "README.md").read_text()
    assert "CC-BY 4.0" in readme and "Google LLC" in readme
    digest = hashlib.sha256(rally.RALLY_DATA.read_bytes()).hexdigest()
    assert f"`{digest}`" in readme  # the checksum its README states
    records = json.loads(rally.RALLY_DATA.read_text())
    assert len(records) == 6544 and all(int(r["id"]) % 2 == 0 for r in records)


def test_rally_filter_keeps_the_balls_that_arrive(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    records = json.loads(rally.RALLY_DATA.read_text())[:60]
    path = tmp_path / "rally.json"
    path.write_text(json.dumps(records))
    all_balls = rally.load_ball_states(path)
    pool = rally.rally_pool(str(path))
    stim = prediction.predict_hitting_plane(all_balls)
    keep = stim.valid & (stim.time <= MAX_ARRIVAL_TIME)
    assert 0 < len(pool) == keep.sum() < len(all_balls)
    np.testing.assert_array_equal(pool.position, all_balls.position[keep])
    assert list((tmp_path / "cache" / "tabletennis").glob("rally-keep-*.npy"))  # cached
    preset = launcher.LauncherPreset(source=str(path))
    drawn = launcher.launch_balls(preset, 10, 0)
    assert prediction.predict_hitting_plane(drawn).valid.all()


def test_mixed_preset_draws_serves_and_real_balls_reproducibly():
    a = launcher.launch("mixed", 40, 5)
    b = launcher.launch("mixed", 40, 5)
    np.testing.assert_array_equal(a.balls.position, b.balls.position)
    np.testing.assert_array_equal(a.stimulus.time, b.stimulus.time)
    assert a.stimulus.valid.all()
    serve = a.balls.position[:, 0] < -1.37  # parametric serves start behind the end line
    assert 5 < serve.sum() < 35  # both kinds, about half each
    assert not np.array_equal(a.balls.position, launcher.launch("mixed", 40, 6).balls.position)


@pytest.mark.slow
def test_rally_preset_draws_real_balls_that_arrive():
    balls = launcher.launch_balls("rally", 500, 0)
    stim = prediction.predict_hitting_plane(balls)
    assert stim.valid.all() and (stim.time <= MAX_ARRIVAL_TIME).all()


def test_segmented_prediction_is_the_full_horizon_bit_for_bit(monkeypatch):
    # Balls stop being simulated once decided and go on from contact-free states: the
    # prediction must equal one uninterrupted rollout of the whole horizon, bit for bit.
    candidates = BallStates.concatenate(
        [
            launcher.sample_serves(launcher.PRESETS[p], 50, np.random.default_rng(7))
            for p in ("default", "fast")
        ]
    )
    segmented = prediction.predict_hitting_plane(candidates, nthread=1)
    monkeypatch.setattr(prediction, "PREDICTION_SEGMENTS", (10_000, 1))
    whole = prediction.predict_hitting_plane(candidates, nthread=1)
    assert 0.2 < whole.valid.mean() < 1.0  # both valid and invalid balls are compared
    for name in ("position", "velocity", "time", "valid"):
        np.testing.assert_array_equal(getattr(segmented, name), getattr(whole, name))
    monkeypatch.setattr(prediction, "PREDICTION_SEGMENTS", (50, 7))  # many short segments
    short = prediction.predict_hitting_plane(candidates, nthread=1)
    for name in ("position", "velocity", "time", "valid"):
        np.testing.assert_array_equal(getattr(short, name), getattr(whole, name))
