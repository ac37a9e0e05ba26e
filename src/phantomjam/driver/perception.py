"""What of the haptic guidance a driver feels: perceptual thresholds on the guidance force
(docs/validation.md, "Grounded driver mechanisms").

The guidance force ΔF is what the pedal pushes beyond the normal pedal at the same angle and
rate (phantomjam.engine.ego). Two cues, each a dead zone — the part above threshold is felt, so
a guidance twice the threshold is felt as one threshold's worth:

* **stiffness** (Weber fraction W; ≈ 0.15, Bergmann Tiest & Kappers 2009, to ≈ 0.23, Tan et al.
  1995): the pedal's apparent stiffness change at the angle held, ΔF/θ, is felt beyond W·K, K
  the normal pedal's stiffness; as a force, beyond W·K·θ. For stiffness feedback
  (ΔF = K_h·(θ − θ_ideal)·θ) ΔF/θ is exactly the rendered change K_h·(θ − θ_ideal).
* **force** (JND J; ≈ 0.07, Pang, Tan & Durlach 1991): ΔF is felt beyond J·(F0 + K·θ), the
  normal pedal's force at that angle.

A threshold of 0 means the cue is not modelled (not that it is perfect). With both set, the
guidance is felt through whichever cue passes its threshold by more: the smaller threshold.
With neither set, every force is felt (the driver without thresholds).
"""

from __future__ import annotations

import jax.numpy as jnp

from phantomjam.pedal.dynamics import PedalParams, elastic_force


def above_threshold(x, threshold):
    """The part of ``x`` beyond ``threshold`` ≥ 0 in magnitude, with its sign:
    sign(x)·max(|x| − threshold, 0)."""
    return jnp.sign(x) * jnp.maximum(jnp.abs(x) - threshold, 0.0)


def threshold_force_n(p: PedalParams, angle_rad, stiffness_weber, force_jnd):
    """The guidance force below which nothing is felt at this pedal angle [N]: W·K·θ for the
    stiffness cue, J·(F0 + K·θ) for the force cue, the smaller of those set (> 0); 0 when
    neither is set."""
    by_stiffness = stiffness_weber * p.stiffness_npr * jnp.abs(angle_rad)
    by_force = force_jnd * elastic_force(p, angle_rad)
    smaller = jnp.minimum(
        jnp.where(stiffness_weber > 0.0, by_stiffness, jnp.inf),
        jnp.where(force_jnd > 0.0, by_force, jnp.inf),
    )
    return jnp.where((stiffness_weber > 0.0) | (force_jnd > 0.0), smaller, 0.0)


def felt_guidance_n(p: PedalParams, guidance_n, angle_rad, stiffness_weber, force_jnd):
    """The part of the guidance force ``guidance_n`` the driver feels at this angle [N]."""
    return above_threshold(guidance_n, threshold_force_n(p, angle_rad, stiffness_weber, force_jnd))
