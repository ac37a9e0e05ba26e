"""Guidance designs beyond the seed's (docs/guidance.md): which let a human-like driver dissolve
the jam, at what cost in comfort.

    python scripts/guidance_designs.py [--participants 12] [--designs seed force100 ...]

For each design (a set of ``ego.controller`` fields, the seed's design the first) three drivers,
in the haptic condition, on the first participants of the default study:

* **relaxed follower** — the upper bound for a human-like driver: fully compliant (c = 1), a
  fully relaxed foot (K_f = b_f = 0), every guidance force felt (no threshold), the learnt
  guidance shifting the whole pedal intention; the driver's own reaction time, headway and
  braking as drawn;
* **participants** — the default population as drawn (the grounded mechanisms on);
* and, for a design that changes the PIDs, the automated condition under it (the perfect
  follower of that guidance; a design that only changes how the guidance is rendered leaves the
  automation as it is).

Beside them: the same participants in manual. Per cell the means over participants of: ego
speed SD and mean speed SD of all cars [m/s], jam lifetime [s] (the seed's: last standstill),
braking instances, and two comfort measures — the RMS guidance force on the accelerator while
pressed, F − (F0 + K·θ) [N], and the RMS jerk of the ego [m/s³] (from its speed at the 0.1 s
step) — all from 75 s (the seed's cut) to the failure at 480 s; then the minimal gap after the
failure and the collisions (the session as the study runs it). For "automated" the guidance
force is the automation's force on the pedal (no foot on it).
"""

from __future__ import annotations

import argparse
import math

import guidance_limits  # this folder's: the relaxed follower
import numpy as np

from phantomjam import simulate_batch, with_updates
from phantomjam.study.config import load_study_config
from phantomjam.study.metrics import SessionData, session_metrics
from phantomjam.study.protocol import plan

CUT_S, END_S = 75.0, 480.0
C = "ego.controller."
DESIGNS: dict[str, tuple[str, dict]] = {
    "seed": ("seed: stiffness 300/30 N/rad² (accelerator only)", {}),
    "equal": ("stiffness 300/300 N/rad²", {C + "haptic_press_npr2": 300.0}),
    "stiff10": (
        "stiffness 3000/300 N/rad²",
        {C + "haptic_release_npr2": 3000.0, C + "haptic_press_npr2": 300.0},
    ),
    "force100": (
        "force feedback 100/100 N/rad, no stiffness",
        {
            C + "haptic_release_npr2": 0.0,
            C + "haptic_press_npr2": 0.0,
            C + "haptic_force_release_npr": 100.0,
            C + "haptic_force_press_npr": 100.0,
        },
    ),  # fmt: skip
    "force300": (
        "force feedback 300/300 N/rad, no stiffness",
        {
            C + "haptic_release_npr2": 0.0,
            C + "haptic_press_npr2": 0.0,
            C + "haptic_force_release_npr": 300.0,
            C + "haptic_force_press_npr": 300.0,
        },
    ),  # fmt: skip
    "seed_force100": (
        "seed stiffness + force feedback 100/100 N/rad",
        {C + "haptic_force_release_npr": 100.0, C + "haptic_force_press_npr": 100.0},
    ),
    "brake30": ("seed + brake guidance 30 N/rad", {C + "brake_guidance_npr": 30.0}),
    "brake100": ("seed + brake guidance 100 N/rad", {C + "brake_guidance_npr": 100.0}),
    "force100_brake100": (
        "force feedback 100/100 N/rad + brake guidance 100 N/rad",
        {
            C + "haptic_release_npr2": 0.0,
            C + "haptic_press_npr2": 0.0,
            C + "haptic_force_release_npr": 100.0,
            C + "haptic_force_press_npr": 100.0,
            C + "brake_guidance_npr": 100.0,
        },
    ),  # fmt: skip
    "pid_soft": (
        "seed, accelerator PID Kp 0.3 (Ki 0.01, Kd 0.05)",
        {C + "accel_pid": (0.3, 0.01, 0.05)},
    ),
}
RELAXED = {**guidance_limits.RELAXED, "ego.human.force_jnd": 0.0}  # and no force JND
COLUMNS = {
    "ego_speed_sd_mps": "ego speed SD",
    "mean_speed_sd_mps": "mean speed SD",
    "jam_lifetime_s": "lifetime [s]",
    "braking_instances": "braking",
    "guidance_force_rms_n": "guidance force RMS [N]",
    "jerk_rms_mps3": "jerk RMS [m/s³]",
    "min_gap_after_failure_m": "min gap after failure [m]",
    "collision": "collisions",
}


def comfort(r) -> dict[str, float]:
    keep = (r.time_s >= CUT_S) & (r.time_s < END_S)
    acc = r.scenario.ego.accelerator
    s = r.ego["accel_pedal"]
    guidance = r.ego["accel_pedal_force_n"] - (
        acc.preload_n + acc.stiffness_npr * s * acc.max_angle_rad
    )
    pressed = keep & (s > 0.02)
    force = float(np.sqrt(np.mean(guidance[pressed] ** 2))) if pressed.any() else 0.0
    dt = r.scenario.time.dt_s
    jerk = np.diff(np.diff(r.ego["speed_mps"]) / dt) / dt
    return {
        "guidance_force_rms_n": force,
        "jerk_rms_mps3": float(np.sqrt(np.mean(jerk[keep[2:]] ** 2))),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=12)
    ap.add_argument("--designs", nargs="+", default=list(DESIGNS), choices=list(DESIGNS))
    args = ap.parse_args()
    cfg = load_study_config(participants=args.participants, allow_unbalanced=True)
    sessions = plan(cfg)
    by = {c: [s for s in sessions if s.condition == c] for c in ("manual", "haptic", "automated")}
    runs: list[tuple[str, str, object]] = [("manual", "manual", s.scenario) for s in by["manual"]]
    runs += [("automated", "automated", s.scenario) for s in by["automated"]]
    for d in args.designs:
        updates = DESIGNS[d][1]
        for s in by["haptic"]:
            runs.append((d, "relaxed follower", with_updates(s.scenario, **updates, **RELAXED)))
            runs.append((d, "participants", with_updates(s.scenario, **updates)))
        if any(k.endswith("_pid") for k in updates):
            for s in by["automated"]:
                runs.append((d, "automated", with_updates(s.scenario, **updates)))
    recordings = simulate_batch([sc for _, _, sc in runs])
    cells: dict[tuple[str, str], list[dict]] = {}
    for (design, driver, _), r in zip(runs, recordings, strict=True):
        m = session_metrics(SessionData.from_recording(r), CUT_S, END_S, cfg.metrics)
        cells.setdefault((design, driver), []).append({**m, **comfort(r)})

    def fmt(ms, k):
        if k == "collision":
            x = [m[k] for m in ms]
            return "—" if all(math.isnan(v) for v in x) else f"{int(np.nansum(x))}/{len(x)}"
        x = float(np.mean([m[k] for m in ms]))
        return "—" if math.isnan(x) else f"{x:.2f}" if abs(x) < 100 else f"{x:.0f}"

    head = ["design", "driver", *COLUMNS.values()]
    print(f"{args.participants} participants of the default study (population seed {cfg.seed}),"
          f" {CUT_S:g}–{END_S:g} s\n")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for key, label in (("manual", "manual (no guidance)"), ("automated", "automated (seed)")):
        ms = cells[(key, key)]
        print(f"| {label} | — | " + " | ".join(fmt(ms, k) for k in COLUMNS) + " |")
    for d in args.designs:
        for driver in ("relaxed follower", "participants", "automated"):
            if (d, driver) in cells:
                ms = cells[(d, driver)]
                print(f"| {DESIGNS[d][0]} | {driver} | "
                      + " | ".join(fmt(ms, k) for k in COLUMNS) + " |")  # fmt: skip


if __name__ == "__main__":
    main()
