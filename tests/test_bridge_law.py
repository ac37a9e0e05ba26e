"""The loader law the host sends (bridge.law) is the shared controller's render, and the
software pedal (bridge.sim) integrates the same equation as pedal_step."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from phantomjam.bridge import sim
from phantomjam.bridge.law import PedalLaw, law_force, law_terms
from phantomjam.config import Scenario, with_updates
from phantomjam.control.shared import AUTOMATED, HAPTIC, MANUAL, Guidance, render
from phantomjam.engine import params_of
from phantomjam.pedal import pedal_step

P = params_of(Scenario()).rig.controller  # the default controller and pedals
DEFAULT = P.accel_pedal
ANGLE = st.floats(0.0, 0.3)
RATE = st.floats(-3.0, 3.0)
IDEAL = st.floats(0.0, 1.0)


def _render(ideal, angle, rate, condition):
    g = Guidance(jnp.float32(0.0), jnp.float32(ideal), jnp.float32(ideal))
    a = jnp.float32(angle)
    return render(P, g, a, jnp.float32(rate), a, jnp.float32(rate), condition)


@pytest.mark.parametrize(
    ("condition", "name", "servo"),
    [("manual", MANUAL, False), ("haptic", HAPTIC, False), ("automated", AUTOMATED, True)],
)
@given(ideal=IDEAL, angle=ANGLE, rate=RATE)
def test_law_renders_the_shared_controller(condition, name, servo, ideal, angle, rate):
    scenario = with_updates(Scenario(), **{"ego.condition": condition})
    out = _render(ideal, angle, rate, name)
    for pedal, expected in (("accelerator", out.accel_force_n), ("brake", out.brake_force_n)):
        law = PedalLaw.from_scenario(scenario, pedal)
        terms = law_terms(law, ideal * law.max_angle_rad, servo, angle)
        # float32 render against float64 law: a few ulp of ≈ 500 N (automated)
        assert law_force(terms, angle, rate) == pytest.approx(float(expected), abs=2e-3)


def test_law_by_hand():
    law = PedalLaw.from_scenario(
        with_updates(Scenario(), **{"ego.condition": "haptic"}), "accelerator"
    )
    # haptic, θ = 0.2 above θ_id = 0.1: K_s = K + 300·θ = 160 N/rad about θ_ref = 0.1 with
    # F_p = 10 + 100·0.1 = 20 N: F = 20 + 160·0.1 = 36 N = F0 + (K + 300·0.1)·0.2 (MODEL §4d)
    t = law_terms(law, 0.1, False, 0.2)
    assert (t.stiffness_npr, t.preload_n, t.reference_angle_rad) == pytest.approx((160, 20, 0.1))
    assert law_force(t, 0.2, 0.0) == pytest.approx(36.0)
    # the servo: K + K_a = 5100 N/rad, c = b + b_a = 57 N·s/rad
    t = law_terms(law, 0.1, True, 0.2)
    assert (t.stiffness_npr, t.damping_nspr) == pytest.approx((5100, 57))


def _x(angle=0.0, rate=0.0, k=100.0, passive=0.0):
    return jnp.array([angle, rate, k, passive], dtype=jnp.float32)


def _u(k=100.0, preload=10.0, ref=0.0, c=3.0, limit=200.0, rate_limit=1e9, foot=0.0, on=0.0):
    return jnp.array([k, preload, ref, c, limit, rate_limit, foot, on], dtype=jnp.float32)


K_F, B_F = 300.0, 5.0  # the scenario's foot (ego.human.foot_stiffness_npr, foot_damping_nspr)


_device = jax.jit(lambda x, u: sim.device_step(DEFAULT, K_F, B_F, x, u, 1e-3))


def _step(x, u):
    return np.asarray(_device(x, u))


@given(angle=ANGLE, rate=RATE, k=st.floats(0, 6000), ref=ANGLE, foot=ANGLE, on=st.booleans())
def test_sim_integrates_pedal_step(angle, rate, k, ref, foot, on):
    # unclamped and active: the device's law and the foot, assembled by hand, into pedal_step
    y = _step(
        _x(angle, rate, k), _u(k=k, preload=12.0, ref=ref, c=4.0, limit=1e9, foot=foot, on=on)
    )
    k_f, b_f = (K_F, B_F) if on else (0.0, 0.0)
    push = (10.0 + 100.0 * foot + K_F * foot) if on else 0.0
    el = 12.0 + k * (angle - ref) + k_f * angle
    a, r = pedal_step(
        DEFAULT, jnp.float32(angle), jnp.float32(rate), push, el, k + k_f, 4.0 + b_f, 1e-3
    )
    assert y[sim.X_ANGLE] == pytest.approx(float(a), abs=1e-6)
    assert y[sim.X_RATE] == pytest.approx(float(r), rel=1e-5, abs=1e-4)


@jax.jit
def _settle(u, x):
    """5 s of the device at 1 kHz from x under constant inputs u."""
    y = jax.lax.fori_loop(0, 5000, lambda _, y: _device(y[:4], u), _device(x, u))
    return y


def _settled(u, x=None):
    return np.asarray(_settle(u, _x() if x is None else x))


def test_sim_equilibrium_by_hand():
    # foot commanding φ = 0.1 rad on a loader rendering F = 10 + 200·θ (θ_ref = 0):
    # 10 + 100·0.1 + 300·(0.1 − θ) = 10 + 200·θ → θ = 40/500 = 0.08 rad; the load cell reads
    # the foot's force there, 10 + 200·0.08 = 26 N
    y = _settled(_u(k=200.0, foot=0.1, on=1.0), x=_x(k=200.0))
    assert y[sim.X_ANGLE] == pytest.approx(0.08, abs=1e-4)
    assert y[sim.Y_MEASURED] == pytest.approx(26.0, abs=0.05)
    assert y[sim.Y_COMMANDED] == pytest.approx(26.0, abs=0.05)


def test_sim_passive_spring_ignores_the_command():
    # fully passive (blend 1): the scenario's pedal F0 + Kθ, whatever the command says:
    # 10 + 100·0.1 + 300·(0.1 − θ) = 10 + 100·θ → θ = 0.1
    y = _settled(_u(k=5000.0, preload=-50.0, foot=0.1, on=1.0), x=_x(passive=1.0))
    assert y[sim.X_ANGLE] == pytest.approx(0.1, abs=1e-4)


def test_sim_clamps_force_and_slews_stiffness():
    # the servo at 5100 N/rad about 0 with the pedal held at 0.2 rad asks 10 + 1020 N: clamped
    y = _step(_x(0.2, 0.0, 5100.0), _u(k=5100.0, limit=25.0))
    assert y[sim.Y_COMMANDED] == pytest.approx(25.0)
    # 100 → 5100 N/rad at 50 000 N/rad/s: 50 N/rad per millisecond
    y = _step(_x(0.0, 0.0, 100.0), _u(k=5100.0, rate_limit=50_000.0))
    assert y[sim.X_STIFFNESS] == pytest.approx(150.0)


def test_fault_specs():
    f = sim.parse_faults(["drop:0.1", "delay:5", "corrupt:0.2", "stop-after:3"])
    assert (f.drop, f.delay_ms, f.corrupt, f.stop_after_s) == (0.1, 5.0, 0.2, 3.0)
    for bad in ("drop:2", "delay:-1", "stop-after:x", "jitter:3", "drop"):
        with pytest.raises(ValueError, match="allowed drop:P"):
            sim.parse_faults([bad])
