import json
import subprocess
import sys

import numpy as np
import pytest

from tabletennis.physics.arm import JOINT_LIMITS, VELOCITY_LIMITS
from tabletennis.physics.constants import HITTING_PLANE_X
from tabletennis.primitives.kinematics import paddle_pose, paddle_velocity
from tabletennis.primitives.library import (
    CONTACT_OFFSET,
    LibraryConfig,
    PrimitiveLibrary,
    default_library,
    generate_library,
    load_library,
)


def _incoming(points):
    return np.tile([4.2, 0.0, 0.0], (len(points), 1))


@pytest.fixture(scope="module")
def small():
    cfg = LibraryConfig(y=(-0.4, 0.4, 1.6), z=(1.0,), restarts=2)
    return generate_library(cfg, seed=3, incoming=_incoming)


def test_generation_is_deterministic_and_drops_infeasible(small):
    again = generate_library(
        LibraryConfig(y=(-0.4, 0.4, 1.6), z=(1.0,), restarts=2), seed=3, incoming=_incoming
    )
    assert again.fingerprint == small.fingerprint
    assert [p.name for p in small.primitives] == ["backhand_y-0.40_z1.00", "forehand_y+0.40_z1.00"]
    # y = 1.6 m is out of reach: dropped with the reason
    assert len(small.rejected) == 1
    name, reason = small.rejected[0]
    assert name == "forehand_y+1.60_z1.00" and "inverse kinematics failed" in reason


def test_primitives_meet_their_hitting_pose(small):
    for p in small.primitives:
        pose = paddle_pose(p.q_hit)
        np.testing.assert_allclose(
            pose.position, p.hitting_point - CONTACT_OFFSET * p.normal, atol=2e-3
        )
        face = pose.normal if p.stroke == "forehand" else -pose.normal
        assert face @ p.normal > np.cos(np.radians(1.0))
        lin, ang = paddle_velocity(p.q_hit, p.qd_hit)
        np.testing.assert_allclose(lin, p.paddle_velocity, atol=1e-3)
        assert np.all(np.abs(p.qd_hit) <= VELOCITY_LIMITS)
        assert np.all((p.q_hit > JOINT_LIMITS[:, 0]) & (p.q_hit < JOINT_LIMITS[:, 1]))
        assert p.normal[0] < 0  # the hitting face looks at the opponent


def test_save_load_round_trip_and_errors(small, tmp_path):
    path = small.save(tmp_path / "lib.json")
    back = load_library(path)
    assert back.fingerprint == small.fingerprint and len(back) == len(small)
    np.testing.assert_array_equal(back.hitting_points, small.hitting_points)
    assert back.rejected == small.rejected
    with pytest.raises(FileNotFoundError):
        load_library(tmp_path / "missing.json")
    text = path.read_text()
    (tmp_path / "cut.json").write_text(text[: len(text) // 2])
    with pytest.raises(ValueError, match="truncated"):
        load_library(tmp_path / "cut.json")
    data = json.loads(text)
    data["version"] = 99
    (tmp_path / "v99.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="version"):
        load_library(tmp_path / "v99.json")
    (tmp_path / "other.json").write_text(json.dumps({"hello": 1}))
    with pytest.raises(ValueError, match="not a primitive library"):
        load_library(tmp_path / "other.json")


def test_fingerprint_changes_with_content(small):
    changed = PrimitiveLibrary(primitives=small.primitives[:1])
    assert changed.fingerprint != small.fingerprint
    assert len(small.fingerprint) == 16


def test_default_library_covers_the_hitting_region():
    lib = default_library()
    assert 20 <= len(lib) <= 60
    hp = lib.hitting_points
    assert hp.shape == (len(lib), 3)
    np.testing.assert_allclose(hp[:, 0], HITTING_PLANE_X)
    strokes = np.array(lib.strokes)
    assert set(strokes) == {"forehand", "backhand"}
    assert np.all(hp[strokes == "forehand", 1] >= 0) and np.all(hp[strokes == "backhand", 1] <= 0)
    assert hp[:, 1].min() <= -0.5 and hp[:, 1].max() >= 0.5
    assert hp[:, 2].min() <= 0.95 and hp[:, 2].max() >= 1.2
    assert len({p.name for p in lib.primitives}) == len(lib)


def test_library_command_json():
    out = subprocess.run(
        [sys.executable, "-m", "tabletennis.cli", "library", "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    info = json.loads(out.stdout)
    lib = default_library()
    assert info["count"] == len(lib) and info["fingerprint"] == lib.fingerprint
    assert sum(info["strokes"].values()) == len(lib)
    assert np.allclose(info["hitting_points"], lib.hitting_points, atol=1e-4)
    bad = subprocess.run(
        [sys.executable, "-m", "tabletennis.cli", "library", "--library", "/nonexistent.json"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def test_dropped_candidates_are_logged(caplog):
    with caplog.at_level("WARNING", logger="tabletennis.primitives.library"):
        lib = generate_library(LibraryConfig(y=(1.6,), z=(1.0,), restarts=0), incoming=_incoming)
    assert len(lib) == 0 and len(lib.rejected) == 1
    assert "dropping primitive forehand_y+1.60_z1.00" in caplog.text
    assert "inverse kinematics failed" in caplog.text
