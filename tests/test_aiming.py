import numpy as np

from tabletennis.physics.flight import SHOOTING_TOLERANCE, FlightModel, fly_to_end
from tabletennis.physics.profiles import LEGACY_AIMING, PROFILES
from tabletennis.primitives.aiming import (
    LANDING_Z,
    aim_return,
    default_target,
    fly,
    on_opponent_half,
    outgoing_velocity,
)

AIM_FLIGHT = LEGACY_AIMING.flight


def test_flight_without_drag_is_a_parabola():
    p, v = np.array([[1.5, 0.2, 1.0]]), np.array([[-4.0, 0.3, 2.0]])
    ps, vs = fly(p, v, 0.5, FlightModel())
    np.testing.assert_allclose(ps[0, -1], p[0] + 0.5 * v[0] + 0.5 * np.array([0, 0, -9.81]) * 0.25)
    # drag decelerates by k v^2 along the velocity
    _, vs = fly(p, v, 1e-3, AIM_FLIGHT, n=1)
    acc = (vs[0, 1] - v[0]) / 1e-3
    expected = np.array([0, 0, -9.81]) - AIM_FLIGHT.drag * np.linalg.norm(v[0]) * v[0]
    np.testing.assert_allclose(acc, expected, rtol=1e-2)


def _plain_rk4(p, v, duration, model, n, spin):
    """The flight model's RK4 written plainly, ball by ball (the spec ``fly`` must match)."""
    g = np.array([0.0, 0.0, -9.81])

    def acceleration(v, w):
        speed = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        a = g - (model.drag * speed + model.linear_drag) * v
        if w is not None and model.lift != 0.0:
            cross = np.array([w[1] * v[2] - w[2] * v[1], w[2] * v[0] - w[0] * v[2],
                              w[0] * v[1] - w[1] * v[0]])  # fmt: skip
            a = a + model.lift * cross
        return a

    def rate(y, w_lift):
        k = np.empty_like(y)
        k[0:3], k[3:6] = y[3:6], acceleration(y[3:6], w_lift)
        if len(y) == 9:
            w = y[6:9]
            k[6:9] = -(model.spin_decay * np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
                       + model.linear_spin_decay) * w  # fmt: skip
        return k

    ends = []
    for i in range(len(p)):
        y = np.concatenate([p[i], v[i]] + ([] if spin is None else [spin[i]]))
        h = duration[i] / n
        lift_spin = (lambda s: s[6:9]) if spin is not None else (lambda s: None)
        for _ in range(n):
            k1 = rate(y, lift_spin(y))
            y2 = y + 0.5 * h * k1
            k2 = rate(y2, lift_spin(y2))
            k3 = rate(y + 0.5 * h * k2, lift_spin(y2))  # the third stage lifts with y2's spin
            y4 = y + h * k3
            k4 = rate(y4, lift_spin(y4))
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ends.append(y[:3])
    return np.array(ends)


def test_batched_flight_is_the_plain_rk4_bit_for_bit():
    # the batch shares buffers and views, not arithmetic: each ball flies as if alone
    rng = np.random.default_rng(7)
    for model in (PROFILES["sysid"].flight, PROFILES["ittf"].flight, AIM_FLIGHT, FlightModel()):
        for n_balls in (1, 5, 40):
            p, v = rng.normal(size=(n_balls, 3)), 6 * rng.normal(size=(n_balls, 3))
            spin, tf = 80 * rng.normal(size=(n_balls, 3)), rng.uniform(0.2, 0.9, n_balls)
            for w in (None, spin):
                expected = _plain_rk4(p, v, tf, model, 13, w)
                ps, _ = fly(p, v, tf, model, n=13, spin=w)
                assert np.array_equal(ps[:, -1], expected)
                assert np.array_equal(fly_to_end(p, v, tf, model, n=13, spin=w), expected)
                one, _ = fly(p[:1], v[:1], tf[:1], model, n=13, spin=None if w is None else w[:1])
                assert np.array_equal(one[0], ps[0])


def test_outgoing_velocity_lands_on_target_with_drag():
    rng = np.random.default_rng(0)
    p = np.c_[np.full(20, 1.55), rng.uniform(-0.6, 0.6, 20), rng.uniform(0.85, 1.3, 20)]
    tgt = default_target(p)
    v = outgoing_velocity(p, tgt, 0.55, AIM_FLIGHT)
    ps, _ = fly(p, v, 0.55, AIM_FLIGHT, n=200)  # an independent, finer integration
    assert np.abs(ps[:, -1] - tgt).max() < 5e-3
    assert np.all(on_opponent_half(tgt))
    np.testing.assert_allclose(tgt[:, 2], LANDING_Z)
    # without drag correction the same ball lands short (about 36 cm)
    v0 = (tgt - p) / 0.55 - 0.5 * np.array([0, 0, -9.81]) * 0.55
    short, _ = fly(p, v0, 0.55, AIM_FLIGHT)
    assert np.all(short[:, -1, 0] > tgt[:, 0] + 0.1)


def _spinning_balls(n: int, seed: int):
    rng = np.random.default_rng(seed)
    p = np.c_[np.full(n, 1.55), rng.uniform(-0.7, 0.7, n), rng.uniform(0.8, 1.4, n)]
    spin = rng.normal(0.0, 80.0, (n, 3))
    return p, default_target(p), rng.uniform(0.35, 0.9, n), spin


def test_shooting_converges_to_the_tolerance_in_a_few_flights():
    # Broyden's method from the drag-linearised sensitivity: 1 µm within 6 flights (the plain
    # correction by miss / flight time needs about 12 for 1 µm); the answer is checked by a flight
    p, tgt, tf, spin = _spinning_balls(200, 3)
    model = PROFILES["sysid"].flight  # drag, Magnus lift and spin decay
    for w in (None, spin):
        v = outgoing_velocity(p, tgt, tf, model, iterations=6, spin=w)
        ps, _ = fly(p, v, tf, model, spin=w)
        assert np.linalg.norm(ps[:, -1] - tgt, axis=1).max() < SHOOTING_TOLERANCE


def test_shooting_a_ball_does_not_depend_on_its_batch():
    p, tgt, tf, spin = _spinning_balls(40, 4)
    model = PROFILES["sysid"].flight  # drag, Magnus lift and spin decay
    batch = outgoing_velocity(p, tgt, tf, model, spin=spin)
    for i in (0, 17, 39):
        alone = outgoing_velocity(p[i : i + 1], tgt[i], tf[i], model, spin=spin[i : i + 1])
        np.testing.assert_array_equal(alone[0], batch[i])


def test_a_warm_start_at_the_answer_is_kept():
    p, tgt, tf, spin = _spinning_balls(30, 5)
    model = PROFILES["sysid"].flight  # drag, Magnus lift and spin decay
    v = outgoing_velocity(p, tgt, tf, model, spin=spin, tolerance=1e-9)
    np.testing.assert_array_equal(
        outgoing_velocity(p, tgt, tf, model, iterations=1, spin=spin, initial=v), v
    )


def test_mirror_law_reflects_ball_into_v_out():
    rng = np.random.default_rng(1)
    n = 50
    p = np.c_[np.full(n, 1.55), rng.uniform(-0.6, 0.6, n), rng.uniform(0.85, 1.3, n)]
    v_in = np.c_[rng.uniform(2, 7, n), rng.uniform(-1, 1, n), rng.uniform(-2, 1, n)]
    e = 0.8
    aim = aim_return(p, v_in, restitution=e)
    n_ = aim.normal
    np.testing.assert_allclose(np.linalg.norm(n_, axis=1), 1.0)
    assert np.all(n_[:, 0] < 0)  # faces the opponent
    # impact of a ball on a paddle moving with the aimed velocity, restitution e, no friction
    rel = v_in - aim.paddle_velocity
    rel_n = np.sum(rel * n_, axis=1, keepdims=True)
    v_after = v_in - (1 + e) * rel_n * n_
    np.testing.assert_allclose(v_after, aim.v_out, atol=1e-9)
    assert np.all(aim.net_clearance > 0.0)
