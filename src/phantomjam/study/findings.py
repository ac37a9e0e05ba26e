"""The seed's published findings (package data ``seed_findings.json``, each with its section or
figure) beside this run's, and whether direction and significance agree.

Agreement, per comparison of conditions a and b:

* direction: where the seed found a difference (direction ±1), this run's mean difference
  a − b has the same sign; where it claimed none (0), this run finds none significant either;
* significance: p < α in both, or in neither.

Counts (unsolved jams, collisions per condition) are shown side by side; their comparisons are
the McNemar rows.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources

import numpy as np
import pandas as pd

LABELS = {
    "ego_speed_sd_mps": "ego speed SD",
    "braking_instances": "braking instances",
    "mean_speed_sd_mps": "mean speed SD, all cars",
    "jam_lifetime_s": "jam lifetime",
    "jam_solved": "jam solved",
    "throughput_vpm": "throughput",
    "mean_speed_mps": "mean speed",
    "min_gap_after_failure_m": "minimal gap after the failure",
    "collision": "collision after the failure",
    "vdl_usefulness": "Van der Laan usefulness",
    "vdl_satisfaction": "Van der Laan satisfaction",
}


@cache
def seed_findings() -> dict:
    """The seed's published numbers, as shipped with the package."""
    text = resources.files("phantomjam.study").joinpath("seed_findings.json").read_text("utf-8")
    return json.loads(text)


def _direction(mean_diff: float) -> int:
    return 0 if not np.isfinite(mean_diff) or mean_diff == 0 else int(np.sign(mean_diff))


def compare_with_seed(stats: pd.DataFrame, metrics: pd.DataFrame, cfg) -> pd.DataFrame:
    alpha = cfg.statistics.alpha
    seed = seed_findings()
    rows = []
    for f in seed["comparisons"]:
        mine = stats[(stats.metric == f["metric"]) & (stats.a == f["a"]) & (stats.b == f["b"])
                     & (stats.test == f["test"])]  # fmt: skip
        row = {
            "finding": f"{LABELS[f['metric']]}: {f['a']} vs {f['b']}",
            "metric": f["metric"],
            "comparison": f"{f['a']} vs {f['b']}",
            "test": f["test"],
            "seed_statistic": f["statistic"],
            "seed_p": f["p_text"],
            "seed_direction": f["direction"],
            "source": f["source"],
        }
        if mine.empty:
            rows.append({**row, "statistic": math.nan, "p": math.nan, "direction": math.nan,
                         "direction_agrees": None, "significance_agrees": None})  # fmt: skip
            continue
        m = mine.iloc[0]
        direction = _direction(m["mean_diff"])
        sig, seed_sig = bool(m["p"] < alpha), f["p"] < alpha
        if not np.isfinite(m["p"]):
            direction_agrees = None  # no test (e.g. identical differences): nothing to compare
        elif f["direction"] == 0:
            direction_agrees = not sig
        else:
            direction_agrees = direction == f["direction"]
        rows.append({
            **row,
            "statistic": m["statistic"],
            "p": m["p"],
            "direction": direction,
            "direction_agrees": direction_agrees,
            "significance_agrees": sig == seed_sig if np.isfinite(m["p"]) else None,
        })  # fmt: skip
    for c in seed["counts"]:
        col = "jam_solved" if c["metric"] == "jam_unsolved" else c["metric"]
        vals = metrics.loc[metrics.condition == c["condition"], col].dropna()
        count = int((vals < 0.5).sum() if c["metric"] == "jam_unsolved" else (vals > 0.5).sum())
        rows.append({
            "finding": f"{c['metric'].replace('_', ' ')}: {c['condition']}",
            "metric": c["metric"],
            "comparison": c["condition"],
            "test": "count",
            "seed_statistic": c["count"],
            "seed_p": f"{c['count']}/{c['of']}",
            "seed_direction": math.nan,
            "source": c["source"],
            "statistic": count,
            "p": math.nan,
            "direction": math.nan,
            "direction_agrees": None,
            "significance_agrees": None,
            "count": f"{count}/{len(vals)}",
        })  # fmt: skip
    return pd.DataFrame(rows)
