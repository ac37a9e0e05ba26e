"""PID: proportional, integral, filtered derivative, saturation and anti-windup, by hand."""

import jax.numpy as jnp
import pytest

from phantomjam.control.pid import PIDGains, pid_init, pid_step


def run(gains, errors, dt):
    state, out = pid_init(), []
    for e in errors:
        u, state = pid_step(gains, state, jnp.float32(e), dt)
        out.append(float(u))
    return out, state


def test_proportional_and_clamp():
    g = PIDGains(1.0, 0.0, 0.0, 0.01)
    assert run(g, [0.3, 2.0, -1.0], 0.001)[0] == pytest.approx([0.3, 1.0, 0.0])


def test_integral_accumulates():
    # Ki = 0.5, e = 1 for 10 steps of 0.1 s: I = 1 m → u = 0.5
    out, state = run(PIDGains(0.0, 0.5, 0.0, 0.01), [1.0] * 10, 0.1)
    assert out[-1] == pytest.approx(0.5) and float(state.integral) == pytest.approx(1.0)


def test_saturation_and_recovery_without_windup():
    # Kp = 1, Ki = 1, e = 5 for 10 s saturates the output at 1. Without anti-windup I would
    # reach 50 m and hold u at 1 for ~100 s after the error turns to −0.5; with conditional
    # integration I stays 0 while saturated, so u drops to 0 at once.
    g = PIDGains(1.0, 1.0, 0.0, 0.01)
    out, state = run(g, [5.0] * 100 + [-0.5] * 3, 0.1)
    assert out[99] == 1.0 and float(state.integral) == pytest.approx(0.0)
    assert out[100] == 0.0


def test_integral_resumes_when_not_saturated():
    # Kp = 0.5, Ki = 1, e = 0.2 (u = 0.1 + I): unsaturated, so I grows by 0.02 each 0.1 s
    out, _ = run(PIDGains(0.5, 1.0, 0.0, 0.01), [0.2] * 5, 0.1)
    assert out == pytest.approx([0.12, 0.14, 0.16, 0.18, 0.2])


def test_filtered_derivative():
    # Kd = 1, τ_f = 0.01 s, dt = 1 ms, e steps 0 → 0.01: D₁ = 0.01/(0.011) = 0.909,
    # then D_k = D_{k−1}·τ_f/(τ_f + dt) = D·0.90909 while e stays
    out, _ = run(PIDGains(0.0, 0.0, 1.0, 0.01), [0.01, 0.01, 0.01], 0.001)
    assert out == pytest.approx([0.909091, 0.826446, 0.751315], abs=1e-5)


def test_negative_integral_gain_is_taken_literally():
    # The seed's brake PID (Kp 0.7, Ki −0.04, Kd 0.1, Simulink τ_f 0.01 s) on a constant
    # excess of 1 m/s at 1 kHz: the derivative kick dies within ~0.1 s; after 5 s the
    # integral term has removed 0.04·5 = 0.2: u = 0.7 − 0.2 = 0.5
    out, _ = run(PIDGains(0.7, -0.04, 0.1, 0.01), [1.0] * 5000, 0.001)
    assert out[0] == 1.0  # the kick saturates: 0.7 + 0.1·1/0.011 > 1
    assert out[-1] == pytest.approx(0.5, abs=1e-3)


def test_the_negative_integral_carries_over_to_the_next_braking():
    # The inactive PID is fed 0 (the seed's switch), which holds its integral: 5 s of 1 m/s
    # excess, 1 s released, then the same excess again starts from u = 0.7 − 0.04·5 = 0.5, not
    # from 0.7 — the brake fades from one braking to the next (docs/model.md). Kd = 0 here.
    out, state = run(PIDGains(0.7, -0.04, 0.0, 0.01), [1.0] * 500 + [0.0] * 100 + [1.0], 0.01)
    assert out[499] == pytest.approx(0.5, abs=1e-4)
    assert out[599] == 0.0  # fed 0: the integral term alone, −0.2, clamps to 0
    assert out[600] == pytest.approx(0.7 - 0.04 * 5.01, abs=1e-4)
    assert float(state.integral) == pytest.approx(5.01, abs=1e-4)
