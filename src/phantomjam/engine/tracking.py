"""Session tracking, outside the physics (as Brax's EpisodeWrapper keeps episode bookkeeping
out of the pipeline step): after each physics step it updates the end rule, the takeover, the
collisions and the last standstill from what the step gave out.

Each step updates ``last_standstill_s`` (any vehicle below ``metrics.standstill_mps``) and the
collision flags, so sweeps need no recordings. After the failure, the driver has regained
control at their first brake press (5 % of the travel, with a foot on the pedal); the session
ends ``ego.failure.end_after_control_s`` later. A run in a batch of longer runs stops being
tracked at its own end.
"""

from __future__ import annotations

import jax.numpy as jnp

from phantomjam.arrays import Array
from phantomjam.engine.params import Params, Structure
from phantomjam.engine.state import SessionState, TrafficState
from phantomjam.signals import EgoSignals

REGAIN_BRAKE = 0.05  # the brake press (fraction of the travel) that regains control


def track(
    structure: Structure,
    params: Params,
    session: SessionState,
    step: Array,
    traffic: TrafficState,
    ego: EgoSignals,
    taken_over: Array,
) -> SessionState:
    """The session after traffic step ``step`` (0-based) has produced ``traffic`` (the new
    state), the ego's signals ``ego`` and the rig's ``taken_over``."""
    dt = params.dt_s
    t0 = step.astype(dt.dtype) * dt
    t_new = (step + 1).astype(dt.dtype) * dt
    running = t_new <= session.end_s + 0.5 * dt
    regained: Array
    end: Array
    if structure.active_pedals:
        braking = ego.driver_in_control & (ego.brake_pedal > REGAIN_BRAKE)
        regained = jnp.where(
            jnp.isinf(session.control_regained_s) & ego.failure_active & braking & running,
            t_new,
            session.control_regained_s,
        )
        end = jnp.minimum(regained + params.session.end_after_control_s, session.end_s)
    else:  # no controller, no failure: the session runs to its duration
        regained, end = session.control_regained_s, session.end_s
    takeover = jnp.where(
        jnp.isinf(session.takeover_s) & taken_over & running, t0, session.takeover_s
    )
    hit = (traffic.gap_m < 0.0) & running
    first_collision = jnp.where(
        jnp.isinf(session.first_collision_s) & hit.any(), t_new, session.first_collision_s
    )
    standing = (traffic.speed_mps < params.session.standstill_mps).any() & running
    return SessionState(
        control_regained_s=regained,
        takeover_s=takeover,
        end_s=end,
        collided=session.collided | hit,
        first_collision_s=first_collision,
        last_standstill_s=jnp.where(standing, t_new, session.last_standstill_s),
    )
