"""Human-like ego: an IDM-family intent on perception delayed by the reaction time, put into
the pedals through the driver's internal (steady-state) model of the car.

Delay as in Treiber, Kesting & Helbing's Human Driver Model (Physica A 360, 2006): the intent
at t uses the gap, speeds and leader acceleration perceived at t − T_r. The pedal mapping is
:func:`phantomjam.vehicle.pedals_for_accel` at the current speed.

Supervision (``automated``, feet off the pedals): the driver monitors the time-to-collision
gap/(v − v_lead) and takes over when it falls below ``ego.human.takeover_ttc_s``; the hazard is
acted on ``ego.human.supervision_reaction_s`` after it appeared (out of the loop, longer than
the car-following delay). The takeover flag is raised on the observation of that long ago,
written without a division so that v = v_lead is no special case.
"""

from __future__ import annotations

import jax.numpy as jnp

from phantomjam.driver.observe import ego_observation
from phantomjam.engine.state import EgoInputs
from phantomjam.traffic.models import accel
from phantomjam.vehicle import pedals_for_accel


def human_policy(structure, params, state):
    slots = structure.delay_slots
    obs = ego_observation(params, state)
    memory = state.memory.at[state.step % slots].set(obs)
    # Before t = T_r the driver recalls the start (the memory was filled with it).
    seen = memory[(state.step - params.human.reaction_steps) % slots]
    gap, v, vl, al = seen[0], seen[1], seen[2], seen[3]
    wish = accel(structure.human_model, gap, v, vl, al, params.human.car_following)
    wish = jnp.maximum(wish, -params.vehicle.max_brake_decel_mps2)
    accel_pedal, brake_pedal = pedals_for_accel(params.vehicle, wish, state.speed_mps[0])
    watched = memory[(state.step - params.human.supervision_steps) % slots]
    closing = watched[1] - watched[2]
    ttc = params.human.takeover_ttc_s
    hazard = (ttc > 0.0) & (closing > 0.0) & (watched[0] < ttc * closing)
    return EgoInputs(accel_pedal, brake_pedal, hazard), state._replace(memory=memory)
