"""The seed's statistics (App. D; MODEL.md §7), from SciPy and statsmodels.

* value metrics: two-sided paired t-tests for each pair of conditions (t, df, p, the mean of
  the differences a − b with its 95 % confidence interval, Cohen's d_z = mean/SD of the
  differences);
* binary metrics (jam solved, collision): McNemar's χ² with continuity correction,
  (|b − c| − 1)²/(b + c) on 1 degree of freedom, b = pairs with the event in a only, c = in b
  only; the exact binomial test as an option. With as many discordant pairs one way as the
  other (b = c, no discordant pair included) there is no evidence either way: χ² = 0, p = 1
  (R's mcnemar.test; the corrected formula would give 1/(2b));
* Holm's step-down correction over a metric's comparisons, as an option.

A comparison uses the participants with a value in both conditions (the failure metrics exist
only in haptic and automated).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
from scipy import stats as st
from statsmodels.stats.contingency_tables import mcnemar as sm_mcnemar
from statsmodels.stats.multitest import multipletests

from phantomjam.study.metrics import BINARY_METRICS, METRICS

COLUMNS = (
    "metric", "comparison", "a", "b", "test", "n", "statistic", "df", "p", "p_holm",
    "mean_a", "mean_b", "mean_diff", "ci_low", "ci_high", "cohen_dz", "count_a", "count_b",
    "discordant_a", "discordant_b",
)  # fmt: skip


def paired_t(a, b) -> dict:
    """Two-sided paired t-test of a − b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = a - b
    n = d.size
    out = {
        "test": "paired t",
        "n": n,
        "mean_a": a.mean(),
        "mean_b": b.mean(),
        "mean_diff": d.mean(),
    }
    sd = d.std(ddof=1) if n > 1 else math.nan
    if n < 2 or sd == 0 or not np.isfinite(sd):
        # identical differences: t undefined (SciPy gives NaN); report it as such
        return {**out, "statistic": math.nan, "df": n - 1, "p": math.nan, "ci_low": math.nan,
                "ci_high": math.nan, "cohen_dz": math.nan}  # fmt: skip
    res = st.ttest_rel(a, b)
    ci = res.confidence_interval(0.95)
    return {
        **out,
        "statistic": float(res.statistic),
        "df": int(res.df),
        "p": float(res.pvalue),
        "ci_low": float(ci.low),
        "ci_high": float(ci.high),
        "cohen_dz": float(d.mean() / sd),
    }


def mcnemar(b: int, c: int, exact: bool = False) -> dict:
    """McNemar's test from the discordant counts: χ² with continuity correction, or the exact
    binomial test. Seed Table 2: (b, c) = (7, 0) → χ² = 36/7 = 5.142857, p = 0.023342."""
    b, c = int(b), int(c)
    if b == c:  # no evidence either way (R's mcnemar.test: no correction, χ² = 0)
        return {"test": "McNemar exact" if exact else "McNemar χ²", "statistic": 0.0, "df": 1,
                "p": 1.0}  # fmt: skip
    res = sm_mcnemar([[0, b], [c, 0]], exact=exact, correction=True)
    if exact:
        return {"test": "McNemar exact", "statistic": float(res.statistic), "df": math.nan,
                "p": float(res.pvalue)}  # fmt: skip
    return {
        "test": "McNemar χ²",
        "statistic": float(res.statistic),
        "df": 1,
        "p": float(res.pvalue),
    }


def paired_mcnemar(a, b, exact: bool = False) -> dict:
    """McNemar's test on two paired 0/1 vectors: b counts pairs with the event in ``a`` only."""
    a, b = np.asarray(a, float) > 0.5, np.asarray(b, float) > 0.5
    only_a, only_b = int((a & ~b).sum()), int((~a & b).sum())
    return {
        **mcnemar(only_a, only_b, exact),
        "n": a.size,
        "count_a": int(a.sum()),
        "count_b": int(b.sum()),
        "mean_a": a.mean(),
        "mean_b": b.mean(),
        "mean_diff": a.mean() - b.mean(),
        "discordant_a": only_a,
        "discordant_b": only_b,
    }


def compare(
    metrics: pd.DataFrame,
    conditions,
    exact_mcnemar: bool = False,
    holm: bool = False,
    metric_names=METRICS,
) -> pd.DataFrame:
    """One row per metric, pair of conditions and test, from a table with columns participant,
    condition and the metrics (metrics.csv)."""
    rows = []
    for metric in metric_names:
        wide = metrics.pivot(index="participant", columns="condition", values=metric)
        for a, b in itertools.combinations(conditions, 2):
            if a not in wide or b not in wide:
                continue
            pair = wide[[a, b]].dropna()
            if pair.empty:
                continue
            base = {"metric": metric, "comparison": f"{a} vs {b}", "a": a, "b": b}
            if metric in BINARY_METRICS:
                rows.append({**base, **paired_mcnemar(pair[a], pair[b])})
                if exact_mcnemar:
                    rows.append({**base, **paired_mcnemar(pair[a], pair[b], exact=True)})
            else:
                rows.append({**base, **paired_t(pair[a], pair[b])})
    df = pd.DataFrame(rows).reindex(columns=list(COLUMNS))
    return holm_correct(df) if holm else df


def holm_correct(df: pd.DataFrame) -> pd.DataFrame:
    """Holm's step-down correction over each metric's comparisons (per test), in p_holm."""
    df = df.copy()
    for _, idx in df.groupby(["metric", "test"]).groups.items():
        p = df.loc[idx, "p"]
        ok = p.notna()
        if ok.any():
            df.loc[p[ok].index, "p_holm"] = multipletests(p[ok], method="holm")[1]
    return df
