"""The shared controller's switching logic, PIDs and pedal forces (seed eq. 3, App. A)."""

import jax
import jax.numpy as jnp
import pytest

from phantomjam.config import Scenario
from phantomjam.control.shared import (
    AUTOMATED,
    HAPTIC,
    MANUAL,
    controller_init,
    controller_step,
    guide,
    haptic_stiffness,
    render,
)
from phantomjam.engine import params_of

P = params_of(Scenario()).rig.controller  # the seed's controller, U = 7 m/s
FAR = 100.0  # a gap beyond Δx₃: v_cmd = U


def step(speed, condition=MANUAL, acc=(0.0, 0.0), brk=(0.0, 0.0), gap=FAR, n=1, dt=0.001):
    state = controller_init()
    for _ in range(n):
        out, state = controller_step(P, state, gap, speed, speed, *acc, *brk, dt, condition)
    return out


def test_switching_band():
    # e = 7 − 5 = 2 > 0: accelerate (Kp·e alone saturates), brake released
    out = step(5.0)
    assert float(out.v_cmd_mps) == 7.0
    assert float(out.accel_ideal) == 1.0 and float(out.brake_ideal) == 0.0
    # e = 7 − 7.1 = −0.1 ∈ [−0.25, 0]: release both (engine braking)
    out = step(7.1)
    assert float(out.accel_ideal) == 0.0 and float(out.brake_ideal) == 0.0
    # e = 7 − 7.24 = −0.24: still inside the band
    assert float(step(7.24).brake_ideal) == 0.0


def test_brake_acts_on_the_speed_excess():
    # e = 7 − 7.5 = −0.5 < −0.25: the brake PID gets +0.5. After 1 s at 1 kHz the derivative
    # kick has decayed; u = 0.7·0.5 + (−0.04)·(0.5·1 s) = 0.35 − 0.02 = 0.33
    out = step(7.5, n=1000)
    assert float(out.accel_ideal) == 0.0
    assert float(out.brake_ideal) == pytest.approx(0.33, abs=1e-3)


def test_accelerator_proportional_region():
    # e = 7 − 6.8 = 0.2: after 1 s, u = 1·0.2 + 0.01·0.2·1 = 0.202 (derivative decayed)
    assert float(step(6.8, n=1000).accel_ideal) == pytest.approx(0.202, abs=1e-3)


def test_haptic_stiffness_sign_and_magnitude():
    # release side: θ = 0.2 > θ_id = 0.1 → K + 300·0.1 = 130 N/rad (stiffer)
    assert float(haptic_stiffness(P, 0.2, 0.1)) == pytest.approx(130.0)
    # press side: θ = 0.05 < θ_id = 0.1 → K + 30·(−0.05) = 98.5 N/rad (softer)
    assert float(haptic_stiffness(P, 0.05, 0.1)) == pytest.approx(98.5)


def test_condition_forces():
    # accelerator at θ = 0.15 rad, at rest; e = 7 − 6.8 = 0.2 → after 1 s S_ideal = 0.202,
    # θ_id = 0.0606 rad. Manual: F0 + Kθ = 10 + 15 = 25 N.
    acc = (0.15, 0.0)
    manual = step(6.8, MANUAL, acc=acc, n=1000)
    assert float(manual.accel_force_n) == pytest.approx(25.0, abs=1e-4)
    # Haptic: stiffness 100 + 300·(0.15 − 0.0606) = 126.82 → F = 10 + 126.82·0.15 = 29.02 N
    haptic = step(6.8, HAPTIC, acc=acc, n=1000)
    assert float(haptic.accel_stiffness_npr) == pytest.approx(126.82, abs=0.05)
    assert float(haptic.accel_force_n) == pytest.approx(29.02, abs=0.01)
    assert float(haptic.brake_force_n) == pytest.approx(10.0)  # the brake stays manual
    # Automated: + K_a(θ − θ_id) = 5000·0.0894 = 447 N pushing the pedal back up
    auto = step(6.8, AUTOMATED, acc=acc, n=1000)
    assert float(auto.accel_force_n) == pytest.approx(25.0 + 5000 * (0.15 - 0.0606), abs=0.5)


def test_controller_step_is_jittable_and_batched():
    f = jax.jit(
        jax.vmap(controller_step, in_axes=(None, None, 0, 0, 0, None, None, None, None, None, 0))
    )
    out, _ = f(
        P,
        controller_init(),
        jnp.array([3.0, 100.0, 100.0]),
        jnp.array([5.0, 5.0, 7.5]),
        jnp.array([5.0, 5.0, 7.5]),
        0.0,
        0.0,
        0.0,
        0.0,
        0.001,
        jnp.array([MANUAL, HAPTIC, AUTOMATED]),
    )
    # gap 3 m < Δx₁ = 4.5 m: v_cmd = 0 → brake; gap 100 m: v_cmd = U
    assert list(map(float, out.v_cmd_mps)) == [0.0, 7.0, 7.0]
    assert float(out.brake_ideal[0]) > 0 and float(out.accel_ideal[1]) == 1.0


def test_the_loaders_render_a_command_until_the_next():
    """guide() computes a command and changes no force; render() of it at the pedal angles is
    what controller_step returns in the same tick (the engine renders it during the next)."""
    first = controller_init()
    assert float(first.guidance.accel_ideal) == 0.0  # nothing commanded yet: both released
    state = guide(P, first, FAR, 6.8, 6.8, 0.001)
    # first tick, e = 0.2: D = 0.2/(τ_f + dt) = 0.2/0.011 = 18.18, so Kp·e + Kd·D =
    # 0.2 + 0.05·18.18 = 1.11 → the accelerator PID saturates: S_ideal = 1, θ_id = 0.3 rad
    assert float(state.guidance.accel_ideal) == 1.0
    out = render(P, state.guidance, 0.15, 0.0, 0.0, 0.0, AUTOMATED)
    same, same_state = controller_step(P, first, FAR, 6.8, 6.8, 0.15, 0.0, 0.0, 0.0, 0.001,
                                       AUTOMATED)  # fmt: skip
    for a, b in zip(out, same, strict=True):
        assert float(a) == float(b)
    assert same_state.guidance == state.guidance
    # automated at θ = 0.15: F0 + Kθ + K_a(θ − θ_id) = 10 + 15 + 5000·(0.15 − 0.3) = −725 N
    assert float(out.accel_force_n) == pytest.approx(-725.0, abs=1e-3)
    # the initial command (θ_id = 0) pulls it back up: 25 + 5000·0.15 = 775 N
    rest = render(P, first.guidance, 0.15, 0.0, 0.0, 0.0, AUTOMATED)
    assert float(rest.accel_force_n) == pytest.approx(775.0, abs=1e-3)


def test_force_feedback_and_brake_guidance_by_hand():
    """Designs beyond the seed (docs/guidance.md), in haptic only: force feedback
    + K_F·(θ − θ_id) on the accelerator, + K_B·(θ_b − θ_b,id) on the brake."""
    from phantomjam.control.shared import Guidance

    designs = P._replace(
        haptic_release_npr2=jnp.float32(0.0),
        haptic_press_npr2=jnp.float32(0.0),
        haptic_force_release_npr=jnp.float32(100.0),
        haptic_force_press_npr=jnp.float32(40.0),
        brake_guidance_npr=jnp.float32(50.0),
    )
    # ideal accelerator 1/6 of 0.3 rad = 0.05 rad, ideal brake 0
    g = Guidance(jnp.float32(7.0), jnp.float32(1.0 / 6.0), jnp.float32(0.0))
    # θ = 0.15 > 0.05: F0 + K·θ + 100·0.10 = 10 + 15 + 10 = 35 N; brake θ_b = 0.1:
    # 10 + 10 + 50·0.1 = 25 N; tangents K + K_F = 200 and K + K_B = 150 N/rad
    out = render(designs, g, 0.15, 0.0, 0.1, 0.0, HAPTIC)
    assert float(out.accel_force_n) == pytest.approx(35.0, rel=1e-5)
    assert float(out.accel_tangent_npr) == pytest.approx(200.0, rel=1e-5)
    assert float(out.brake_force_n) == pytest.approx(25.0, rel=1e-5)
    assert float(out.brake_tangent_npr) == pytest.approx(150.0, rel=1e-5)
    # θ = 0.02 < 0.05: the press side, 10 + 2 + 40·(−0.03) = 10.8 N
    assert float(render(designs, g, 0.02, 0.0, 0.0, 0.0, HAPTIC).accel_force_n) == pytest.approx(
        10.8, rel=1e-5
    )
    # manual: the normal pedals whatever the gains
    man = render(designs, g, 0.15, 0.0, 0.1, 0.0, MANUAL)
    assert float(man.accel_force_n) == pytest.approx(25.0) and float(man.brake_force_n) == 20.0
