"""The pure step: ``step(structure, params, state, inputs, noise) -> (state, ego_signals)``.

One traffic step of dt = params.dt_s (Treiber's ballistic update for every car), inside which
the ego's own loop — powertrain now, pedals and controller later — runs ``ego_substeps`` times
at dt/ego_substeps with the traffic held (zero-order hold), as a control loader runs at 1 kHz
beside a slower traffic simulation. ``structure`` is static (shapes and model choices);
``params``, ``state`` and ``inputs`` are arrays, so new values never recompile. ``noise`` is the
step's standard-normal draws (one per vehicle): randomness enters as an input, so the step is
a deterministic function and a caller (the scanned session, a live loop) owns the generator.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from phantomjam import kinematics, vehicle
from phantomjam.engine.params import Params, Structure
from phantomjam.engine.state import EgoInputs, State
from phantomjam.traffic.models import accel


class EgoSignals(NamedTuple):
    """Ego signals of one step (state at its start, inputs during it), recorded at full rate."""

    speed_mps: jnp.ndarray
    gap_m: jnp.ndarray
    accel_pedal: jnp.ndarray
    brake_pedal: jnp.ndarray
    drive_force_n: jnp.ndarray


def noise_draws(key_data, steps, vehicles: int, dtype=jnp.float32):
    """Standard normals for the given step indices, shape (len(steps), vehicles): the draw of
    step k comes from fold_in(key, k), so it never depends on how steps are grouped."""
    key = jax.random.wrap_key_data(key_data)
    return jax.vmap(lambda k: jax.random.normal(jax.random.fold_in(key, k), (vehicles,), dtype))(
        steps
    )


def traffic_accel(structure: Structure, params: Params, state: State, gap, xi):
    """Model acceleration plus noise of every car (entry 0, the ego's, is overwritten later),
    and the next noise state."""
    p = params.traffic
    v = state.speed_mps
    vl = kinematics.of_leader(v)
    al = kinematics.of_leader(state.accel_mps2)
    a_model = accel(structure.traffic_model, gap, v, vl, al, p.car_following)
    # Ornstein–Uhlenbeck noise, exact update (stationary std σ, correlation time τ).
    noise = p.noise_decay * state.noise_mps2 + p.noise_innovation_mps2 * xi
    return jnp.maximum(a_model + noise, -p.max_decel), noise


def ego_loop(structure: Structure, params: Params, state: State, inputs: EgoInputs):
    """The ego's fast loop over one traffic step: returns (dx, v, mean accel, drive force)."""
    vp = params.vehicle
    h = params.dt_s / structure.ego_substeps
    accel_pedal, brake_pedal = inputs.accel_pedal, inputs.brake_pedal

    def sub(_, carry):
        dx, v, force = carry
        force = vehicle.powertrain_step(
            vp, force, vehicle.drive_force_target(vp, accel_pedal, v), h
        )
        a = vehicle.acceleration(vp, force, brake_pedal, v)
        ddx, v_new, _ = kinematics.ballistic(v, a, h)
        return dx + ddx, v_new, force

    v0 = state.speed_mps[0]
    dx, v, force = jax.lax.fori_loop(
        0, structure.ego_substeps, sub, (jnp.zeros_like(v0), v0, state.drive_force_n)
    )
    return dx, v, (v - v0) / params.dt_s, force


def step(structure: Structure, params: Params, state: State, inputs: EgoInputs, noise):
    """Advance the ring by one traffic step; ``noise`` is (N,) standard normals."""
    inputs = EgoInputs(*(jnp.clip(x, 0.0, 1.0) for x in inputs))
    gap = state.gap_m
    a_cmd, noise = traffic_accel(structure, params, state, gap, noise)
    dx, v_new, a_eff = kinematics.ballistic(state.speed_mps, a_cmd, params.dt_s)
    ego_dx, ego_v, ego_a, force = ego_loop(structure, params, state, inputs)
    dx, v_new, a_eff = dx.at[0].set(ego_dx), v_new.at[0].set(ego_v), a_eff.at[0].set(ego_a)
    pos, laps = kinematics.advance(state.position_m, state.laps, dx, params.ring_length_m)

    t_new = (state.step + 1).astype(params.dt_s.dtype) * params.dt_s
    gap_new = kinematics.gaps(pos, params.vehicle_length_m, params.ring_length_m)
    hit = gap_new < 0.0
    first_collision = jnp.where(
        jnp.isinf(state.first_collision_s) & hit.any(), t_new, state.first_collision_s
    )
    standing = (v_new < params.standstill_mps).any()
    new = State(
        step=state.step + 1,
        position_m=pos,
        laps=laps,
        speed_mps=v_new,
        gap_m=gap_new,
        accel_mps2=a_eff,
        noise_mps2=noise,
        key=state.key,
        drive_force_n=force,
        memory=state.memory,
        collided=state.collided | hit,
        first_collision_s=first_collision,
        last_standstill_s=jnp.where(standing, t_new, state.last_standstill_s),
    )
    return new, EgoSignals(
        state.speed_mps[0], gap[0], inputs.accel_pedal, inputs.brake_pedal, force
    )
