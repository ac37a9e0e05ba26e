"""How close can following the guidance come to the automation? (docs/validation.md)

    python scripts/guidance_limits.py [--participants 8] [--set key=value ...]
    python scripts/guidance_limits.py --lag 0.05 0.1 0.2 0.4

Without ``--lag``: the default study's participants made fully compliant and fully relaxed
(compliance 1, foot stiffness and damping 0, no perceptual threshold, no coasting, no force
task, plus any ``--set`` overrides of their scenario),
each in manual, haptic and automated. With ``--lag``: a *perfect* follower of the guidance with
a first-order lag τ — the automated pedals made overdamped, b_a = τ·(K + K_a), so that both
pedals reach their ideal angles with time constant τ — beside the same participants in manual.
Prints per condition the means of ego speed SD, mean speed SD of all cars, jam lifetime,
braking instances (from 75 s to the failure, as in the study) and the mean distance between the
accelerator and its ideal position (0–1).
"""

from __future__ import annotations

import argparse

import numpy as np

from phantomjam import simulate_batch, with_updates
from phantomjam.config import parse_value
from phantomjam.study.config import load_study_config
from phantomjam.study.metrics import SessionData, session_metrics
from phantomjam.study.protocol import plan

RELAXED = {  # every guidance force felt, read without the grounded mechanisms
    "ego.human.compliance": 1.0,
    "ego.human.foot_stiffness_npr": 0.0,
    "ego.human.foot_damping_nspr": 0.0,
    "ego.human.stiffness_weber": 0.0,
    "ego.human.release_coasts": False,
    "ego.human.haptic_force_task": False,
}
COLUMNS = {
    "ego_speed_sd_mps": "ego speed SD",
    "mean_speed_sd_mps": "mean speed SD",
    "jam_lifetime_s": "jam lifetime",
    "braking_instances": "braking",
    "tracking": "|accel − ideal|",
}


def measure(sessions, updates, metric_params, cut_s=75.0, end_s=480.0) -> dict[str, dict]:
    runs = simulate_batch([with_updates(s.scenario, **updates) for s in sessions])
    by_condition: dict[str, list[dict]] = {}
    for s, r in zip(sessions, runs, strict=True):
        m = session_metrics(SessionData.from_recording(r), cut_s, end_s, metric_params)
        keep = (r.time_s >= cut_s) & (r.time_s < end_s)
        gap = np.abs(r.ego["accel_pedal"] - r.ego["accel_pedal_ideal"])
        m["tracking"] = float(gap[keep].mean())
        by_condition.setdefault(s.condition, []).append(m)
    return {
        condition: {k: float(np.mean([m[k] for m in ms])) for k in COLUMNS}
        for condition, ms in by_condition.items()
    }


def row(label: str, means: dict) -> str:
    return f"| {label} | " + " | ".join(f"{means[k]:.2f}" for k in COLUMNS) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=8)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--lag", nargs="*", type=float, metavar="TAU_S")
    args = ap.parse_args()
    # the participants, not their orders, matter here: any count will do
    cfg = load_study_config(participants=args.participants, allow_unbalanced=True)
    sessions = plan(cfg)
    print("| condition | " + " | ".join(COLUMNS.values()) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    if args.lag is None:
        updates = {**RELAXED, **{k: parse_value(v) for k, v in (a.split("=", 1) for a in args.set)}}
        means = measure(sessions, updates, cfg.metrics)
        for c in ("manual", "haptic", "automated"):
            print(row(c, means[c]))
        return
    manual = [s for s in sessions if s.condition == "manual"]
    print(row("manual", measure(manual, {}, cfg.metrics)["manual"]))
    auto = [s for s in sessions if s.condition == "automated"]
    pedal = auto[0].scenario.ego
    stiffness = pedal.accelerator.stiffness_npr + pedal.controller.automation_stiffness_npr
    for tau in [0.0, *args.lag]:
        updates = {"ego.controller.automation_damping_nspr": tau * stiffness} if tau else {}
        label = f"follower, lag {tau:g} s" if tau else "automated"
        print(row(label, measure(auto, updates, cfg.metrics)["automated"]), flush=True)


if __name__ == "__main__":
    main()
