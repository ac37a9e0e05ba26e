"""The traffic on the ring as a sub-system: its parameters, its state and the cars' model
acceleration with noise (the engine advances every car, the ego by its own loop)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from phantomjam import kinematics
from phantomjam.arrays import Array
from phantomjam.traffic.models import CarFollowing, accel


class TrafficParams(NamedTuple):
    """The traffic cars, one entry per vehicle (the ego's entry is unused)."""

    car_following: CarFollowing
    max_decel_mps2: Array
    # Ornstein–Uhlenbeck acceleration noise, exact over one step dt (Gillespie 1996):
    # n ← decay·n + innovation·ξ, decay = exp(−dt/τ), innovation = σ·√(1 − decay²).
    noise_decay: Array
    noise_innovation_mps2: Array


class TrafficState(NamedTuple):
    """Every car on the ring (vehicle 0 is the ego)."""

    position_m: Array  # (N,) front bumper, wrapped to [0, L)
    laps: Array  # (N,) int32, origin crossings since t = 0
    speed_mps: Array  # (N,)
    gap_m: Array  # (N,) bumper gap to the leader, kept in step with position_m
    accel_mps2: Array  # (N,) mean acceleration over the last step
    noise_mps2: Array  # (N,) Ornstein–Uhlenbeck acceleration noise of the traffic cars


def traffic_accel(model: str, p: TrafficParams, traffic: TrafficState, xi):
    """Model acceleration plus noise of every car (entry 0, the ego's, is overwritten later),
    and the next noise state."""
    v = traffic.speed_mps
    vl = kinematics.of_leader(v)
    al = kinematics.of_leader(traffic.accel_mps2)
    a_model = accel(model, traffic.gap_m, v, vl, al, p.car_following)
    # Ornstein–Uhlenbeck noise, exact update (stationary std σ, correlation time τ).
    noise = p.noise_decay * traffic.noise_mps2 + p.noise_innovation_mps2 * xi
    return jnp.maximum(a_model + noise, -p.max_decel_mps2), noise
