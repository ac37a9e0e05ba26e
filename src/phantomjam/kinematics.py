"""Ring kinematics shared by every vehicle: Treiber's ballistic update and bumper gaps.

Positions are arc length of the front bumper along the ring, wrapped to [0, L), with an integer
lap counter beside them: a float32 position on a 260 m ring resolves ~15 µm for ever, while a
float32 odometer would lose millimetres after a few kilometres. Unwrapped distances are
rebuilt on the host in float64 (see :mod:`phantomjam.recording`).
"""

from __future__ import annotations

import jax.numpy as jnp


def ballistic(v, a, dt):
    """One ballistic step (Treiber & Kesting 2013, eq. 10.7 and §10.3): x += vΔt + ½aΔt²,
    v += aΔt — except that a car which would reach v = 0 inside the step stops exactly there,
    having moved −v²/(2a): no negative speed, no backward motion. Returns (dx, v_new, a_eff):
    the distance moved, the new speed and the mean acceleration over the step."""
    v_next = v + a * dt
    stops = v_next < 0.0
    a_safe = jnp.where(stops, a, 1.0)
    dx = jnp.where(stops, -(v**2) / (2.0 * a_safe), v * dt + 0.5 * a * dt**2)
    v_new = jnp.where(stops, 0.0, v_next)
    return dx, v_new, (v_new - v) / dt


def advance(pos, laps, dx, length):
    """Move wrapped positions by ``dx`` ≥ 0 (less than one lap) and count origin crossings."""
    p = pos + dx
    crossed = p >= length
    return jnp.where(crossed, p - length, p), laps + crossed.astype(laps.dtype)


def of_leader(x):
    """The leader's value for every vehicle along the last axis: vehicle i follows i − 1, the
    ego (0) follows the last car, N − 1. A roll, not a gather (much cheaper on CPU)."""
    return jnp.roll(x, 1, axis=-1)


def gaps(pos, lengths, length):
    """Bumper-to-bumper gap of every vehicle to its leader [m]: leader's rear minus own front,
    with wrap-around, in [−length_leader, L − length_leader). Negative = overlap (a collision)."""
    if pos.shape[-1] == 1:  # a lone car follows itself, one full lap ahead
        return jnp.full_like(pos, length) - lengths
    d = of_leader(pos) - pos  # in (−L, L) as both positions are in [0, L): one wrap at most
    return jnp.where(d < 0.0, d + length, d) - of_leader(lengths)
