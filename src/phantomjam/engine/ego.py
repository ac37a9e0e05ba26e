"""The ego's fast loop: ``ego_substeps`` updates at h = dt/ego_substeps inside one traffic step,
the traffic held (zero-order hold) — the control-loader rate of the seed's rig (≈ 1 kHz).

This module only wires the sub-systems' pure pedal-rate steps by their named signals
(phantomjam.signals; docs/model.md, "Wiring"):

* the pedal rig (phantomjam.control.rig: both loaders and the shared controller) exposes the
  loaders' :class:`PedalAngles`, senses :class:`EgoSensors` and renders the
  :class:`FeltForce`;
* the virtual driver's foot (phantomjam.driver.foot) applies :class:`FootForces` from the
  intention of the traffic step, and its compliance (phantomjam.driver.compliance) adapts the
  intention to the felt force;
* the car (phantomjam.vehicle.car_substep) moves on the pedal positions: its
  :class:`CarMotion` (distance, speed, powertrain force).

Three forms, chosen by the structure:

* direct (``ego.condition = "direct"``): the inputs are the pedal positions; the car only;
* measured (``ego.pedal_source = "measured"`` with active pedals): the inputs are the loaders'
  angles as measured at every substep (a person on real or remote pedals); the rig's
  controller runs as in the virtual form and its guidance goes out, the car gets the measured
  positions — no foot, no simulated pedals;
* active pedals (``manual``, ``haptic``, ``automated``): the inputs are the driver's *intended*
  pedal positions. Each substep the foot presses, the rig renders, guides and moves both pedals
  under the foot, the compliance adapts and the car advances; the pedal angles are what reach
  the car.

In ``automated`` the feet are off both pedals until the driver takes over (``EgoInputs.takeover``,
from the driver's supervision, phantomjam.driver.human); from then on the automation is
overridden for the rest of the session (the seed's takeover): both pedals are the manual ones and
the driver's own intent drives them (phantomjam.control.rig.rig_mode).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from phantomjam.arrays import Array
from phantomjam.control.rig import (
    RigState,
    angles_of,
    controller_step,
    measured_angles,
    per_rad,
    positions,
    rendered,
    rig_mode,
    rig_step,
)
from phantomjam.control.shared import HAPTIC, ControllerState, guides_accelerator
from phantomjam.driver.compliance import ComplianceState, compliance_gains, compliance_step
from phantomjam.driver.foot import (
    FootState,
    accel_admittance,
    foot_gains,
    foot_intent,
    foot_step,
)
from phantomjam.engine.params import Params, Structure
from phantomjam.engine.state import DriverState, State
from phantomjam.signals import EgoInputs, EgoSensors, EgoSignals, PedalAngles
from phantomjam.vehicle import CarMotion, car_substep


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


def _car_at_start(state: State) -> CarMotion:
    v0 = state.traffic.speed_mps[0]
    return CarMotion(jnp.zeros_like(v0), v0, state.car.drive_force_n)


class _Held(NamedTuple):
    """What the traffic step holds over its substeps (zero-order hold): the sensors' inputs."""

    failing: Array  # the failure is on: the controller senses the fed gap
    gap_m: Array  # the ego's gap at the step's start
    lead_speed_mps: Array  # the leader's speed, held


def _held(params: Params, state: State) -> _Held:
    t0 = state.step.astype(params.dt_s.dtype) * params.dt_s
    return _Held(
        t0 >= params.session.failure_time_s, state.traffic.gap_m[0], state.traffic.speed_mps[-1]
    )


def _sensors(params: Params, held: _Held, elapsed_s, car: CarMotion) -> EgoSensors:
    # The gap at the fast rate: the leader moves on at its speed (its speed held over the
    # traffic step), the ego by its own integrated motion. Holding the leader's *position*
    # instead would make the gap a 10 Hz sawtooth (0.5 m a step at 5 m/s), which the
    # FollowerStopper turns into v_cmd jumps of several m/s and the PIDs' derivative into
    # brake kicks at every traffic step.
    gap = jnp.where(
        held.failing,
        params.session.fed_gap_m,
        held.gap_m + held.lead_speed_mps * elapsed_s - car.dx_m,
    )
    return EgoSensors(gap, car.speed_mps, held.lead_speed_mps)


def direct_loop(structure: Structure, params: Params, state: State, inputs: EgoInputs):
    n = structure.ego_substeps
    h = params.dt_s / n
    accel, brake = per_substep(inputs.accel_pedal, n), per_substep(inputs.brake_pedal, n)

    def pedals(i):
        if structure.outside_pedals:  # one position per substep (or one held)
            return accel[i], brake[i]
        return inputs.accel_pedal, inputs.brake_pedal  # the policy's, held over the step

    def sub(i, car: CarMotion) -> CarMotion:
        accel_i, brake_i = pedals(i)
        return car_substep(params.vehicle, car, accel_i, brake_i, h)

    start = _car_at_start(state)
    car = jax.lax.fori_loop(0, n, sub, start)
    nan = jnp.full_like(start.speed_mps, jnp.nan)
    signals = EgoSignals(
        start.speed_mps, state.traffic.gap_m[0], accel[-1], brake[-1], car.drive_force_n,
        nan, nan, nan, nan, nan, nan, jnp.zeros((), bool), jnp.ones((), bool),
    )  # fmt: skip
    return EgoLoopOut(car.dx_m, car.speed_mps, state.rig, state.driver, signals, accel, brake)


def _signals(start: CarMotion, held: _Held, accel, brake, car: CarMotion, out, feet_on):
    return EgoSignals(
        start.speed_mps, held.gap_m, accel, brake, car.drive_force_n,
        out.v_cmd_mps, out.accel_ideal, out.brake_ideal, out.accel_force_n, out.brake_force_n,
        out.accel_stiffness_npr, held.failing, feet_on,
    )  # fmt: skip


class _MeasuredCarry(NamedTuple):
    car: CarMotion
    controller: ControllerState


def measured_loop(structure: Structure, params: Params, state: State, inputs: EgoInputs):
    """Active pedals whose angles are measured outside: the rig's controller guides at every
    substep as in :func:`active_loop` (its guidance is what a real loader renders), the car
    gets the measured positions."""
    rp, vp = params.rig, params.vehicle
    n = structure.ego_substeps
    h = params.dt_s / n
    held = _held(params, state)
    mode = rig_mode(rp, state.rig.taken_over, inputs.takeover)
    accel, brake = per_substep(inputs.accel_pedal, n), per_substep(inputs.brake_pedal, n)

    def sub(i, c: _MeasuredCarry) -> _MeasuredCarry:
        sensors = _sensors(params, held, i * h, c.car)
        controller = controller_step(
            rp, c.controller, sensors, h, structure.follower_stopper_variant
        )
        return _MeasuredCarry(car_substep(vp, c.car, accel[i], brake[i], h), controller)

    start = _car_at_start(state)
    end = jax.lax.fori_loop(0, n, sub, _MeasuredCarry(start, state.rig.controller))
    # the loaders' angles now, and their rates over the last substep
    loaders = state.rig.loaders
    before = (
        angles_of(rp, accel[-2], brake[-2]) if n > 1 else (loaders.accel_rad, loaders.brake_rad)
    )
    loaders = measured_angles(rp, accel[-1], brake[-1], before, h)
    out = rendered(rp, end.controller, loaders, mode.condition)
    signals = _signals(start, held, accel[-1], brake[-1], end.car, out, mode.driver_in_control)
    rig = RigState(loaders, end.controller, mode.taken_over)
    return EgoLoopOut(end.car.dx_m, end.car.speed_mps, rig, state.driver, signals, accel, brake)


class _ActiveCarry(NamedTuple):
    car: CarMotion
    loaders: PedalAngles
    controller: ControllerState
    foot: FootState
    compliance: ComplianceState
    accel_seen: jax.Array  # the positions the car got (unused, so compiled away, unless recorded)
    brake_seen: jax.Array


def active_loop(structure: Structure, params: Params, state: State, intent: EgoInputs):
    """The virtual participant's foot on simulated loaders (see the module's doc)."""
    rp, vp = params.rig, params.vehicle
    accel_p, brake_p = rp.controller.accel_pedal, rp.controller.brake_pedal
    n = structure.ego_substeps
    h = params.dt_s / n
    held = _held(params, state)
    mode = rig_mode(rp, state.rig.taken_over, intent.takeover)
    # the policy's intention holds δ as of the step's start; the foot adds what it learnt since
    wants = foot_intent(
        accel_p, brake_p, intent, mode.driver_in_control, state.driver.compliance.adaptation_rad
    )

    # a force-task foot gives way on the guided accelerator (driver.foot.accel_admittance)
    admittance = accel_admittance(
        params.foot, (mode.condition == HAPTIC) & guides_accelerator(rp.controller)
    )

    # the sub-systems' coefficients for a substep, once per traffic step
    foot_k = foot_gains(params.foot, h)
    compliance_k = compliance_gains(params.compliance, accel_p, h)
    to_position = per_rad(rp)

    def sub(i, c: _ActiveCarry) -> _ActiveCarry:
        foot, feet = foot_step(
            params.foot, accel_p, brake_p, c.foot, wants, c.compliance.adaptation_rad, foot_k,
            admittance,
        )  # fmt: skip
        sensors = _sensors(params, held, i * h, c.car)
        loaders, controller, felt = rig_step(
            rp,
            mode.condition,
            c.loaders,
            c.controller,
            feet,
            sensors,
            h,
            structure.follower_stopper_variant,
        )
        compliance = compliance_step(
            params.compliance,
            accel_p,
            c.compliance,
            wants.on_accel,
            felt.accel_n,
            c.loaders.accel_rad,
            c.loaders.accel_rps,
            compliance_k,
        )
        accel, brake = positions(loaders, to_position)
        car = car_substep(vp, c.car, accel, brake, h)
        return _ActiveCarry(
            car,
            loaders,
            controller,
            foot,
            compliance,
            c.accel_seen.at[i].set(accel),
            c.brake_seen.at[i].set(brake),
        )

    start = _car_at_start(state)
    zeros = jnp.zeros(n, start.speed_mps.dtype)
    end = jax.lax.fori_loop(0, n, sub, _ActiveCarry(
        start, state.rig.loaders, state.rig.controller, state.driver.pressing,
        state.driver.compliance, zeros, zeros,
    ))  # fmt: skip
    # The recorded controller signals: the last command, rendered at the step's final angles
    # (so the fast loop carries no outputs).
    out = rendered(rp, end.controller, end.loaders, mode.condition)
    signals = _signals(
        start,
        held,
        end.loaders.accel_rad / accel_p.max_angle_rad,
        end.loaders.brake_rad / brake_p.max_angle_rad,
        end.car,
        out,
        mode.driver_in_control,
    )
    rig = RigState(end.loaders, end.controller, mode.taken_over)
    driver = state.driver._replace(pressing=end.foot, compliance=end.compliance)
    return EgoLoopOut(
        end.car.dx_m, end.car.speed_mps, rig, driver, signals, end.accel_seen, end.brake_seen
    )


def ego_loop(structure: Structure, params: Params, state: State, inputs: EgoInputs) -> EgoLoopOut:
    if not structure.active_pedals:
        return direct_loop(structure, params, state, inputs)
    if structure.outside_pedals:
        return measured_loop(structure, params, state, inputs)
    return active_loop(structure, params, state, inputs)
