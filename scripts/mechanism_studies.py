"""The driver mechanisms' finding-by-finding table (docs/validation.md, "The seed's findings with
the grounded mechanisms").

    python scripts/mechanism_studies.py run [--seeds 0 1 2] [--variants default none ...]
    python scripts/mechanism_studies.py table [--seeds 0 1 2]

``run`` runs ``phantomjam study --seed S`` for each population variant into
``out/mechanisms/<variant>_seed<S>`` (an existing complete folder is kept); ``table`` prints,
from those folders' findings.csv, the seed's findings beside each variant's, the metric means,
and the unsolved and collision counts.

Variants (each changes only population entries, each on the stream of the default's entry, so
the participants' other parameters are the same draws):

* ``default``: the default population (the four mechanisms, chosen before measuring);
* ``none``: all four off — the participant model before the mechanisms (compliance U(0, 1));
* ``no_threshold``, ``no_coast``, ``uniform_compliance``, ``no_force_task``: the default less
  one mechanism;
* ``force_jnd``: the default with the force JND (7 %) as the threshold instead of the stiffness
  Weber fraction;
* ``brake100``, ``brake100_none``: the seed's design plus guidance on the brake,
  ``ego.controller.brake_guidance_npr = 100`` (docs/guidance.md), with and without the
  mechanisms.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pandas as pd
from validation_table import cell  # the same cells as docs/validation.md's first table

OUT = Path("out/mechanisms")


def _entry(key: str, **fields) -> list[str]:
    return [f"population.'{key}'.{k}={v}" for k, v in fields.items()]


# an entry given here replaces the default's whole entry: keep its stream
NO_THRESHOLD = _entry("ego.human.stiffness_weber", dist='"uniform"', low=0.0, high=0.0, stream=1)
NO_COAST = _entry("ego.human.release_coasts", dist='"fixed"', value=0.0)
UNIFORM_COMPLIANCE = _entry(
    "ego.human.compliance", dist='"groups"', groups="[[0.5, 0.0, 1.0], [0.5, 0.0, 1.0]]"
)
NO_FORCE_TASK = _entry(
    "ego.human.haptic_force_task",
    dist='"groups"',
    groups="[[0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]",
    stream=2,
)
BRAKE_GUIDANCE = "scenario.ego.controller.brake_guidance_npr=100"
VARIANTS: dict[str, list[str]] = {
    "default": [],
    "none": NO_THRESHOLD + NO_COAST + UNIFORM_COMPLIANCE + NO_FORCE_TASK,
    "no_threshold": NO_THRESHOLD,
    "no_coast": NO_COAST,
    "uniform_compliance": UNIFORM_COMPLIANCE,
    "no_force_task": NO_FORCE_TASK,
    # the force JND instead of the stiffness Weber fraction as the threshold
    "force_jnd": NO_THRESHOLD + _entry("ego.human.force_jnd", dist='"fixed"', value=0.07),
    # a guidance design beyond the seed (docs/guidance.md): the brake guided too
    "brake100": [BRAKE_GUIDANCE],
    "brake100_none": [
        BRAKE_GUIDANCE,
        *NO_THRESHOLD,
        *NO_COAST,
        *UNIFORM_COMPLIANCE,
        *NO_FORCE_TASK,
    ],
}
LABELS = {
    "default": "chosen mechanisms",
    "none": "no mechanisms",
    "no_threshold": "default, no threshold",
    "no_coast": "default, no coasting",
    "uniform_compliance": "default, compliance U(0, 1)",
    "no_force_task": "default, no force task",
    "force_jnd": "default, force JND 7 % for the Weber fraction",
    "brake100": "brake guidance 100 N/rad",
    "brake100_none": "brake guidance, no mechanisms",
}


def folder(variant: str, seed: int) -> Path:
    return OUT / f"{variant}_seed{seed}"


def run(variants: list[str], seeds: list[int]) -> None:
    for v in variants:
        for s in seeds:
            out = folder(v, s)
            if (out / "findings.csv").exists():
                print(f"{out}: done, kept")
                continue
            # this interpreter's phantomjam, whether or not its scripts are on PATH
            cmd = [
                sys.executable,
                "-m",
                "phantomjam.cli",
                "study",
                "--seed",
                str(s),
                "--out",
                str(out),
                "--no-progress",
            ]
            for item in VARIANTS[v]:
                cmd += ["--set", item]
            print(" ".join(cmd), flush=True)
            subprocess.run(cmd, check=True)


def table(variants: list[str], seeds: list[int]) -> None:
    cols = [(v, s) for v in variants for s in seeds if (folder(v, s) / "findings.csv").exists()]
    tables = {c: pd.read_csv(folder(*c) / "findings.csv") for c in cols}
    head = ["finding", "seed"] + [f"{LABELS[v]}, pop. seed {s}" for v, s in cols]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    first = tables[cols[0]]
    for i, r in first.iterrows():
        if str(r.finding).startswith("Van der Laan"):
            continue
        seed = r.seed_p if r.test == "count" else f"{r.seed_statistic:.4g}, p {r.seed_p}"
        cells = [cell(tables[c].iloc[i]) for c in cols]
        print(f"| {r.finding} ({r.test}) | {seed} | " + " | ".join(cells) + " |")
    print()
    print("Agreement (of the 23 comparisons): direction / direction and significance")
    print()
    print("| variant | " + " | ".join(f"pop. seed {s}" for s in seeds) + " |")
    print("|---|" + "---|" * len(seeds))
    for v in variants:
        row = []
        for s in seeds:
            if (v, s) not in tables:
                row.append("—")
                continue
            t = tables[(v, s)]
            t = t[(t.test != "count") & t.statistic.notna()]
            row.append(
                f"{int((t.direction_agrees == True).sum())} / "  # noqa: E712
                f"{int(((t.direction_agrees == True) & (t.significance_agrees == True)).sum())}"  # noqa: E712
                f" of {len(t)}"
            )
        print(f"| {LABELS[v]} | " + " | ".join(row) + " |")
    print()
    print("Metric means per condition (manual / haptic / automated), pooled over the seeds shown")
    print()
    keys = {
        "ego_speed_sd_mps": "ego speed SD [m/s]",
        "braking_instances": "braking instances",
        "mean_speed_sd_mps": "mean speed SD, all cars [m/s]",
        "jam_lifetime_s": "jam lifetime [s]",
        "jam_solved": "jam unsolved (of all)",
        "min_gap_after_failure_m": "minimal gap after the failure [m]",
        "collision": "collisions after the failure",
    }
    print("| metric | " + " | ".join(LABELS[v] for v in variants) + " |")
    print("|---|" + "---|" * len(variants))
    metrics = {}
    for v in variants:
        frames = [
            pd.read_csv(folder(v, s) / "metrics.csv")
            for s in seeds
            if (folder(v, s) / "metrics.csv").exists()
        ]
        metrics[v] = pd.concat(frames) if frames else None
    for k, label in keys.items():
        row = []
        for v in variants:
            m = metrics[v]
            if m is None or k not in m:
                row.append("—")
                continue
            parts = []
            for c in ("manual", "haptic", "automated"):
                x = m[m.condition == c][k].dropna()
                if k == "jam_solved":
                    parts.append(f"{int((~x.astype(bool)).sum())}/{len(x)}")
                elif k == "collision":
                    parts.append("—" if c == "manual" else f"{int(x.astype(bool).sum())}/{len(x)}")
                elif len(x) == 0:
                    parts.append("—")
                else:
                    parts.append(f"{x.mean():.3g}")
            row.append(" / ".join(parts))
        print(f"| {label} | " + " | ".join(row) + " |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("what", choices=["run", "table"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--variants", nargs="+", default=["default", "none"], choices=list(VARIANTS))
    a = ap.parse_args()
    (run if a.what == "run" else table)(a.variants, a.seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
