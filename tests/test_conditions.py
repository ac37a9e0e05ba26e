"""The three conditions on active pedals, the shared controller in the loop and the silent
failure (seed §III.1), through the engine at the 1 kHz pedal rate."""

import numpy as np
import pytest

from phantomjam import load_scenario, simulate, simulate_batch, with_updates


def condition(name, *more, duration=540.0):
    return load_scenario(
        overrides=[f"ego.condition='{name}'", f"time.duration_s={duration}", *more]
    )


@pytest.fixture(scope="module")
def automated_runs():
    base = condition("automated")
    return simulate_batch([with_updates(base, seed=s) for s in range(20)])


def test_automated_dissolves_the_packed_jam_in_every_seed(automated_runs):
    """Seed §III.2 and Stern et al. (2018): with the pedals automated the jam of the packed
    start is gone within the 75 s transient, in every one of 20 seeds."""
    for r in automated_runs:
        t, v = r.traffic_time_s, r.traffic["speed_mps"]
        assert not (v[(t > 75) & (t < 480)] < 0.1).any()
        assert r.summary.first_collision_s is None or r.summary.first_collision_s >= 480


def test_automated_gap_settles_around_a_constant(automated_runs):
    """Seed Fig. 5c: after the transient the automated ego keeps an almost constant gap
    (the seed: ≈ 6.5 m; here ≈ 5.7 m, just above FollowerStopper's Δx₂ = 5.25 m)."""
    gaps = np.array([r.ego["gap_m"][(r.time_s > 100) & (r.time_s < 480)] for r in automated_runs])
    assert gaps.std(axis=1).max() < 0.5
    assert 5.25 < gaps.mean() < 7.0


def test_after_the_failure_the_automated_ego_collides(automated_runs):
    """Fed a gap of 1000 m, the automation drives the accelerator down and nobody overrides:
    the silent failure is really dangerous."""
    for r in automated_runs:
        assert r.summary.collision and 480 <= r.summary.first_collision_s < 500
        after = r.time_s >= 480
        assert (r.ego["v_cmd_mps"][after] == 7.0).all()
        assert r.ego["failure_active"][after].all() and not r.ego["failure_active"][~after].any()
        assert not r.ego["driver_in_control"].any()


def test_haptic_failure_commands_the_limit_and_softens_the_accelerator():
    """In haptic, v_cmd = U after the failure; wherever the accelerator is then below its
    ideal angle the pedal is softer than its spring (K + 30·(θ − θ_ideal) < K)."""
    r = simulate(condition("haptic"))
    after = r.time_s >= 480
    assert (r.ego["v_cmd_mps"][after] == 7.0).all()
    below = after & (r.ego["accel_pedal"] < r.ego["accel_pedal_ideal"])
    assert below.any()
    assert (r.ego["accel_pedal_stiffness"][below] < 100.0).all()
    assert r.ego["driver_in_control"].all()


def test_zero_haptic_gain_is_the_manual_condition():
    """K_h = 0: the haptic pedal is the manual one, so up to the failure (which only the
    haptic controller sees) the two sessions are identical."""
    manual = simulate(condition("manual", duration=200.0))
    haptic = simulate(
        condition(
            "haptic",
            "ego.controller.haptic_release_npr2=0",
            "ego.controller.haptic_press_npr2=0",
            duration=200.0,
        )
    )
    for k in ("speed_mps", "gap_m", "accel_pedal", "brake_pedal"):
        assert np.array_equal(manual.ego[k], haptic.ego[k])


def test_session_ends_after_the_driver_regains_control():
    """Haptic: the end rule stops the session end_after_control_s after the first brake press
    following the failure; the recording ends there and the summary says when."""
    r = simulate(condition("haptic", "ego.failure.end_after_control_s=5"))
    s = r.summary
    assert s.control_regained_s is not None and s.control_regained_s >= 480
    assert s.session_end_s == pytest.approx(s.control_regained_s + 5.0, abs=1e-3)
    assert r.time_s[-1] < s.session_end_s and s.duration_s == s.session_end_s


def test_direct_condition_records_no_controller():
    r = simulate(load_scenario(overrides=["time.duration_s=10"]))
    assert np.isnan(r.ego["v_cmd_mps"]).all() and r.ego["driver_in_control"].all()


def test_pressing_the_brake_overrides_the_automation():
    """With a supervising driver who takes over below a time-to-collision of 2.5 s (2 s out of
    the loop), the brake press after the failure overrides the automation for good: the driver
    is in control from then on, the takeover time is recorded and the end rule cuts the
    session."""
    r = simulate(condition("automated", "ego.human.takeover_ttc_s=2.5"))
    s = r.summary
    # the hazard (TTC < 2.5 s) appears after the onset and is acted on 2 s later at the earliest
    assert s.control_regained_s is not None and 482 <= s.control_regained_s < 490
    t, in_control = r.time_s, r.ego["driver_in_control"]
    assert not in_control[t < 480].any()
    assert in_control[t > s.control_regained_s].all()
    assert s.session_end_s == pytest.approx(s.control_regained_s + 10.0, abs=1e-3)


def test_runs_of_different_lengths_share_a_batch():
    """A batch runs to its longest run; a shorter one is tracked and recorded up to its own end,
    as when it runs alone (to float rounding: the batch vectorises differently)."""
    short, long = condition("manual", duration=20.0), condition("haptic", duration=30.0)
    batched = simulate_batch([short, long])
    alone = simulate(short)
    assert batched[0].time_s[-1] == pytest.approx(19.9) and batched[1].time_s[-1] == pytest.approx(
        29.9
    )
    assert batched[0].summary.duration_s == 20.0
    np.testing.assert_allclose(batched[0].ego["speed_mps"], alone.ego["speed_mps"], atol=1e-3)
    assert batched[0].summary.jam_lifetime_s == pytest.approx(alone.summary.jam_lifetime_s)
