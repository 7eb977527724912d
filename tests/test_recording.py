"""Recordings: written with send_columns, read back from the .rrd file itself."""

import json
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest
from mujoco import rollout
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

from tabletennis.io import recording
from tabletennis.io.recording.events import detect_bounces
from tabletennis.io.recording.reader import read_episode_paths, read_events, summarize_recording
from tabletennis.io.recording.scene import wxyz_to_xyzw, xyzw_to_wxyz
from tabletennis.io.recording.writer import PrimitiveChoices, RecordingOptions, write_recording
from tabletennis.runs.episodes import RecordingTarget
from tabletennis.runs.options import EpisodeOptions

# A small scene of our own: two table halves, a net, a 2-joint arm with a tilted paddle, a ball.
XML = """
<mujoco model="recording-test">
  <option timestep="0.001" integrator="implicitfast"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <geom name="table_own" type="box" pos="0.685 0 0.74" size="0.685 0.7625 0.02"/>
    <geom name="table_opponent" type="box" pos="-0.685 0 0.74" size="0.685 0.7625 0.02"/>
    <geom name="net" type="box" pos="0 0 0.83625" size="0.005 0.915 0.07625" rgba="1 1 1 0.5"/>
    <body name="link1" pos="1.9 0 1.2">
      <joint name="joint1" type="hinge" axis="0 0 1"/>
      <geom name="link1_geom" type="capsule" fromto="0 0 0 -0.3 0 0" size="0.04"/>
      <body name="link2" pos="-0.3 0 0">
        <joint name="joint2" type="hinge" axis="0 1 0"/>
        <geom name="link2_geom" type="cylinder" fromto="0 0 0 -0.2 0 0" size="0.03"/>
        <body name="paddle" pos="-0.25 0 0" quat="0.9238795 0.2209424 0.3314136 0">
          <geom name="paddle_blade" type="cylinder" size="0.075 0.005" rgba="0.8 0 0 1"/>
        </body>
      </body>
    </body>
    <body name="ball" pos="-1.2 0 1.1">
      <freejoint name="ball_free"/>
      <geom name="ball" type="sphere" size="0.02" mass="0.0027" solref="-1e6 -50"/>
    </body>
  </worldbody>
  <actuator>
    <position name="actuator1" joint="joint1" kp="50" kv="5"/>
    <position name="actuator2" joint="joint2" kp="50" kv="5"/>
  </actuator>
</mujoco>
"""
SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
STRIDE = 4
NAMES = {0: "RETURNED", 1: "MISS", 2: "NET"}
#: Options of a recording with these outcome names.
NAMED = RecordingOptions(label_names=NAMES)


@dataclass(frozen=True)
class Outcomes:
    label: np.ndarray
    hit_time: np.ndarray
    landing_point: np.ndarray


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(XML)


@pytest.fixture(scope="module")
def simulated(model):
    """Three seeded serves over the net onto the own half, the arm swinging, kept every 4 ms."""
    rng = np.random.default_rng(7)
    n, steps = 3, 1000
    data = mujoco.MjData(model)
    ball = model.joint("ball_free")
    initial = np.empty((n, mujoco.mj_stateSize(model, SPEC)))
    for i in range(n):
        mujoco.mj_resetData(model, data)
        data.qpos[ball.qposadr[0] : ball.qposadr[0] + 3] = [-1.2, rng.uniform(-0.3, 0.3), 1.1]
        data.qvel[ball.dofadr[0] : ball.dofadr[0] + 3] = [rng.uniform(5.2, 5.6), 0.0, 0.5]
        mujoco.mj_getState(model, data, initial[i], SPEC)
    control = np.zeros((n, steps, model.nu))
    control[:, :, 0] = np.linspace(0.0, 0.8, steps)
    control[:, :, 1] = np.linspace(0.0, -0.5, steps)
    states, _ = rollout.rollout(model, mujoco.MjData(model), initial, control)
    kept = states[:, STRIDE - 1 :: STRIDE]
    times = kept[0, :, 0]  # mjSTATE_TIME comes first in the full physics state
    probabilities = rng.dirichlet(np.ones(5), size=n)
    primitives = np.array([4, 0, 2])
    outcomes = Outcomes(
        label=np.array([0, 1, 2]),
        hit_time=np.array([0.55, np.nan, 0.61]),
        landing_point=np.array([[-0.8, 0.2, 0.78], [np.nan] * 3, [0.3, -0.1, 0.78]]),
    )
    return kept, times, outcomes, probabilities, primitives


@pytest.fixture(scope="module")
def rrd(model, simulated, tmp_path_factory):
    kept, times, outcomes, probabilities, primitives = simulated
    path = tmp_path_factory.mktemp("rec") / "episodes.rrd"
    summary = write_recording(
        path,
        model,
        kept,
        times,
        outcomes,
        choices=PrimitiveChoices(primitives=primitives, probabilities=probabilities),
        options=RecordingOptions(
            seed=3, metadata={"iteration": 3, "policy": "distance(T=0.01)"}, label_names=NAMES
        ),
    )
    return path, summary


def _chunks(path, entity):
    return [c.to_record_batch() for c in RrdReader(path).stream() if c.entity_path == entity]


def _rows(batches, column):
    """Values of a temporal component with their (episode, sim_time ns), sorted by time."""
    episode, time, values = [], [], []
    for b in batches:
        episode += b.column("episode").to_pylist()
        time += b.column("sim_time").cast("int64").to_pylist()
        values += [v[0] for v in b.column(column).to_pylist()]
    order = np.lexsort((time, episode))
    return np.asarray(episode)[order], np.asarray(time)[order], np.asarray(values)[order]


def test_ball_positions_equal_simulated_ones(model, simulated, rrd):
    kept, times, *_ = simulated
    path, _ = rrd
    episode, sim_ns, positions = _rows(_chunks(path, "/world/ball"), "Points3D:positions")
    qpos = (
        mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
        + model.joint("ball_free").qposadr[0]
    )
    expected = kept[:, :, qpos : qpos + 3].astype(np.float32)
    assert positions.shape == (kept.shape[0] * kept.shape[1], 3)
    np.testing.assert_array_equal(positions.reshape(expected.shape), expected)
    np.testing.assert_array_equal(np.bincount(episode), [kept.shape[1]] * kept.shape[0])
    # sim_time: each episode's own clock, offset by whole spans.
    span = np.ceil(times[-1])
    local = sim_ns.reshape(kept.shape[:2]) * 1e-9 - span * np.arange(kept.shape[0])[:, None]
    np.testing.assert_allclose(local, np.broadcast_to(times, local.shape), atol=1e-9)


def test_paddle_pose_quaternion_order_converted(model, simulated, rrd):
    kept, *_ = simulated
    path, _ = rrd
    _, _, quat_xyzw = _rows(_chunks(path, "/world/paddle"), "Transform3D:quaternion")
    _, _, translation = _rows(_chunks(path, "/world/paddle"), "Transform3D:translation")
    data = mujoco.MjData(model)
    paddle = model.body("paddle").id
    for k, i in [(0, 0), (1, 100), (2, kept.shape[1] - 1)]:
        mujoco.mj_setState(model, data, kept[k, i], SPEC)
        mujoco.mj_kinematics(model, data)
        row = k * kept.shape[1] + i
        # scipy's from_quat takes scalar-last (x, y, z, w), Rerun's order.
        rotation = Rotation.from_quat(quat_xyzw[row]).as_matrix()
        np.testing.assert_allclose(rotation, data.xmat[paddle].reshape(3, 3), atol=1e-6)
        np.testing.assert_allclose(translation[row], data.xpos[paddle], atol=1e-6)
    # The paddle is tilted, so reading the quaternion as wxyz would give a different rotation.
    wrong = Rotation.from_quat(quat_xyzw[0], scalar_first=True).as_matrix()
    assert not np.allclose(wrong, Rotation.from_quat(quat_xyzw[0]).as_matrix(), atol=1e-3)


def test_arm_links_and_static_scene_are_logged(rrd):
    path, _ = rrd
    reader = RrdReader(path)
    chunks = list(reader.stream())
    entities = {c.entity_path for c in chunks}
    for link in ("/world/arm/link1", "/world/arm/link2"):
        rows = [c.num_rows for c in chunks if c.entity_path == link and not c.is_static]
        assert sum(rows) == 3 * (1000 // STRIDE)
    static = {c.entity_path for c in chunks if c.is_static}
    assert {"/world/table/table_own", "/world/table/table_opponent", "/world/net/net"} <= static
    assert "/world/arm/link1/link1_geom" in static
    assert "/world/floor" not in entities and "/world/scene/floor" not in entities  # a plane
    assert reader.blueprints(), "the default blueprint is stored in the file"


def test_table_geometry_is_at_its_world_pose(rrd):
    path, _ = rrd
    (batch,) = [
        b
        for b in _chunks(path, "/world/table/table_own")
        if "Transform3D:translation" in b.schema.names
    ]
    np.testing.assert_allclose(
        batch.column("Transform3D:translation").to_pylist()[0][0], [0.685, 0, 0.74], atol=1e-6
    )
    (shape,) = [
        b for b in _chunks(path, "/world/table/table_own") if "Boxes3D:half_sizes" in b.schema.names
    ]
    np.testing.assert_allclose(
        shape.column("Boxes3D:half_sizes").to_pylist()[0][0], [0.685, 0.7625, 0.02], atol=1e-6
    )


def test_summary_read_back_equals_written(simulated, rrd):
    _, _, outcomes, probabilities, primitives = simulated
    path, written = rrd
    summary = summarize_recording(path)
    assert summary.episodes == 3
    assert summary.labels == ("RETURNED", "MISS", "NET")
    assert summary.outcomes == {"RETURNED": 1, "MISS": 1, "NET": 1}
    assert summary.success_rate == pytest.approx(1 / 3)
    np.testing.assert_array_equal(summary.hit_times, outcomes.hit_time)
    np.testing.assert_array_equal(summary.landing_points, outcomes.landing_point)
    np.testing.assert_array_equal(summary.primitives, primitives)
    np.testing.assert_allclose(
        summary.chosen_probabilities, probabilities[np.arange(3), primitives]
    )
    np.testing.assert_array_equal(summary.events, written.events)
    np.testing.assert_array_equal(summary.frames, [1000 // STRIDE] * 3)
    assert summary.metadata == {"iteration": 3, "policy": "distance(T=0.01)"}
    js = summary.to_dict()
    assert (
        js["per_episode"][1]["hit_time"] is None and js["per_episode"][1]["landing_point"] is None
    )


def test_gating_bars_hold_the_probabilities(simulated, rrd):
    _, _, _, probabilities, _ = simulated
    path, _ = rrd
    _, _, bars = _rows(_chunks(path, "/gating/probabilities"), "BarChart:values")
    np.testing.assert_allclose(np.stack([b["buffer"] for b in bars]), probabilities)


def test_events_per_episode(simulated, rrd):
    kept, times, outcomes, *_ = simulated
    path, summary = rrd
    events = read_events(path)
    per_episode = np.bincount([e[0] for e in events], minlength=3)
    np.testing.assert_array_equal(per_episode, summary.events)
    texts = [e[3] for e in events]
    assert sum("outcome" in t for t in texts) == 3
    assert sum(": hit at" in t for t in texts) == int(np.isfinite(outcomes.hit_time).sum())
    assert sum("landing at" in t for t in texts) == 2
    # Every serve goes over the net and bounces on the robot's half first.
    for k in range(3):
        bounces = [t for e, _, _, t in events if e == k and "bounce" in t]
        assert bounces and "own half" in bounces[0], bounces
    assert [e[2] for e in events if "outcome" in e[3]] == ["INFO", "WARN", "WARN"]


def test_paths_for_the_picture(simulated, rrd):
    kept, times, *_ = simulated
    path, _ = rrd
    paths = read_episode_paths(path)
    assert len(paths.ball) == len(paths.paddle) == 3
    assert paths.paddle[0].shape == (kept.shape[1], 3)
    np.testing.assert_allclose(paths.times[2], times, atol=1e-9)
    assert np.all(np.diff(paths.ball[0][:, 0]) > 0)  # towards the robot until it hits something


def test_same_seed_same_recording(model, simulated, rrd, tmp_path):
    kept, times, outcomes, probabilities, primitives = simulated
    other = write_recording(
        tmp_path / "again.rrd",
        model,
        kept,
        times,
        outcomes,
        choices=PrimitiveChoices(primitives=primitives, probabilities=probabilities),
        options=RecordingOptions(seed=3, label_names=NAMES),
    )
    first = RrdReader(rrd[0]).recordings()[0].recording_id
    assert RrdReader(tmp_path / "again.rrd").recordings()[0].recording_id == first
    assert other.to_dict()["per_episode"] == summarize_recording(rrd[0]).to_dict()["per_episode"]


@pytest.mark.parametrize("content", [None, b"", b"not a recording at all" * 10, "truncated"])
def test_bad_files_give_one_line_value_errors(tmp_path, rrd, content):
    path = tmp_path / "bad.rrd"
    if content == "truncated":
        path.write_bytes(rrd[0].read_bytes()[:2000])
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ValueError) as info:
        summarize_recording(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message


def test_rerun_file_that_is_not_a_table_tennis_recording(tmp_path):
    import rerun as rr

    path = tmp_path / "other.rrd"
    rec = rr.RecordingStream("someone-else", recording_id="x")
    rec.save(path)
    rec.log("points", rr.Points3D([[0, 0, 0]]))
    rec.flush()
    rec.disconnect()
    with pytest.raises(ValueError, match="not a table-tennis recording"):
        summarize_recording(path)


def test_quaternion_orders_round_trip():
    q = np.array([[0.9238795, 0.2209424, 0.3314136, 0.0]])
    np.testing.assert_array_equal(wxyz_to_xyzw(q), [[0.2209424, 0.3314136, 0.0, 0.9238795]])
    np.testing.assert_array_equal(xyzw_to_wxyz(wxyz_to_xyzw(q)), q)


def test_detect_bounces_finds_reversals_at_surfaces():
    t = np.arange(6) * 0.01
    z = np.array([0.80, 0.79, 0.781, 0.79, 0.4, 0.02])
    vz = np.array([-1.0, -1.0, 1.0, 1.0, -1.0, 2.0])
    pos = np.column_stack([np.array([0.5, 0.5, 0.5, 0.5, 2.0, 2.0]), np.zeros(6), z])
    vel = np.column_stack([np.zeros(6), np.zeros(6), vz])
    bounces = detect_bounces(t, pos, vel)
    assert [(round(b[0], 3), b[1]) for b in bounces] == [(0.02, "own half"), (0.05, "floor")]
    # A reversal in mid-air (the paddle) is not a bounce.
    pos[:, 2] = 1.0
    assert detect_bounces(t, pos, vel) == []


def test_states_of_the_wrong_size_are_refused(model, simulated, tmp_path):
    kept, times, outcomes, *_ = simulated
    with pytest.raises(ValueError, match="outcomes of 3 episodes for states of 2"):
        write_recording(tmp_path / "x.rrd", model, kept[:2], times, outcomes, options=NAMED)
    with pytest.raises(ValueError, match="nothing to record"):
        write_recording(tmp_path / "x.rrd", model, kept[:0], times, outcomes, options=NAMED)
    with pytest.raises(ValueError, match="values per frame"):
        write_recording(tmp_path / "x.rrd", model, kept[:, :, :-1], times, outcomes, options=NAMED)


def test_only_the_recording_package_imports_rerun():
    import pathlib

    root = pathlib.Path(recording.__file__).parent.parent
    users = sorted(
        p.relative_to(root).as_posix()
        for p in root.rglob("*.py")
        if "import rerun" in p.read_text() or "from rerun" in p.read_text()
    )
    assert users == ["recording/reader.py", "recording/scene.py", "recording/writer.py"]


# ---------------------------------------------------------------------------------------------
# End to end with the project's simulator, library and launcher (skipped until they exist).


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    """A small library of real primitives (IK for three hitting points), serves, a simulator."""
    pytest.importorskip("tabletennis.physics.simulator")
    from tabletennis.physics.simulator import BatchSimulator
    from tabletennis.primitives.kinematics import IKSettings
    from tabletennis.primitives.library import PrimitiveLibrary, make_primitive
    from tabletennis.stimulus.launcher import launch_balls

    points = [("forehand", 0.3, 1.0), ("backhand", -0.3, 1.0), ("forehand", 0.1, 1.15)]
    primitives = []
    for i, (stroke, y, z) in enumerate(points):
        primitive = make_primitive(
            f"{stroke}_{i}", stroke, np.array([1.55, y, z]), np.array([5.0, 0.0, 0.5]), 0.55,
            ik=IKSettings(restarts=3, seed=i, max_iterations=600),
        )  # fmt: skip
        assert not isinstance(primitive, str), primitive
        primitives.append(primitive)
    library = PrimitiveLibrary(tuple(primitives))
    library_file = library.save(tmp_path_factory.mktemp("library") / "library.json")
    balls = launch_balls("default", 4, np.random.default_rng([11, 0]))
    return library, balls, BatchSimulator(), library_file


def test_record_episodes_matches_an_independent_simulation(pipeline, tmp_path):
    from tabletennis.physics.scene import ball_state_indices
    from tabletennis.primitives.strokes import build_controls
    from tabletennis.runs.episodes import play_episodes, record_episodes
    from tabletennis.stimulus.prediction import predict_hitting_plane

    library, balls, simulator, _ = pipeline
    indices = np.arange(4) % len(library)
    summary = record_episodes(
        RecordingTarget(tmp_path / "e2e.rrd"),
        library,
        balls,
        indices=indices,
        simulator=simulator,
        options=EpisodeOptions(state_stride=5),
    )
    # The same episodes played as evaluation plays them, independently of the recording: bit for
    # bit on the full horizon (what a recording simulates), the same labels and landings within
    # 1e-9 m with the decisive simulation (the ball flies its last part in the ball-only scene).
    played = play_episodes(
        library, balls, indices, simulator=simulator, options=EpisodeOptions(full_horizon=True)
    )
    np.testing.assert_array_equal(summary.label_codes, played.label)
    np.testing.assert_array_equal(summary.hit_times, played.hit_time)
    np.testing.assert_array_equal(summary.landing_points, played.landing_point)
    assert np.any(played.label == 0)  # some real returns among them
    decisive = play_episodes(library, balls, indices, simulator=simulator)
    np.testing.assert_array_equal(summary.label_codes, decisive.label)
    np.testing.assert_array_equal(summary.hit_times, decisive.hit_time)
    np.testing.assert_allclose(summary.landing_points, decisive.landing_point, atol=1e-9)
    # And simulated keeping the states: the file holds exactly the simulated ball positions.
    stimulus = predict_hitting_plane(balls)
    controls = build_controls(library, indices, stimulus, generalize=True)
    result = simulator.run(balls, controls, keep_states=True, state_stride=5)
    back = summarize_recording(tmp_path / "e2e.rrd")
    assert back.labels == summary.labels and back.episodes == 4
    np.testing.assert_array_equal(back.primitives, indices)
    paths = read_episode_paths(tmp_path / "e2e.rrd")
    qpos = ball_state_indices(simulator.model)[0][:3]
    for k in range(4):
        np.testing.assert_array_equal(paths.ball[k], result.states[k][:, qpos].astype(np.float32))


def test_record_cli_writes_rrd_json_and_png(pipeline, tmp_path, capsys):
    from tabletennis import cli

    out, png = tmp_path / "cli.rrd", tmp_path / "cli.png"
    library_file = pipeline[3]
    argv = ["record", "--episodes", "2", "--out", str(out), "--png", str(png), "--json"]
    argv += ["--library", str(library_file)]
    assert cli.main([*argv, "--seed", "5"]) == 0
    stdout = capsys.readouterr().out
    result = json.loads(stdout)
    assert stdout.count("\n") == 1
    assert result["episodes"] == 2 and result["bytes"] == out.stat().st_size
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert result["per_episode"] == summarize_recording(out).to_dict()["per_episode"]
    # Same seed, same episodes.
    assert cli.main([*argv, "--seed", "5"]) == 0
    assert json.loads(capsys.readouterr().out)["per_episode"] == result["per_episode"]


def test_record_first_failures_of_an_evaluation(pipeline, tmp_path, capsys):
    from tabletennis import cli
    from tabletennis.physics.outcomes import Outcome

    out = tmp_path / "failures.rrd"
    argv = ["record", "--first-failures", "30", "--out", str(out), "--json", "--with-success"]
    argv += ["--library", str(pipeline[3]), "--init", "uniform"]
    assert cli.main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["evaluation"]["labels_match"]  # re-simulated episodes end as they did
    names = [e["outcome"] for e in result["per_episode"]]
    assert len(set(names)) == len(names) >= 2 and Outcome.RETURNED.name in names


def test_first_of_each_kind_picks_first_failures():
    from tabletennis.cli.record import first_of_each_kind
    from tabletennis.physics.outcomes import Outcome

    labels = np.array([Outcome.RETURNED, Outcome.NET, Outcome.MISS, Outcome.NET, Outcome.RETURNED])
    np.testing.assert_array_equal(first_of_each_kind(labels, with_success=False), [1, 2])
    np.testing.assert_array_equal(first_of_each_kind(labels, with_success=True), [0, 1, 2])
    assert first_of_each_kind(np.array([Outcome.RETURNED]), with_success=False).size == 0


def test_rerun_verifies_the_recording_and_its_blueprint(rrd):
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "rerun_cli", "rrd", "verify", str(rrd[0])],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "1 file verified without error" in proc.stdout + proc.stderr


def test_episode_figure_projects_paths_onto_top_and_side_views():
    from tabletennis.io.episode_plot import episode_figure, outcome_colour

    t = np.linspace(0.0, 1.0, 50)
    ball = np.column_stack([-1.5 + 3.0 * t, 0.2 * t, 1.0 + 0.3 * np.sin(3 * t)])
    paddle = np.column_stack([np.full(50, 1.6), 0.1 * t, np.full(50, 1.0)])
    landing = np.array([[-0.8, 0.1, 0.78], [np.nan] * 3])
    fig = episode_figure([ball, ball[::-1]], [paddle, paddle], ["RETURNED", "NET"], landing)
    top, side = fig.axes[:2]

    def has_line(ax, x, y, colour):
        return any(
            np.shape(line.get_xdata()) == np.shape(x)
            and np.allclose(line.get_xdata(), x)
            and np.allclose(line.get_ydata(), y)
            and line.get_color() == colour
            for line in ax.get_lines()
        )

    green, red = outcome_colour("RETURNED"), outcome_colour("NET")
    assert has_line(top, ball[:, 0], ball[:, 1], green)  # from above: x-y
    assert has_line(side, ball[:, 0], ball[:, 2], green)  # from the side: x-z
    assert has_line(side, ball[::-1, 0], ball[::-1, 2], red)
    assert has_line(top, paddle[:, 0], paddle[:, 1], green)
    assert has_line(top, [-0.8], [0.1], green) and has_line(side, [-0.8], [0.78], green)
    assert not any(has_line(ax, [np.nan], [np.nan], red) for ax in (top, side))
    for ax, k in ((top, 1), (side, 2)):  # every point is inside the drawn limits
        assert ax.get_xlim()[0] < ball[:, 0].min() and ax.get_xlim()[1] > paddle[:, 0].max()
        assert ax.get_ylim()[0] < ball[:, k].min() and ax.get_ylim()[1] > ball[:, k].max()
    with pytest.raises(ValueError, match="one entry per episode"):
        episode_figure([ball], [], ["RETURNED"])


def test_other_episodes_get_another_recording_id(model, simulated, rrd, tmp_path):
    kept, times, outcomes, *_ = simulated
    first_two = Outcomes(outcomes.label[:2], outcomes.hit_time[:2], outcomes.landing_point[:2])
    write_recording(tmp_path / "two.rrd", model, kept[:2], times, first_two, options=NAMED)
    ids = {RrdReader(p).recordings()[0].recording_id for p in (rrd[0], tmp_path / "two.rrd")}
    assert len(ids) == 2


def test_default_blueprint_lays_out_scene_bars_and_events(rrd):
    reader = RrdReader(rrd[0])
    (blueprint,) = reader.blueprints()
    views = set()
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            kind = batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
            origin = batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]
            views.add((kind, origin))
    assert views == {("3D", "world"), ("BarChart", "gating/probabilities"), ("TextLog", "events")}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--launcher", "no-such-preset"], "unknown launcher preset"),
        (["--policy", "missing-policy.json"], "does not exist"),
    ],
)
def test_record_bad_input_is_one_line_exit_2(tmp_path, capsys, extra, message):
    from tabletennis import cli

    out = tmp_path / "x.rrd"
    assert cli.main(["record", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and not out.exists()
