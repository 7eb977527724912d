"""The scene models: they compile, step without warnings, and have the regulation sizes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tabletennis.physics import constants, scene


def _warnings(data: mujoco.MjData) -> dict[int, int]:
    return {i: data.warning[i].number for i in range(len(data.warning)) if data.warning[i].number}


@pytest.mark.parametrize("name", scene.SCENES)
def test_every_scene_compiles_and_steps_one_second_without_warnings(name):
    model = scene.load_model(name)
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_step(model, data, nstep=round(1.0 / model.opt.timestep))
    assert _warnings(data) == {}
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
    assert data.time == pytest.approx(1.0)


def test_options_follow_the_design():
    model = scene.load_model()
    assert model.opt.timestep == constants.TIMESTEP == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.density == pytest.approx(1.225)
    assert model.opt.viscosity == pytest.approx(1.8e-5)


def _box_extent(model, data, name):
    geom = data.geom(name)
    half = model.geom(name).size
    return geom.xpos - half, geom.xpos + half


def test_table_net_and_ball_sizes_from_the_compiled_model():
    model = scene.load_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    own_lo, own_hi = _box_extent(model, data, "table_own")
    opp_lo, opp_hi = _box_extent(model, data, "table_opponent")
    assert own_hi[0] - opp_lo[0] == pytest.approx(constants.TABLE_LENGTH)
    assert own_hi[1] - own_lo[1] == pytest.approx(constants.TABLE_WIDTH)
    assert own_lo[0] == pytest.approx(0.0) and opp_hi[0] == pytest.approx(0.0)
    assert own_hi[2] == pytest.approx(constants.TABLE_HEIGHT) == opp_hi[2]
    net_lo, net_hi = _box_extent(model, data, "net")
    assert net_hi[2] - constants.TABLE_HEIGHT == pytest.approx(constants.NET_HEIGHT)
    assert net_lo[2] == pytest.approx(constants.TABLE_HEIGHT)
    assert net_hi[1] - net_lo[1] == pytest.approx(constants.NET_LENGTH)
    ball = model.geom("ball")
    assert ball.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE
    assert ball.size[0] == pytest.approx(constants.BALL_RADIUS)
    body = model.body("ball")
    assert body.mass[0] == pytest.approx(constants.BALL_MASS)
    np.testing.assert_allclose(body.inertia, constants.BALL_INERTIA)
    assert constants.BALL_INERTIA == pytest.approx(2 / 3 * constants.BALL_MASS * 0.02**2, rel=0.01)
    assert model.geom("floor").type[0] == mujoco.mjtGeom.mjGEOM_PLANE
    assert model.joint("ball_free").type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert model.geom_fluid[ball.id][0] == 1.0  # ellipsoid fluid model on


def test_home_keyframe_holds_the_arm_at_its_home_posture():
    arm = pytest.importorskip("tabletennis.physics.arm")
    model = scene.load_model()
    key = model.key("home")
    qpos = np.array([key.qpos[model.joint(f"joint{i}").qposadr[0]] for i in range(1, 8)])
    np.testing.assert_allclose(qpos, arm.HOME_QPOS)
    np.testing.assert_allclose(key.ctrl, arm.HOME_QPOS)
    np.testing.assert_allclose(key.qvel, 0.0)


def test_the_arm_collides_with_table_and_net_but_the_ball_only_through_pairs():
    model = scene.load_model()

    def collide(a, b):
        ga, gb = model.geom(a), model.geom(b)
        return bool(ga.contype[0] & gb.conaffinity[0] or gb.contype[0] & ga.conaffinity[0])

    for arm_geom in ("upper_arm", "forearm", "paddle_blade"):
        for part in ("table_own", "table_opponent", "net"):
            assert collide(arm_geom, part)
    for other in ("table_own", "table_opponent", "net", "floor", "paddle_blade"):
        assert not collide("ball", other)
    pairs = {
        frozenset((model.geom(model.pair_geom1[i]).name, model.geom(model.pair_geom2[i]).name))
        for i in range(model.npair)
    }
    for other in ("table_own", "table_opponent", "net", "floor", "paddle_blade"):
        assert frozenset(("ball", other)) in pairs
    # the ball collides with the whole robot: every collision geom (group 3) has its pair
    robot = [model.geom(g).name for g in range(model.ngeom) if model.geom_group[g] == 3]
    assert len(robot) == 11
    for part in robot:
        assert frozenset(("ball", part)) in pairs
        assert not collide("ball", part)


@pytest.mark.parametrize("name", scene.SCENES)
def test_fixed_bodies_carry_no_mass_so_the_fluid_model_skips_them(name):
    """MuJoCo's fluid forces (and their implicit derivatives) run for every body with mass."""
    model = scene.load_model(name)
    fixed = {model.body(b).name: float(model.body_mass[b]) for b in range(1, model.nbody)
             if model.body_weldid[b] == 0}  # fmt: skip
    assert fixed and all(m == 0.0 for m in fixed.values()), fixed
    if model.opt.density > 0:  # the ball still flies through air
        assert model.body_mass[model.body("ball").id] > 0


def test_mass_on_the_fixed_bodies_would_change_nothing_but_the_cost():
    """The massless table and net simulate bit for bit like massive ones (with contacts)."""
    from mujoco import rollout

    from tabletennis.physics.balls import initial_ball_states
    from tabletennis.stimulus.launcher import launch_balls

    light = scene.load_model("scene")
    heavy = scene.load_model("scene")
    for name in ("table", "net_assembly"):
        heavy.body_mass[heavy.body(name).id] = 125.0
        heavy.body_inertia[heavy.body(name).id] = (10.0, 60.0, 70.0)
    init = initial_ball_states(light, launch_balls("default", 4, 0))
    wave = 0.3 * np.sin(np.linspace(0.0, 8.0, 700))[None, :, None]
    ctrl = scene.home_ctrl(light)[None, None, :] + wave  # the arm moves through the air
    out = [rollout.rollout(m, mujoco.MjData(m), init, ctrl) for m in (light, heavy)]
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    assert np.ptp(out[0][0][:, :, 1 + light.jnt_qposadr[0]]) > 0.1  # the arm did move


@pytest.mark.parametrize("name", ["scene", "ball_scene"])
def test_a_model_without_its_visual_geoms_simulates_bit_for_bit_the_same(name):
    """``visuals=False`` drops only geoms that collide with nothing on fixed bodies."""
    from mujoco import rollout

    from tabletennis.physics.balls import initial_ball_states
    from tabletennis.stimulus.launcher import launch_balls

    shown, bare = scene.load_model(name), scene.load_model(name, visuals=False)
    assert bare.ngeom < shown.ngeom and (bare.nq, bare.nv, bare.nsensordata) == (
        shown.nq,
        shown.nv,
        shown.nsensordata,
    )
    init = initial_ball_states(shown, launch_balls("default", 4, 0))  # they bounce, cross
    ctrl = None
    if shown.nu:
        wave = 0.3 * np.sin(np.linspace(0.0, 8.0, 900))[None, :, None]
        ctrl = scene.home_ctrl(shown)[None, None, :] + wave
    out = [rollout.rollout(m, mujoco.MjData(m), init, ctrl, nstep=900) for m in (shown, bare)]
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    own = shown.sensor("ball_own").adr[0]
    assert (out[0][1][:, :, own] > 0).any(axis=1).all()  # every ball touched the table


def test_scene_path_and_errors():
    assert scene.scene_path("scene").name == "scene.xml"
    assert scene.scene_path("scene").is_file()
    with pytest.raises(ValueError, match="unknown scene"):
        scene.scene_path("nope")


def test_ball_state_indices_address_the_ball_in_the_full_state():
    model = scene.load_model()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    joint = model.joint("ball_free")
    data.qpos[joint.qposadr[0] : joint.qposadr[0] + 3] = (0.1, 0.2, 0.3)
    data.qvel[joint.dofadr[0] : joint.dofadr[0] + 6] = (1, 2, 3, 4, 5, 6)
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    qpos_idx, qvel_idx = scene.ball_state_indices(model)
    np.testing.assert_allclose(state[qpos_idx[:3]], (0.1, 0.2, 0.3))
    np.testing.assert_allclose(state[qvel_idx], (1, 2, 3, 4, 5, 6))


@pytest.mark.slow
def test_wheel_ships_the_models_and_data(tmp_path):
    import subprocess
    import sys
    import zipfile
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(root)],
        check=True,
    )
    (wheel,) = tmp_path.glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for part in ("scene", "table", "ball", "arm", "ball_scene", "paddle_scene"):
        assert f"tabletennis/assets/tabletennis/{part}.xml" in names
    assert "tabletennis/data/rallies-even.json" in names
