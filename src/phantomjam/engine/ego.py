"""The ego's fast loop: ``ego_substeps`` updates at h = dt/ego_substeps inside one traffic step,
the traffic held (zero-order hold) — the control-loader rate of the seed's rig (≈ 1 kHz).

Two forms, chosen by ``structure.active_pedals``:

* direct (``ego.condition = "direct"``): the inputs are the pedal positions; powertrain and car
  only;
* measured (``ego.pedal_source = "measured"`` with active pedals): the inputs are the loaders'
  angles as measured at every substep (a person on real or remote pedals); the controller runs
  as below and its guidance goes out, the car gets the measured positions — no foot, no
  simulated pedals;
* active pedals (``manual``, ``haptic``, ``automated``): the inputs are the driver's *intended*
  pedal positions. Each substep runs the shared controller (phantomjam.control.shared: the
  loaders render the guidance of the tick before while the controller computes the next, as a
  rig's loaders and controller do), the foot on each pedal, both pedals' physics
  (phantomjam.pedal) and the car; the pedal angles are what reach the car.

The foot at the pedal rate (the virtual participant's second layer, MODEL.md §6). When the driver
intends to press a pedal, the foot pushes with the force the normal pedal needs at the command
angle φ, F0 + K·φ, plus a neuromuscular spring-damper K_f·(φ − θ) − b_f·θ̇ around it; otherwise it
is off that pedal. φ follows the intended angle through a first-order lag (the neural delay,
``ego.human.neural_lag_s``). The driver's intention is their own plus an adaptation δ (an
accelerator angle; the policy adds it to the whole pedal intention, so it also shapes when the foot
goes to the brake): a compliant driver lets the guidance force they feel on the accelerator beyond
the normal pedal's move their intention, dδ/dt = −(c·ΔF/K + (1 − c)·δ)/τ_c — c = 0 ignores it,
c = 1 follows it until it vanishes (at the ideal angle); off the accelerator δ fades to 0 with the
memory time τ_m (``compliance_memory_s``). The compliance sees only the part of the guidance
force above the driver's perceptual threshold (phantomjam.driver.perception). A stiff foot (high
K_f) holds its angle against the haptic force; a relaxed one yields; a force-task foot
(``haptic_force_task``, in haptic, on the accelerator) keeps its push with K_f and b_f divided by
the admittance ratio, so the pedal gives to the guidance at once. In ``automated`` the feet are
off both pedals until the driver takes over (``EgoInputs.takeover``, from the driver's
supervision, phantomjam.driver.human); from then on the automation is overridden for the rest of
the session (the seed's takeover): both pedals are the manual ones and the driver's own intent
drives them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from phantomjam import kinematics, vehicle
from phantomjam.arrays import Array
from phantomjam.control.shared import AUTOMATED, HAPTIC, MANUAL, guide, render
from phantomjam.driver.perception import felt_guidance_n
from phantomjam.engine.params import Params, Structure
from phantomjam.engine.state import DriverState, RigState, State
from phantomjam.pedal.dynamics import elastic_force, pedal_step
from phantomjam.signals import EgoInputs, EgoSignals


class EgoLoopOut(NamedTuple):
    """The ego's state after the fast loop, and the step's recorded signals."""

    dx_m: Array
    speed_mps: Array
    rig: RigState
    driver: DriverState  # the foot's command and the compliance advanced (the rest as given)
    signals: EgoSignals
    accel_substeps: Array  # (ego_substeps,) accelerator position the car got each substep
    brake_substeps: Array  # (ego_substeps,)


def per_substep(x, substeps: int):
    """An input of one value (held over the step) or of one value per substep, as (substeps,)."""
    return jnp.broadcast_to(x, (substeps,))


def _car_substep(vp, force, accel_pedal, brake_pedal, v, h):
    force = vehicle.powertrain_step(vp, force, vehicle.drive_force_target(vp, accel_pedal, v), h)
    a = vehicle.acceleration(vp, force, brake_pedal, v)
    ddx, v_new, _ = kinematics.ballistic(v, a, h)
    return ddx, v_new, force


def direct_loop(structure: Structure, params: Params, state: State, inputs: EgoInputs):
    n = structure.ego_substeps
    h = params.dt_s / n
    accel, brake = per_substep(inputs.accel_pedal, n), per_substep(inputs.brake_pedal, n)

    def pedals(i):
        if structure.outside_pedals:  # one position per substep (or one held)
            return accel[i], brake[i]
        return inputs.accel_pedal, inputs.brake_pedal  # the policy's, held over the step

    def sub(i, carry):
        dx, v, force = carry
        accel_i, brake_i = pedals(i)
        ddx, v, force = _car_substep(params.vehicle, force, accel_i, brake_i, v, h)
        return dx + ddx, v, force

    v0 = state.traffic.speed_mps[0]
    dx, v, force = jax.lax.fori_loop(0, n, sub, (jnp.zeros_like(v0), v0, state.car.drive_force_n))
    nan = jnp.full_like(v0, jnp.nan)
    signals = EgoSignals(
        v0, state.traffic.gap_m[0], accel[-1], brake[-1], force,
        nan, nan, nan, nan, nan, nan, jnp.zeros((), bool), jnp.ones((), bool),
    )  # fmt: skip
    return EgoLoopOut(dx, v, state.rig, state.driver, signals, accel, brake)


def _session_condition(ec, state: State, takeover):
    """Whether the driver has taken over (for good), has their feet on the pedals, and the
    condition the loaders render: after a takeover from the automation, the manual pedals."""
    automated = ec.condition == AUTOMATED
    taken_over = state.rig.taken_over | (automated & takeover)
    feet_on = ~automated | taken_over
    return taken_over, feet_on, jnp.where(automated & taken_over, MANUAL, ec.condition)


def _gap_seen(ec, failing, gap0, lead_speed, elapsed, dx):
    # The gap at the fast rate: the leader moves on at its speed (its speed held over the
    # traffic step), the ego by its own integrated motion. Holding the leader's *position*
    # instead would make the gap a 10 Hz sawtooth (0.5 m a step at 5 m/s), which the
    # FollowerStopper turns into v_cmd jumps of several m/s and the PIDs' derivative into
    # brake kicks at every traffic step.
    return jnp.where(failing, ec.fed_gap_m, gap0 + lead_speed * elapsed - dx)


def measured_loop(structure: Structure, params: Params, state: State, inputs: EgoInputs):
    """Active pedals whose angles are measured outside: the controller guides at every
    substep as in :func:`active_loop` (its guidance is what a real loader renders), the car
    gets the measured positions."""
    ec, vp = params.ego_control, params.vehicle
    cp = ec.controller
    acc_p, brk_p = cp.accel_pedal, cp.brake_pedal
    n = structure.ego_substeps
    h = params.dt_s / n
    failing = state.step.astype(params.dt_s.dtype) * params.dt_s >= ec.failure_time_s
    gap0, lead_speed = state.traffic.gap_m[0], state.traffic.speed_mps[-1]
    taken_over, feet_on, condition = _session_condition(ec, state, inputs.takeover)
    accel, brake = per_substep(inputs.accel_pedal, n), per_substep(inputs.brake_pedal, n)

    def sub(i, carry):
        dx, v, force, cs = carry
        gap = _gap_seen(ec, failing, gap0, lead_speed, i * h, dx)
        cs = guide(cp, cs, gap, v, lead_speed, h, structure.follower_stopper_variant)
        ddx, v, force = _car_substep(vp, force, accel[i], brake[i], v, h)
        return dx + ddx, v, force, cs

    v0 = state.traffic.speed_mps[0]
    carry = (jnp.zeros_like(v0), v0, state.car.drive_force_n, state.rig.controller)
    dx, v, force, cs = jax.lax.fori_loop(0, n, sub, carry)
    # the loaders' angles now, and their rates over the last substep
    angle = jnp.stack([accel[-1] * acc_p.max_angle_rad, brake[-1] * brk_p.max_angle_rad])
    before: Array
    if n > 1:
        before = jnp.stack([accel[-2] * acc_p.max_angle_rad, brake[-2] * brk_p.max_angle_rad])
    else:
        before = state.rig.pedal_angle_rad
    rate = (angle - before) / h
    out = render(cp, cs.guidance, angle[0], rate[0], angle[1], rate[1], condition)
    signals = EgoSignals(
        v0, gap0, accel[-1], brake[-1], force,
        out.v_cmd_mps, out.accel_ideal, out.brake_ideal, out.accel_force_n, out.brake_force_n,
        out.accel_stiffness_npr, failing, feet_on,
    )  # fmt: skip
    rig = RigState(angle, rate, cs, taken_over)
    return EgoLoopOut(dx, v, rig, state.driver, signals, accel, brake)


def active_loop(structure: Structure, params: Params, state: State, intent: EgoInputs):
    ec, vp = params.ego_control, params.vehicle
    cp = ec.controller
    acc_p, brk_p = cp.accel_pedal, cp.brake_pedal
    n = structure.ego_substeps
    h = params.dt_s / n
    t0 = state.step.astype(params.dt_s.dtype) * params.dt_s
    failing = t0 >= ec.failure_time_s
    gap0, lead_speed = state.traffic.gap_m[0], state.traffic.speed_mps[-1]
    taken_over, feet_on, condition = _session_condition(ec, state, intent.takeover)
    intended = (intent.accel_pedal * acc_p.max_angle_rad, intent.brake_pedal * brk_p.max_angle_rad)

    on_a, on_b = feet_on & (intended[0] > 0.0), feet_on & (intended[1] > 0.0)
    # the neural lag of the foot's command, exact over a substep (none at neural_lag_s = 0)
    lag = ec.neural_lag_s
    keep = jnp.where(lag > 0.0, jnp.exp(-h / jnp.maximum(lag, 1e-9)), 0.0)
    adapt = h / ec.compliance_time_s
    forget = h / ec.compliance_memory_s
    per_rad = (1.0 / acc_p.max_angle_rad, 1.0 / brk_p.max_angle_rad)
    per_newton = ec.compliance / jnp.maximum(acc_p.stiffness_npr, 1e-6)
    # a force-task foot (in haptic, on the guided accelerator) keeps its push and lets the pedal
    # give: its stiffness and damping divided by the admittance ratio. A haptic pedal without
    # guidance (no haptic gain) is the manual pedal, and the foot holds its position as there.
    guided = (
        (cp.haptic_release_npr2 > 0.0)
        | (cp.haptic_press_npr2 > 0.0)
        | (cp.haptic_force_release_npr > 0.0)
        | (cp.haptic_force_press_npr > 0.0)
    )
    yields = (condition == HAPTIC) & guided & (ec.haptic_force_task > 0.5)
    accel_foot = jnp.where(yields, 1.0 / ec.force_task_admittance_ratio, 1.0)

    def foot(p, on, command, admittance):
        """Force, stiffness and damping of the foot on one pedal (0 when off): the force the
        normal pedal needs at the command angle, F0 + K·φ, plus the foot's spring-damper
        around it, K_f·(φ − θ) − b_f·θ̇ (K_f·θ and b_f go to the pedal's integrator), both
        scaled by ``admittance`` (1: a position task)."""
        k_f = jnp.where(on, ec.foot_stiffness_npr * admittance, 0.0)
        push = jnp.where(on, p.preload_n + p.stiffness_npr * command, 0.0) + k_f * command
        return push, k_f, jnp.where(on, ec.foot_damping_nspr * admittance, 0.0)

    def press(p, on, command, angle, rate, elastic_n, tangent_npr, damping_nspr, admittance=1.0):
        """One pedal over a substep: the loader's reaction plus the foot on it."""
        push, k_f, b_f = foot(p, on, command, admittance)
        return pedal_step(p, angle, rate, push, elastic_n + k_f * angle, tangent_npr + k_f,
                          damping_nspr + b_f, h)  # fmt: skip

    def sub(i, carry):
        dx, v, force, th_a, w_a, th_b, w_b, cs, phi_a, phi_b, delta, seen_a, seen_b = carry
        # the loaders render the last command while the controller computes the next from the
        # same sampled state (independent, so the two run side by side)
        out = render(cp, cs.guidance, th_a, w_a, th_b, w_b, condition)
        gap = _gap_seen(ec, failing, gap0, lead_speed, i * h, dx)
        cs = guide(cp, cs, gap, v, lead_speed, h, structure.follower_stopper_variant)
        # the policy's intention holds δ as of the step's start; add what it learnt since
        target = jnp.clip(
            intended[0] + delta - state.driver.compliance_rad, 0.0, acc_p.max_angle_rad
        )
        phi_a = target + (phi_a - target) * keep
        phi_b = intended[1] + (phi_b - intended[1]) * keep
        # Compliance: the force felt beyond what the normal pedal gives at this angle and rate
        # (the guidance), while the foot is on the accelerator, moves the intention until it
        # vanishes (c = 1) or part way (c < 1): dδ/dt = −(c·ΔF/K + (1 − c)·δ)/τ_c. Off the
        # accelerator nothing guides, and δ fades with the memory time τ_m. ΔF = 0 in manual,
        # so manual drivers are unchanged.
        felt = out.accel_force_n - (elastic_force(acc_p, th_a) + acc_p.damping_nspr * w_a)
        # only the part above the driver's perceptual threshold (phantomjam.driver.perception)
        felt = felt_guidance_n(acc_p, felt, th_a, ec.stiffness_weber, ec.force_jnd)
        change = jnp.where(
            on_a,
            adapt * (per_newton * felt + (1.0 - ec.compliance) * delta),
            forget * delta,
        )
        delta = jnp.clip(delta - change, -acc_p.max_angle_rad, acc_p.max_angle_rad)
        th_a, w_a = press(acc_p, on_a, phi_a, th_a, w_a, out.accel_elastic_n,
                          out.accel_tangent_npr, out.accel_damping_nspr, accel_foot)  # fmt: skip
        th_b, w_b = press(brk_p, on_b, phi_b, th_b, w_b, out.brake_elastic_n,
                          out.brake_tangent_npr, out.brake_damping_nspr)  # fmt: skip
        s_a, s_b = th_a * per_rad[0], th_b * per_rad[1]
        ddx, v, force = _car_substep(vp, force, s_a, s_b, v, h)
        # the positions the car got (unused, and so compiled away, unless recorded)
        seen_a, seen_b = seen_a.at[i].set(s_a), seen_b.at[i].set(s_b)
        return dx + ddx, v, force, th_a, w_a, th_b, w_b, cs, phi_a, phi_b, delta, seen_a, seen_b

    v0 = state.traffic.speed_mps[0]
    angle, rate = state.rig.pedal_angle_rad, state.rig.pedal_rate_rps
    carry = (
        jnp.zeros_like(v0),
        v0,
        state.car.drive_force_n,
        angle[0],
        rate[0],
        angle[1],
        rate[1],
        state.rig.controller,
        state.driver.foot_command_rad[0],
        state.driver.foot_command_rad[1],
        state.driver.compliance_rad,
        jnp.zeros(n, v0.dtype),
        jnp.zeros(n, v0.dtype),
    )
    dx, v, force, th_a, w_a, th_b, w_b, cs, phi_a, phi_b, delta, seen_a, seen_b = jax.lax.fori_loop(
        0, n, sub, carry
    )
    # The recorded controller signals: the last command, rendered at the step's final angles
    # (so the fast loop carries no outputs).
    out = render(cp, cs.guidance, th_a, w_a, th_b, w_b, condition)
    signals = EgoSignals(
        v0, gap0, th_a / acc_p.max_angle_rad, th_b / brk_p.max_angle_rad, force,
        out.v_cmd_mps, out.accel_ideal, out.brake_ideal, out.accel_force_n, out.brake_force_n,
        out.accel_stiffness_npr, failing, feet_on,
    )  # fmt: skip
    rig = RigState(jnp.stack([th_a, th_b]), jnp.stack([w_a, w_b]), cs, taken_over)
    driver = state.driver._replace(foot_command_rad=jnp.stack([phi_a, phi_b]), compliance_rad=delta)
    return EgoLoopOut(dx, v, rig, driver, signals, seen_a, seen_b)


def ego_loop(structure: Structure, params: Params, state: State, inputs: EgoInputs) -> EgoLoopOut:
    if not structure.active_pedals:
        return direct_loop(structure, params, state, inputs)
    if structure.outside_pedals:
        return measured_loop(structure, params, state, inputs)
    return active_loop(structure, params, state, inputs)
