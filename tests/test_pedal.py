"""Pedal physics: equilibria by hand, end stops, and the 1 kHz integration against a 10× finer
reference, also at the stiffest (automated) setting."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from phantomjam.config import Scenario
from phantomjam.engine import params_of
from phantomjam.pedal import elastic_force, pedal_step

P = params_of(Scenario()).rig.controller  # the default controller and pedals
DEFAULT = P.accel_pedal  # θ_max 0.3 rad, F0 10 N, K 100 N/rad, b 3 N·s/rad, r 0.2 m, 1.5 kg
K_A, B_A = float(P.automation_stiffness_npr), float(P.automation_damping_nspr)


def simulate_pedal(foot_n, duration_s, h, ideal=None):
    """θ(t) from rest under a constant foot force; ``ideal`` adds the automation force."""

    def body(carry, _):
        angle, rate = carry
        el = elastic_force(DEFAULT, angle)
        k, damping = DEFAULT.stiffness_npr, DEFAULT.damping_nspr
        if ideal is not None:
            el, k, damping = el + K_A * (angle - ideal), k + K_A, damping + B_A
        angle, rate = pedal_step(DEFAULT, angle, rate, foot_n, el, k, damping, h)
        return (angle, rate), angle

    n = round(duration_s / h)
    _, angles = jax.lax.scan(body, (jnp.float32(0.0), jnp.float32(0.0)), None, length=n)
    return np.asarray(angles)


def test_manual_equilibrium():
    # F_foot = F0 + Kθ: 25 N → θ = (25 − 10)/100 = 0.15 rad (after the 2.9 Hz, ζ ≈ 0.09 ring-out)
    angles = simulate_pedal(25.0, 20.0, 0.001)
    assert angles[-1] == pytest.approx(0.15, abs=1e-4)


def test_end_stops():
    assert simulate_pedal(500.0, 1.0, 0.001)[-1] == pytest.approx(0.3)  # pressed to θ_max
    assert simulate_pedal(5.0, 1.0, 0.001).max() == 0.0  # below the preload: does not move


def test_automation_steady_state_error_within_bound():
    # No foot: F0 + Kθ + K_a(θ − θ_id) = 0 → θ = (K_a θ_id − F0)/(K + K_a);
    # θ_id = 0.15: θ = (750 − 10)/5100 = 0.145098, error 0.0049 rad = 1.6 % of the travel
    angles = simulate_pedal(0.0, 1.0, 0.001, ideal=0.15)
    assert angles[-1] == pytest.approx(0.145098, abs=1e-5)
    assert (0.15 - angles[-1]) / 0.3 < 0.026  # the documented bound, 2.6 %


@pytest.mark.parametrize(("foot", "ideal"), [(25.0, None), (0.0, 0.15), (40.0, 0.1)])
def test_1khz_matches_a_10x_finer_reference(foot, ideal):
    coarse = simulate_pedal(foot, 2.0, 1e-3, ideal)
    fine = simulate_pedal(foot, 2.0, 1e-4, ideal)[9::10]
    span = max(np.ptp(fine), 1e-9)
    assert np.abs(coarse - fine).max() < 0.01 * span


def test_stiffest_setting_is_stable():
    # K + K_a = 5100 N/rad on m_eff·r = 0.3 kg·m: 130 rad/s, h·ω = 0.13 at 1 kHz; a kick from
    # the middle of the travel decays instead of growing
    def body(carry, _):
        angle, rate = carry
        el = elastic_force(DEFAULT, angle) + K_A * (angle - 0.15)
        k, c = DEFAULT.stiffness_npr + K_A, DEFAULT.damping_nspr + B_A
        angle, rate = pedal_step(DEFAULT, angle, rate, 0.0, el, k, c, 1e-3)
        return (angle, rate), angle

    _, angles = jax.lax.scan(body, (jnp.float32(0.1), jnp.float32(5.0)), None, length=3000)
    angles = np.asarray(angles)
    assert np.abs(angles[-500:] - angles[-1]).max() < 1e-6
    assert np.isfinite(angles).all() and 0.0 <= angles.min() and angles.max() <= 0.3
