"""Statistics (App. D) and the Van der Laan scale, against hand-computed values and the seed's
own McNemar tables."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as hs

from phantomjam.recording import RecordingError
from phantomjam.study.acceptance import ITEMS, read_answers, score
from phantomjam.study.stats import compare, holm, mcnemar, paired_mcnemar, paired_t


@pytest.mark.parametrize(
    ("b", "c", "chi2", "p"),
    [  # seed App. D Tables 2–5
        (7, 0, 5.142857, 0.023342),  # (|7 − 0| − 1)²/7 = 36/7
        (2, 0, 0.5, 0.4795),  # 1/2
        (9, 0, 7.111111, 0.007661),  # 64/9
        (5, 0, 3.2, 0.073638),  # 16/5
    ],
)
def test_mcnemar_reproduces_the_seed_tables(b, c, chi2, p):
    r = mcnemar(b, c)
    assert round(r["statistic"], 6) == pytest.approx(chi2, abs=1e-6)
    assert round(r["p"], 6) == pytest.approx(p, abs=5e-5 if p == 0.4795 else 1e-6)
    assert r["df"] == 1


def test_mcnemar_exact_and_no_discordant_pairs():
    # exact: two-sided binomial, 7 of 7 one way → 2·0.5⁷ = 0.015625
    assert mcnemar(7, 0, exact=True)["p"] == pytest.approx(0.015625)
    assert mcnemar(0, 0) == {"test": "McNemar χ²", "statistic": 0.0, "df": 1, "p": 1.0}
    # b = c: no evidence either way (the corrected formula alone would say 1/(2b) = 0.25)
    assert (mcnemar(2, 2)["statistic"], mcnemar(2, 2)["p"]) == (0.0, 1.0)


def test_paired_mcnemar_counts_discordant_pairs():
    # event in a only: participants 0, 1; in b only: participant 2
    r = paired_mcnemar([1, 1, 0, 1, 0], [0, 0, 1, 1, 0])
    assert (r["discordant_a"], r["discordant_b"], r["count_a"], r["count_b"]) == (2, 1, 3, 2)
    assert r["statistic"] == pytest.approx(0.0)  # (|2 − 1| − 1)²/3


def test_paired_t_by_hand():
    # d = a − b = [1, 2, 3, 4]: mean 2.5, SD √(5/3) = 1.29099, SE = SD/2 = 0.645497,
    # t = 2.5/0.645497 = 3.872983, df 3, d_z = 2.5/1.29099 = 1.936492,
    # CI = 2.5 ± t₀.₉₇₅,₃·SE = 2.5 ± 3.182446·0.645497 = [0.445739, 4.554261]
    r = paired_t([2, 4, 6, 8], [1, 2, 3, 4])
    assert r["statistic"] == pytest.approx(3.872983, rel=1e-6)
    assert r["df"] == 3 and r["mean_diff"] == pytest.approx(2.5)
    assert r["cohen_dz"] == pytest.approx(1.936492, rel=1e-6)
    assert (r["ci_low"], r["ci_high"]) == pytest.approx((0.445739, 4.554261), rel=1e-5)
    assert 0.03 < r["p"] < 0.031  # t distribution, 3 df: 0.0305
    flat = paired_t([1, 2, 3], [0, 1, 2])  # constant differences: t undefined
    assert math.isnan(flat["statistic"]) and flat["mean_diff"] == pytest.approx(1.0)


def _table():
    rng = np.random.default_rng(1)
    rows = []
    for p in range(1, 9):
        for cond, shift in (("manual", 1.0), ("haptic", 0.5), ("automated", 0.0)):
            fails = cond != "manual"
            collision = float(cond == "automated" and p < 4) if fails else math.nan
            rows.append({"participant": p, "condition": cond,
                         "ego_speed_sd_mps": shift + rng.normal(0, 0.2),
                         "jam_solved": float(cond != "manual" or p > 5),
                         "min_gap_after_failure_m": rng.normal(3, 1) if fails else math.nan,
                         "collision": collision})  # fmt: skip
    return pd.DataFrame(rows)


def test_compare_pairs_and_tests():
    names = ("ego_speed_sd_mps", "jam_solved", "min_gap_after_failure_m", "collision")
    s = compare(_table(), ("manual", "haptic", "automated"), metric_names=names)
    by = s.set_index(["metric", "comparison"])
    assert len(by.loc["ego_speed_sd_mps"]) == 3
    assert by.loc[("ego_speed_sd_mps", "manual vs haptic"), "mean_diff"] > 0
    assert list(by.loc["min_gap_after_failure_m"].index) == ["haptic vs automated"]
    solved = by.loc[("jam_solved", "manual vs haptic")]
    assert (solved["discordant_a"], solved["discordant_b"]) == (0, 5)  # manual unsolved 1–5
    assert by.loc[("collision", "haptic vs automated"), "count_b"] == 3
    s_holm = compare(_table(), ("manual", "haptic", "automated"), holm=True, metric_names=names)
    t = s_holm[s_holm.metric == "ego_speed_sd_mps"]
    assert (t.p_holm >= t.p - 1e-15).all() and t.p_holm.max() <= 1.0
    exact = compare(_table(), ("manual", "haptic"), exact_mcnemar=True, metric_names=names)
    assert set(exact[exact.metric == "jam_solved"].test) == {"McNemar χ²", "McNemar exact"}


def test_van_der_laan_scoring():
    # every box ticked on the right (+2): the items with the positive word on the left score
    # −2, the mirrored items 3, 6, 8 score +2. Usefulness (1, 3, 5, 7, 9) = (−2 + 2 − 2 − 2 − 2)/5
    # = −1.2; satisfaction (2, 4, 6, 8) = (−2 − 2 + 2 + 2)/4 = 0. The seed's vector also flips
    # item 8: satisfaction (−2 − 2 + 2 − 2)/4 = −1.
    answers = pd.DataFrame([{"participant": 1, "system": "haptic", **dict.fromkeys(ITEMS, 2)}])
    std = score(answers).iloc[0]
    assert (std.usefulness, std.satisfaction) == pytest.approx((-1.2, 0.0))
    seed = score(answers, "seed").iloc[0]
    assert (seed.usefulness, seed.satisfaction) == pytest.approx((-1.2, -1.0))


def test_van_der_laan_answers_are_checked(tmp_path):
    f = tmp_path / "vdl.csv"
    pd.DataFrame([{"participant": 1, "system": "haptic", **dict.fromkeys(ITEMS, 0), "item4": 3}]
                 ).to_csv(f, index=False)  # fmt: skip
    with pytest.raises(RecordingError, match=r"vdl.csv line 2: answers must be integers"):
        read_answers(f)
    with pytest.raises(RecordingError, match="is missing"):
        read_answers(tmp_path / "none.csv")


# The tests are formulas over scipy.special (phantomjam.study.stats): each against the library
# implementation it stands in for.
_SAMPLE = hs.lists(hs.floats(-100, 100, allow_nan=False), min_size=2, max_size=30)


@given(_SAMPLE, hs.integers(0, 2**32 - 1))
def test_paired_t_is_scipy_ttest_rel(a, seed):
    from scipy import stats

    a = np.array(a)
    b = a - np.random.default_rng(seed).normal(0.3, 1.0, a.size)
    got, want = paired_t(a, b), stats.ttest_rel(a, b)
    ci = want.confidence_interval(0.95)
    assert got["df"] == want.df
    for key, value in (("statistic", want.statistic), ("p", want.pvalue),
                       ("ci_low", ci.low), ("ci_high", ci.high)):  # fmt: skip
        assert got[key] == pytest.approx(float(value), rel=1e-9, abs=1e-12), key


@given(hs.integers(0, 40), hs.integers(0, 40), hs.booleans())
def test_mcnemar_is_statsmodels(b, c, exact):
    from statsmodels.stats.contingency_tables import mcnemar as sm_mcnemar

    got = mcnemar(b, c, exact)
    if b == c:  # no evidence either way (see the module's docstring), unlike statsmodels
        assert (got["statistic"], got["p"]) == (0.0, 1.0)
        return
    want = sm_mcnemar([[0, b], [c, 0]], exact=exact, correction=True)
    assert got["statistic"] == pytest.approx(float(want.statistic), rel=1e-12)
    assert got["p"] == pytest.approx(float(want.pvalue), rel=1e-9, abs=1e-15)


@given(hs.lists(hs.floats(0, 1), min_size=1, max_size=12))
def test_holm_is_statsmodels_multipletests(p):
    from statsmodels.stats.multitest import multipletests

    assert holm(p) == pytest.approx(multipletests(p, method="holm")[1], rel=1e-12)


def test_differences_equal_to_rounding_give_no_t():
    # 0.1 added to 1…5 differs from 1…5 by 0.1 up to rounding (SD ≈ 1e-16): no t of 1e15
    a = np.arange(1.0, 6.0)
    res = paired_t(a + 0.1, a)
    assert math.isnan(res["statistic"]) and res["mean_diff"] == pytest.approx(0.1)


def test_holm_by_hand():
    # sorted 0.01, 0.03, 0.04 times m = 3, 2, 1: 0.03, 0.06, 0.04; non-decreasing in that
    # order: 0.03, 0.06, 0.06, back in the given order
    assert holm([0.04, 0.01, 0.03]) == pytest.approx([0.06, 0.03, 0.06])
