"""Physics profiles: each against its own reference.

``ittf`` is the MJCF files' calibration (tests/test_calibration.py measures it); ``sysid`` must
fly and bounce real rally balls exactly as the published identified model does
(``tabletennis.physics.reference.REFERENCE_XML``, written from the published numbers, not from
the profile).
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from tabletennis.base.errors import UsageError
from tabletennis.physics import reference, scene
from tabletennis.physics.balls import BallStates
from tabletennis.physics.constants import BALL_RADIUS, TABLE_HEIGHT
from tabletennis.physics.flight import fly
from tabletennis.physics.profiles import DEFAULT_PROFILE, PROFILES, get_profile
from tabletennis.physics.runtime import capture_mujoco_warnings
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.stimulus import prediction
from tabletennis.stimulus.rally import RALLY_DATA, load_ball_states

NSTEP = 1000


@pytest.fixture(scope="module")
def rally_balls() -> BallStates:
    """A fixed small batch of real rally states flying towards the robot."""
    balls = load_ball_states(RALLY_DATA)
    balls = balls.subset(np.flatnonzero(balls.velocity[:, 0] > 0)[::150])
    assert len(balls) >= 30
    return balls


@pytest.fixture(scope="module")
def reference_bounces(rally_balls):
    flown = reference.ball_rollout(reference.reference_model(), rally_balls, NSTEP)
    return reference.first_bounce(flown)


def _bounces(profile: str, balls: BallStates):
    flown = reference.ball_rollout(scene.load_model("ball_scene", profile), balls, NSTEP)
    return reference.first_bounce(flown)


def test_ittf_profile_is_the_mjcf_calibration():
    for name in scene.SCENES:
        raw = mujoco.MjModel.from_xml_path(str(scene.scene_path(name)))
        model = scene.load_model(name, "ittf")
        for field in ("geom_fluid", "pair_solref", "pair_solimp", "pair_friction",
                      "pair_solreffriction", "opt_timestep"):  # fmt: skip
            if field == "opt_timestep":
                assert model.opt.timestep == raw.opt.timestep
                continue
            np.testing.assert_array_equal(getattr(model, field), getattr(raw, field))
    assert scene.model_profile(scene.load_model("scene")) == DEFAULT_PROFILE


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_every_scene_compiles_and_steps_without_warnings_under_every_profile(profile):
    for name in scene.SCENES:
        model = scene.load_model(name, profile)
        data = mujoco.MjData(model)
        if model.nkey:
            mujoco.mj_resetDataKeyframe(model, data, 0)
        with capture_mujoco_warnings() as messages:
            for _ in range(200):
                mujoco.mj_step(model, data)
        assert not messages, (name, messages)
        assert np.isfinite(data.qpos).all()
        if name != "arm":
            assert scene.model_profile(model) == profile


def test_only_the_ball_air_and_table_contact_change():
    ittf, sysid = (scene.load_model("scene", p) for p in ("ittf", "sysid"))
    for pair in ("ball_net", "ball_floor", "ball_paddle"):
        i = ittf.pair(pair).id
        np.testing.assert_array_equal(ittf.pair_solref[i], sysid.pair_solref[i])
        np.testing.assert_array_equal(ittf.pair_friction[i], sysid.pair_friction[i])
    np.testing.assert_array_equal(ittf.body_mass, sysid.body_mass)
    own = sysid.pair("ball_table_own").id
    opp = sysid.pair("ball_table_opponent").id
    np.testing.assert_array_equal(sysid.pair_solref[own], sysid.pair_solref[opp])


def test_unknown_profile_is_a_usage_error():
    with pytest.raises(UsageError, match="unknown physics profile"):
        scene.load_model("scene", "moon")
    with pytest.raises(UsageError):
        get_profile("moon")


def test_sysid_flies_and_bounces_real_balls_as_the_identified_model(rally_balls, reference_bounces):
    ours = _bounces("sysid", rally_balls)
    ref = reference_bounces
    assert ref.found.mean() > 0.9
    np.testing.assert_array_equal(ours.found, ref.found)
    np.testing.assert_array_equal(ours.step[ref.found], ref.step[ref.found])  # same ms
    np.testing.assert_allclose(ours.point[ref.found], ref.point[ref.found], atol=1e-6)
    both = ours.clean & ref.clean  # and 0.25 s after the bounce
    assert both.sum() >= 0.8 * ref.found.sum()
    np.testing.assert_allclose(ours.after[both], ref.after[both], atol=1e-6)


def test_ittf_bounces_real_balls_centimetres_from_the_identified_model(
    rally_balls, reference_bounces
):
    ours = _bounces("ittf", rally_balls)
    ok = ours.found & reference_bounces.found
    apart = np.linalg.norm(ours.point - reference_bounces.point, axis=1)[ok]
    assert 0.05 < np.median(apart) < 0.3  # the difference the issue measured (14 cm)


def _drop_rebound(model) -> np.ndarray:
    top = TABLE_HEIGHT + BALL_RADIUS
    drops = 0.305 + np.linspace(0.0, 0.005, 12)
    n = len(drops)
    balls = BallStates(np.c_[np.full(n, 0.5), np.zeros(n), top + drops], np.zeros((n, 3)),
                       np.zeros((n, 3)))  # fmt: skip
    flown = reference.ball_rollout(model, balls, 700)
    hit = flown.table.argmax(axis=1)
    return np.array([flown.position[i, hit[i] + 5 :, 2].max() - top for i in range(n)])


def test_sysid_drop_rebound_is_the_identified_27cm():
    ours = _drop_rebound(scene.load_model("ball_scene", "sysid"))
    ref = _drop_rebound(reference.reference_model())
    np.testing.assert_allclose(ours, ref, atol=1e-6)
    assert 0.26 < ours.mean() < 0.28


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_flight_model_matches_the_simulated_spinning_flight(profile):
    rng = np.random.default_rng(3)
    n = 6
    p = np.tile([-3.0, 0.0, 5.0], (n, 1))
    v = np.c_[rng.uniform(4, 12, n), rng.uniform(-1, 1, n), rng.uniform(-1, 2, n)]
    w = rng.uniform(-150, 150, (n, 3))
    flown = reference.ball_rollout(
        scene.load_model("ball_scene", profile), BallStates(p, v, w), 500
    )
    model = get_profile(profile).flight
    ps, _ = fly(p, v, 0.5, model, n=100, spin=w)
    assert np.abs(ps[:, -1] - flown.position[:, -1]).max() < 5e-3
    spinless, _ = fly(p, v, 0.5, model, n=100)  # without lift the model misses by decimetres
    assert np.abs(spinless[:, -1] - flown.position[:, -1]).max() > 0.1


def test_prediction_and_simulator_use_the_profile_in_force(rally_balls):
    balls = rally_balls.subset(slice(0, 12))
    a = prediction.predict_hitting_plane(balls, physics="ittf")
    b = prediction.predict_hitting_plane(balls, physics="sysid")
    both = a.valid & b.valid
    assert both.sum() >= 6
    assert np.abs(a.time[both] - b.time[both]).max() > 0.005
    with BatchSimulator(nthread=1, physics="sysid") as sim:
        assert sim.physics == "sysid"
        assert scene.model_profile(sim.model) == "sysid"
    with pytest.raises(ValueError, match="physics profile"):
        BatchSimulator(scene.load_model("scene", "ittf"), nthread=1, physics="sysid")


def test_profiles_are_json_describable():
    for name, profile in PROFILES.items():
        assert profile.name == name
        json.dumps(profile.__dict__)
    assert "competitive_robot_table_tennis" in PROFILES["sysid"].source


def test_resume_under_another_profile_is_refused(tmp_path):
    from tabletennis.learning.checkpoints import CHECKPOINT_VERSION, read_checkpoint
    from tabletennis.learning.config import TrainingConfig

    ittf = TrainingConfig(out=str(tmp_path), physics="ittf")
    doc = {
        "format": "tabletennis-training-checkpoint",
        "version": CHECKPOINT_VERSION,
        "config": ittf.identity(),
    }
    (tmp_path / "checkpoint.json").write_text(json.dumps(doc))
    with pytest.raises(UsageError, match=r"physics \(run: 'ittf', now: 'sysid'\)"):
        read_checkpoint(tmp_path, TrainingConfig(out=str(tmp_path), physics="sysid"))
    legacy = dict(doc, config={k: v for k, v in ittf.identity().items() if k != "physics"})
    (tmp_path / "checkpoint.json").write_text(json.dumps(legacy))
    with pytest.raises(UsageError, match=r"physics \(run: 'ittf'"):  # old files: ittf
        read_checkpoint(tmp_path, TrainingConfig(out=str(tmp_path), physics="sysid"))
    with pytest.raises(UsageError, match="unknown physics profile"):
        TrainingConfig(physics="moon")


def _landing_error(profile: str, aiming_model) -> np.ndarray:
    from paddle_helpers import stroke_controls

    from tabletennis.primitives import aiming
    from tabletennis.stimulus import launcher

    model = scene.load_model("paddle_scene", profile)
    incoming = launcher.launch("nospin", 16, 5, profile)
    stim = incoming.stimulus
    target = aiming.default_target(stim.position)
    aim = aiming.aim_return(stim.position, stim.velocity, target, model=aiming_model)
    ctrl = stroke_controls(
        scene.home_ctrl(model), stim.position, stim.time, aim.normal, aim.paddle_velocity
    )
    with BatchSimulator(model, chunk_size=16, nthread=1) as sim:
        landing = sim.run(incoming.balls, ctrl).outcomes.landing_point
    return np.linalg.norm((landing - target)[:, :2], axis=1)


def test_aiming_under_each_profile_lands_about_as_close():
    from tabletennis.physics.profiles import LEGACY_AIMING

    ittf = _landing_error("ittf", get_profile("ittf").aiming)
    sysid = _landing_error("sysid", get_profile("sysid").aiming)
    sysid_legacy = _landing_error("sysid", LEGACY_AIMING)
    assert np.isfinite(ittf).sum() >= 14 and np.isfinite(sysid).sum() >= 14  # landed
    ittf, sysid, sysid_legacy = (np.nanmedian(e) for e in (ittf, sysid, sysid_legacy))
    assert ittf < 0.2 and sysid < 0.2
    assert abs(sysid - ittf) < 0.05
    # without the profile's lift on the paddle's spin, sysid returns land twice as far off
    assert sysid_legacy > sysid + 0.07


def test_policies_and_libraries_record_their_profile(tmp_path):
    from tabletennis.policy.features import StimulusFeatures
    from tabletennis.policy.gating import GatingPolicy
    from tabletennis.primitives.library import default_library, default_library_path

    library = default_library()
    assert library.physics == "ittf"  # the packaged library, from before the profiles
    assert default_library_path("ittf").name == "default_library.json"
    dim = StimulusFeatures().dim
    policy = GatingPolicy(np.zeros((len(library), dim)), library_fingerprint="x", physics="sysid")
    policy.save(tmp_path / "p.json")
    assert GatingPolicy.load(tmp_path / "p.json").physics == "sysid"
    assert "physics" not in GatingPolicy(np.zeros((2, dim))).to_dict()  # old files unchanged
