"""What the ego's driver perceives now: own gap, own speed, leader speed and acceleration."""

from __future__ import annotations

import jax.numpy as jnp


def ego_observation(params, state):
    return jnp.stack(
        [state.gap_m[0], state.speed_mps[0], state.speed_mps[-1], state.accel_mps2[-1]]
    )
