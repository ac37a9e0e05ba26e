"""Homogeneous equilibrium and linear string stability of a car-following model on the ring.

For a model a = f(s, v, Δv) with Δv = v − v_lead, a small perturbation travels from leader to
follower with the transfer function G(λ) = (f_s − f_Δv λ) / (λ² − (f_v + f_Δv) λ + f_s);
|G(iω)| ≤ 1 for long waves (ω → 0) requires

    margin = f_v²/2 + f_v f_Δv − f_s ≥ 0

(Treiber & Kesting 2013, §15.5, derived here in their notation). A negative margin means the
homogeneous flow is string-unstable: long stop-and-go waves grow. ACC equals IIDM to first
order (tanh′(0) = 1 and the CAH is flat in Δv at Δv = 0), so its margin is IIDM's.
"""

from __future__ import annotations

import jax

from phantomjam.config import Scenario
from phantomjam.traffic.models import idm, iidm


def _model(scenario: Scenario):
    tr = scenario.traffic
    f = idm if tr.model == "idm" else iidm
    v0 = scenario.desired_speed_mps

    def accel(s, v, dv):
        return f(
            s,
            v,
            v - dv,
            v0,
            tr.time_headway_s,
            tr.max_accel_mps2,
            tr.comfort_decel_mps2,
            tr.min_gap_m,
            tr.delta,
        )

    return accel


def equilibrium(scenario: Scenario) -> tuple[float, float]:
    """(gap [m], speed [m/s]) of the evenly spaced ring in equilibrium (f(s, v, 0) = 0)."""
    r = scenario.ring
    s = r.length_m / r.vehicles - r.vehicle_length_m
    f = _model(scenario)
    lo, hi = 0.0, scenario.desired_speed_mps
    for _ in range(60):  # bisection: f decreases in v at fixed s
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if float(f(s, mid, 0.0)) > 0 else (lo, mid)
    return s, 0.5 * (lo + hi)


def string_stability_margin(scenario: Scenario) -> float:
    """f_v²/2 + f_v f_Δv − f_s at the ring's equilibrium [1/s²]; < 0: string-unstable."""
    s, v = equilibrium(scenario)
    fs, fv, fdv = (float(x) for x in jax.grad(_model(scenario), argnums=(0, 1, 2))(s, v, 0.0))
    return fv**2 / 2 + fv * fdv - fs


__all__ = ["equilibrium", "string_stability_margin"]
