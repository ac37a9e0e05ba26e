"""Why the automated ego holds ≈ 5.3 m where the seed's held ≈ 6.5 m (Fig. 5c): the table of
docs/validation.md, "The automated gap".

    python3 -m uv run python scripts/automated_gap.py            # ≈ 3 min on 2 cores

The FollowerStopper's command equals the ego's speed only at Δx = Δx₂ = Δx⁰₂ + Δv₋²/(2·d₂) (seed
eq. 1–2; Δv₋ = min(v_l − v, 0)) below the speed limit, in both variants, so the gap it holds is
Δx⁰₂ = 5.25 m plus what the closing speed's term and the loop's lag add. Each row changes one
thing against the project's default automated session (ego.condition = "automated", the seed's
pedal controller; 260 m ring, 4.5 m cars, nobody takes over), SEEDS seeds each, and measures over
[75 s, 480 s) (the seed's cut, up to the failure): the mean bumper-to-bumper gap, its SD, the
mean of Δx₂ (the gap the law asks for at that closing speed), the mean speed, and the ego's speed
SD. The gap is bumper to bumper everywhere in phantomjam (the leader's rear to the ego's front),
as in the seed. Prints Markdown.
"""

from __future__ import annotations

import numpy as np

from phantomjam.config import load_scenario
from phantomjam.simulation import simulate_batch

SEEDS = range(4)
CUT_S, END_S = 75.0, 480.0
BASE = ["ego.condition='automated'", "time.duration_s=480", "ego.failure.kind='none'"]
VARIANTS = (
    ("default (260 m ring, 4.5 m cars, seed variant)", []),
    ("seed's ring: radius 42 m = 263.9 m", ["ring.length_m=263.89"]),
    ("cars 4.0 m", ["ring.vehicle_length_m=4.0"]),
    ("cars 5.0 m", ["ring.vehicle_length_m=5.0"]),
    ("FollowerStopper variant 'stern2018'", ["ego.follower_stopper.variant='stern2018'"]),
    ("ideal tracking: no pedals, no PID (follower_stopper, direct)",
     ["ego.condition='direct'", "ego.driver='follower_stopper'"]),
    ("powertrain lag 0.2 → 0.6 s", ["ego.vehicle.powertrain_lag_s=0.6"]),
    ("automated pedals 5× slower (b_a = 270 N·s/rad)",
     ["ego.controller.automation_damping_nspr=270"]),
    ("traffic a = 1.0 m/s² (stronger waves)", ["traffic.max_accel_mps2=1.0"]),
)  # fmt: skip


def measure(sets: list[str]) -> dict[str, float]:
    scenarios = [load_scenario(None, [*BASE, *sets], seed) for seed in SEEDS]
    recs = simulate_batch(scenarios)  # the seeds share one engine structure
    rows = []
    for rec in recs:
        fs = rec.scenario.ego.follower_stopper
        t = rec.time_s
        keep = (t >= CUT_S - 1e-6) & (t < END_S - 1e-6)
        gap, v = rec.ego["gap_m"][keep], rec.ego["speed_mps"][keep]
        lead = rec.traffic["speed_mps"][:, -1]
        vl = np.interp(t, rec.traffic_time_s, lead)[keep]
        closing = np.minimum(vl - v, 0.0)
        asked = fs.dx0_m[1] + closing**2 / (2.0 * fs.decel_mps2[1])
        all_v = rec.traffic["speed_mps"][
            (rec.traffic_time_s >= CUT_S) & (rec.traffic_time_s < END_S)
        ]
        rows.append((gap.mean(), gap.std(ddof=1), asked.mean(), all_v.mean(), v.std(ddof=1)))
    m = np.mean(rows, axis=0)
    return dict(zip(("gap", "gap_sd", "asked", "speed", "ego_sd"), m, strict=True))


def main() -> None:
    print(f"{len(SEEDS)} seeds each; over [{CUT_S:g}, {END_S:g}) s; no failure\n")
    print("| variant | mean gap [m] | gap SD [m] | mean Δx₂ asked [m] | mean speed, all cars [m/s]"
          " | ego speed SD [m/s] |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for label, sets in VARIANTS:
        r = measure(sets)
        print(f"| {label} | {r['gap']:.2f} | {r['gap_sd']:.2f} | {r['asked']:.2f} |"
              f" {r['speed']:.2f} | {r['ego_sd']:.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
