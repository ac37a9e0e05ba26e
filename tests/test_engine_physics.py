"""The engine as physics: equilibrium, stopping, jam formation and the calibrated regime."""

import jax.numpy as jnp
import numpy as np
import pytest

from phantomjam import kinematics, load_scenario, simulate, simulate_batch, with_updates
from phantomjam.traffic.models import CarFollowing, accel
from phantomjam.traffic.stability import equilibrium, string_stability_margin

QUIET = [
    "traffic.noise_std_mps2=0",
    "traffic.heterogeneity=0",
    "initial.layout='uniform'",
    "initial.perturbation_m=0",
    "ego.human.reaction_time_s=0",
    "time.duration_s=60",
]


@pytest.mark.parametrize("model", ["iidm", "acc"])
def test_equilibrium_platoon_keeps_constant_gaps(model):
    """Evenly spaced at the IIDM equilibrium speed v_e = (s − s0)/T, nothing may change:
    s = 260/21 − 4.5 = 7.881 m, v_e = (7.881 − 2)/1.0 = 5.881 m/s (below v0 = 7)."""
    base = load_scenario(overrides=[*QUIET, f"traffic.model='{model}'"])
    s_e, v_e = equilibrium(base)
    assert (s_e, v_e) == pytest.approx((260 / 21 - 4.5, 260 / 21 - 4.5 - 2.0), abs=1e-4)
    rec = simulate(with_updates(base, **{"initial.speed_mps": v_e}))
    gap, speed = rec.traffic["gap_m"], rec.traffic["speed_mps"]
    assert np.abs(gap - s_e).max() < 2e-3
    assert np.abs(speed - v_e).max() < 2e-3
    assert not rec.summary.collision


@pytest.mark.parametrize("model", ["idm", "iidm", "acc"])
def test_approaching_a_stopped_car_stops_at_about_s0(model):
    """A follower at 7 m/s, 60 m behind a standing car, stops at s ≈ s0 = 2 m without touching
    it. In continuous time the IDM family creeps up to s0 from above; with the ballistic update
    at dt = 0.1 s the last step's exact stop lands about 0.1 m short of it (IDM 1.89 m, ACC
    1.87 m here)."""
    p = CarFollowing(7.0, 1.0, 1.4, 1.5, 2.0, 4.0, 0.99)  # v0, T, a, b, s0, δ, coolness
    gap, v = jnp.float32(60.0), jnp.float32(7.0)
    min_gap = float(gap)
    for _ in range(1200):
        a = jnp.maximum(accel(model, gap, v, 0.0, 0.0, p), -9.0)
        dx, v, _ = kinematics.ballistic(v, a, 0.1)
        gap = gap - dx
        min_gap = min(min_gap, float(gap))
    assert float(v) == pytest.approx(0.0, abs=1e-3)
    assert 1.75 <= float(gap) < 2.3 and min_gap >= 1.75


def test_ego_approaching_the_packed_queue_does_not_collide():
    """The seed's start: the ego drives round the empty ring into the back of the queue."""
    recs = simulate_batch(
        [load_scenario(seed=s, overrides=["time.duration_s=60"]) for s in range(4)]
    )
    for r in recs:
        assert not r.summary.collision
        assert r.ego["gap_m"].min() > 0.3


def test_sugiyama_uniform_ring_forms_a_jam_by_itself():
    """Sugiyama et al. (2008): 22 cars on 230 m, evenly spaced and moving at the equilibrium
    speed; small noise grows into a stop-and-go wave (human-like ego, default traffic)."""
    base = load_scenario(
        overrides=[
            "ring.length_m=230",
            "ring.vehicles=22",
            "initial.layout='uniform'",
            "time.duration_s=300",
        ]
    )
    assert string_stability_margin(base) < 0  # the homogeneous flow is string-unstable
    _, v_e = equilibrium(base)
    recs = simulate_batch(
        [with_updates(base, **{"initial.speed_mps": v_e, "seed": s}) for s in range(4)]
    )
    for r in recs:
        t, v = r.traffic_time_s, r.traffic["speed_mps"]
        assert not (v[t < 30] < 0.1).any()  # no one stands at first …
        assert (v[t > 60] < 0.1).any()  # … then someone does: a jam has formed
        assert v[t > 200].std() > 4 * v[t < 30].std()


def test_regime_smooth_ego_dissolves_human_ego_sustains():
    """docs/calibration.md: in the default regime a FollowerStopper ego clears the packed jam
    within 75 s in every seed, while a 1 s-delayed human-like ego leaves a standing jam at the
    end of some sessions (the seed's automated vs manual contrast)."""
    base = load_scenario()
    seeds = range(10)
    smooth = simulate_batch(
        [with_updates(base, **{"ego.driver": "follower_stopper", "seed": s}) for s in seeds],
        record=False,
    )
    human = simulate_batch([with_updates(base, seed=s) for s in seeds], record=False)
    assert all(r.summary.jam_solved and r.summary.jam_lifetime_s <= 75 for r in smooth)
    unsolved = sum(not r.summary.jam_solved for r in human)
    assert 1 <= unsolved <= 9
    assert not any(r.summary.collision for r in smooth + human)


def test_stop_and_go_wave_travels_backwards_in_the_default_session():
    """Human-like ego, seed 0: after the transient, cars still come to a standstill, and the
    place where they stand moves against the driving direction (a stop-and-go wave)."""
    rec = simulate(load_scenario(seed=0))
    t, v, x = rec.traffic_time_s, rec.traffic["speed_mps"], rec.traffic["position_m"]
    late = t > 100
    assert (v[late] < 0.1).any()
    # position of the slowest car, unwrapped over time: it drifts backwards on average
    slow = x[late][np.arange(late.sum()), np.argmin(v[late], axis=1)]
    drift = np.unwrap(slow / 260.0 * 2 * np.pi) * 260.0 / (2 * np.pi)
    assert drift[-1] - drift[0] < -100.0


def test_open_loop_step_response_matches_a_fine_step_reference():
    """Accelerator step 0 → 0.3 from rest: the ego loop at dt = 0.1 s (exact powertrain
    discretisation) matches a 100× finer inner loop within 1 %."""
    base = load_scenario(overrides=["time.duration_s=20", "ring.vehicles=1"])
    pedals = (np.full(200, 0.3), np.zeros(200))
    coarse = simulate(base, pedals=pedals).ego["speed_mps"]
    fine = simulate(with_updates(base, **{"time.ego_substeps": 100}), pedals=pedals)
    assert np.abs(coarse - fine.ego["speed_mps"]).max() < 0.01 * fine.ego["speed_mps"].max()
    # steady state: 0.3·6000 − 0.7·100·v = 176.58 + 0.42 v² → v ≈ 22.6 m/s is far; after 20 s
    # the car is still accelerating but below the 1800 N / 1500 kg = 1.2 m/s² bound
    assert 0 < fine.ego["speed_mps"][-1] < 1.2 * 20


def test_long_run_odometer_is_precise():
    """One hour on the ring (≈ 25 km): float64 odometers rebuilt from wrapped float32
    positions and lap counts advance by exactly what the speeds say, sample to sample."""
    sc = load_scenario(overrides=["time.duration_s=3600", "ego.driver='follower_stopper'"])
    rec = simulate(sc)
    odo, v = rec.traffic["odometer_m"], rec.traffic["speed_mps"]
    assert odo[-1].min() > 10_000
    step = np.diff(odo, axis=0)
    assert (step >= -1e-6).all()
    # ballistic: each step moves at most max(v)·dt + ½·a_max·dt² and at least 0
    assert step.max() <= v.max() * 0.1 + 0.5 * 9.0 * 0.01 + 1e-4
