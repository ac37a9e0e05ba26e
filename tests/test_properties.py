"""Invariants over random valid scenarios and seeds (hypothesis).

Shapes and model choices are drawn from a few buckets so that the engine compiles a handful of
programs, not one per example; everything else is drawn freely and travels as traced data.
"""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from phantomjam import load_scenario, simulate, simulate_batch

DURATION_S = 40.0


@st.composite
def scenarios(draw, vehicles=None, model=None, driver=None):
    n = vehicles or draw(st.sampled_from([5, 21]))
    car = draw(st.floats(3.0, 6.0))
    s0 = draw(st.floats(0.5, 3.0))
    length = n * (car + s0) * draw(st.floats(1.05, 3.0))
    overrides = {
        "ring.vehicles": n,
        "ring.length_m": length,
        "ring.vehicle_length_m": car,
        "ring.speed_limit_mps": draw(st.floats(3.0, 15.0)),
        "traffic.model": model or draw(st.sampled_from(["idm", "iidm", "acc"])),
        "traffic.min_gap_m": s0,
        "traffic.max_accel_mps2": draw(st.floats(0.3, 3.0)),
        "traffic.comfort_decel_mps2": draw(st.floats(0.5, 4.0)),
        "traffic.time_headway_s": draw(st.floats(0.5, 2.5)),
        "traffic.noise_std_mps2": draw(st.floats(0.0, 0.6)),
        "traffic.heterogeneity": draw(st.floats(0.0, 0.3)),
        "initial.layout": draw(st.sampled_from(["packed", "uniform"])),
        "initial.speed_mps": draw(st.sampled_from([0.0, 3.0])),
        "ego.driver": driver or draw(st.sampled_from(["human", "follower_stopper"])),
        "time.duration_s": DURATION_S,
    }
    sets = [f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in overrides.items()]
    return load_scenario(overrides=sets, seed=draw(st.integers(0, 2**31 - 1)))


def unwrapped_spacing(rec):
    """Front-to-front distance of every vehicle to its leader, from the float64 odometers and
    the start layout: it changes sign only if a vehicle passes its leader."""
    sc = rec.scenario
    x0 = rec.traffic["position_m"][0].astype(np.float64)
    start = np.mod(np.roll(x0, 1) - x0, sc.ring.length_m)
    if sc.ring.vehicles == 1:
        start[:] = sc.ring.length_m
    odo = rec.traffic["odometer_m"]
    return start[None, :] + np.roll(odo, 1, axis=1) - odo


@given(scenarios())
def test_no_nan_speeds_nonnegative_order_kept(sc):
    rec = simulate(sc)
    physical = ("speed_mps", "gap_m", "accel_pedal", "brake_pedal", "drive_force_n")
    for name, x in {**rec.traffic, **{k: rec.ego[k] for k in physical}}.items():
        assert np.isfinite(x).all(), name
    assert (rec.traffic["speed_mps"] >= 0).all() and (rec.ego["speed_mps"] >= 0).all()
    assert (rec.ego["accel_pedal"] * rec.ego["brake_pedal"] == 0).all()  # never both pedals
    spacing = unwrapped_spacing(rec)
    car = sc.ring.vehicle_length_m
    if not rec.summary.collision:
        assert (rec.traffic["gap_m"] >= 0).all()
        assert (spacing > car - 1e-3).all()  # nobody overlapped, let alone passed
        # and the wrapped float32 gaps agree with the float64 odometers
        assert np.abs(spacing - car - rec.traffic["gap_m"]).max() < 2e-3
    else:
        assert (rec.traffic["gap_m"] < 0).any() or rec.summary.first_collision_s is not None


@given(scenarios(vehicles=5, model="acc", driver="human"))
def test_same_seed_same_output(sc):
    a, b = simulate(sc), simulate(sc)
    for k in a.traffic:
        assert np.array_equal(a.traffic[k], b.traffic[k])
    for k in a.ego:  # controller signals are NaN without a controller
        assert np.array_equal(
            a.ego[k], b.ego[k], equal_nan=k.endswith(("_n", "ideal", "mps", "stiffness"))
        )
    assert a.summary == b.summary


@given(st.lists(scenarios(vehicles=5, model="acc", driver="human"), min_size=3, max_size=3))
def test_batched_run_equals_runs_one_by_one(scs):
    """A batch is the same physics as its runs one by one, to float32 rounding: XLA vectorises
    the batched program differently, so single operations may differ by one ulp (and in
    stop-and-go traffic such differences grow, to millimetres over 480 s; see
    docs/performance.md). Over these 40 s sessions they stay far below a millimetre."""
    for sc, rb in zip(scs, simulate_batch(scs), strict=True):
        r1 = simulate(sc)
        assert rb.summary.collision == r1.summary.collision
        assert abs(rb.summary.jam_lifetime_s - r1.summary.jam_lifetime_s) <= 0.5
        length = sc.ring.length_m
        # positions are wrapped: a car at the origin may read 0 in one run and L − ε in the other
        wrapped = np.mod(rb.traffic["position_m"] - r1.traffic["position_m"] + length / 2, length)
        np.testing.assert_allclose(wrapped - length / 2, 0.0, atol=1e-3)
        for k in ("odometer_m", "speed_mps", "gap_m"):
            np.testing.assert_allclose(rb.traffic[k], r1.traffic[k], rtol=1e-4, atol=1e-3)
        # the acceleration is a speed difference over one step: the speeds' 1 mm/s is 1 cm/s²
        dt = sc.time.dt_s
        np.testing.assert_allclose(rb.traffic["accel_mps2"], r1.traffic["accel_mps2"],
                                   rtol=1e-4, atol=1e-3 / dt)  # fmt: skip
        for k in r1.ego:  # forces in N: compare against the signal's own scale
            scale = np.nanmax(np.abs(r1.ego[k]), initial=1.0)
            np.testing.assert_allclose(rb.ego[k], r1.ego[k], rtol=0, atol=1e-3 * scale)
