"""The pedal rig as a sub-system: two control-loaded pedals (phantomjam.pedal) and the shared
controller (phantomjam.control.shared, whose :func:`guide` and :func:`render` are its seam),
with its parameters, its state and pure steps at the pedal rate.

Each substep of a rig with a foot on it (:func:`rig_step`) the loaders render the last command
at their current angles while the controller computes the next from the same sampled state (as
a rig's loaders and controller run side by side: one substep, 1 ms, of latency); then each pedal
advances under its loader's reaction and the foot's force (:func:`loaders_step`). With the
angles measured outside (``ego.pedal_source = "measured"``) only the controller runs
(:func:`controller_step`); :func:`measured_angles` turns the measured positions into the angles
and rates the loaders render at.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from phantomjam.arrays import Array
from phantomjam.control.shared import (
    AUTOMATED,
    MANUAL,
    ControllerOutput,
    ControllerState,
    SharedControlParams,
    guide,
    render,
)
from phantomjam.pedal.dynamics import PedalParams, pedal_step
from phantomjam.signals import EgoSensors, FeltForce, FootForce, FootForces, PedalAngles


class RigParams(NamedTuple):
    """The rig's condition and its controller (with both pedals' parameters)."""

    condition: Array  # int32: 0 manual, 1 haptic, 2 automated (unused when direct)
    controller: SharedControlParams


class RigState(NamedTuple):
    """The pedal rig: two control-loaded pedals and the shared controller."""

    loaders: PedalAngles  # both pedals' angles and rates
    controller: ControllerState  # the shared controller's PID states and last command
    taken_over: Array  # bool: the driver has overridden the automation (for good)


class RigMode(NamedTuple):
    """The rig over one traffic step, after the driver's takeover input."""

    taken_over: Array  # bool: for good, from this step on
    driver_in_control: Array  # bool: the driver's feet are on the pedals
    condition: Array  # what the loaders render: after a takeover from the automation, manual


def rig_mode(p: RigParams, taken_over, takeover) -> RigMode:
    """Whether the driver has taken over (for good), has their feet on the pedals, and the
    condition the loaders render."""
    automated = p.condition == AUTOMATED
    taken_over = taken_over | (automated & takeover)
    return RigMode(
        taken_over, ~automated | taken_over, jnp.where(automated & taken_over, MANUAL, p.condition)
    )


def per_rad(p: RigParams) -> tuple[Array, Array]:
    """1/θ_max of each pedal (computed once per traffic step, for :func:`positions`)."""
    acc, brk = p.controller.accel_pedal, p.controller.brake_pedal
    return 1.0 / acc.max_angle_rad, 1.0 / brk.max_angle_rad


def positions(loaders: PedalAngles, per_rad: tuple[Array, Array]) -> tuple[Array, Array]:
    """The pedal positions θ/θ_max (0–1) the car gets, given :func:`per_rad`."""
    return loaders.accel_rad * per_rad[0], loaders.brake_rad * per_rad[1]


def rendered(p: RigParams, controller: ControllerState, loaders: PedalAngles, condition):
    """What the loaders render of the controller's last command at these angles and rates."""
    return render(p.controller, controller.guidance, *loaders, condition)


def controller_step(
    p: RigParams, controller: ControllerState, sensors: EgoSensors, h, variant: str
) -> ControllerState:
    """The controller's half of a substep h: the next command from what it senses."""
    return guide(p.controller, controller, *sensors, h, variant)


def _press(p: PedalParams, angle, rate, foot: FootForce, elastic_n, tangent_npr, damping_nspr, h):
    """One pedal over a substep: the loader's reaction plus the foot on it (the foot's
    stiffness and damping go to the pedal's implicit integrator)."""
    return pedal_step(
        p,
        angle,
        rate,
        foot.force_n,
        elastic_n + foot.stiffness_npr * angle,
        tangent_npr + foot.stiffness_npr,
        damping_nspr + foot.damping_nspr,
        h,
    )


def loaders_step(
    p: RigParams, loaders: PedalAngles, reaction: ControllerOutput, feet: FootForces, h
) -> PedalAngles:
    """Both pedals over a substep h under their loaders' reaction and the foot's force."""
    cp = p.controller
    th_a, w_a = _press(
        cp.accel_pedal,
        loaders.accel_rad,
        loaders.accel_rps,
        feet.accel,
        reaction.accel_elastic_n,
        reaction.accel_tangent_npr,
        reaction.accel_damping_nspr,
        h,
    )
    th_b, w_b = _press(
        cp.brake_pedal,
        loaders.brake_rad,
        loaders.brake_rps,
        feet.brake,
        reaction.brake_elastic_n,
        reaction.brake_tangent_npr,
        reaction.brake_damping_nspr,
        h,
    )
    return PedalAngles(th_a, w_a, th_b, w_b)


def rig_step(
    p: RigParams,
    condition,
    loaders: PedalAngles,
    controller: ControllerState,
    feet: FootForces,
    sensors: EgoSensors,
    h,
    variant: str,
) -> tuple[PedalAngles, ControllerState, FeltForce]:
    """One substep h of the rig with a foot on it: the loaders render the last command at the
    current angles (the force the foot feels) while the controller computes the next from the
    same sampled state; then both pedals advance."""
    reaction = rendered(p, controller, loaders, condition)
    controller = controller_step(p, controller, sensors, h, variant)
    loaders = loaders_step(p, loaders, reaction, feet, h)
    return loaders, controller, FeltForce(reaction.accel_force_n, reaction.brake_force_n)


def angles_of(p: RigParams, accel, brake) -> tuple[Array, Array]:
    """The loaders' angles [rad] at these pedal positions (0–1)."""
    cp = p.controller
    return accel * cp.accel_pedal.max_angle_rad, brake * cp.brake_pedal.max_angle_rad


def measured_angles(p: RigParams, accel, brake, before_rad: tuple[Array, Array], h) -> PedalAngles:
    """The loaders' angles at measured positions (0–1), and their rates over the last substep
    h from the angles a substep before."""
    accel_rad, brake_rad = angles_of(p, accel, brake)
    return PedalAngles(
        accel_rad, (accel_rad - before_rad[0]) / h, brake_rad, (brake_rad - before_rad[1]) / h
    )
