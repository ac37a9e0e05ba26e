"""The study's report as a researcher reads it: numbers, units, effect sizes, the page in a real
browser, and the figures' titles and reference lines."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from playwright.sync_api import sync_playwright

from phantomjam.analysis.plots import ego_signals
from phantomjam.recording import Recording
from phantomjam.study import load_study_config, metrics, paired_t
from phantomjam.study.findings import (
    dz_interval,
    effect_sizes,
    risk_difference_interval,
    seed_findings,
)
from phantomjam.study.report import num, p_value, session_text, summary_table

CHROMIUM = "/usr/bin/chromium"  # Debian's chromium; .ci/run installs it where it is missing


def test_the_report_page_loads_whole_in_a_browser_and_fits_1024_px(small_study):
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1024, "height": 800})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(small_study.report.resolve().as_uri(), wait_until="load")
            page_state = page.evaluate(
                """() => ({
                  images: Array.from(document.images).map(i => [i.alt, i.complete,
                                                                 i.naturalWidth]),
                  scroll: document.documentElement.scrollWidth,
                  client: document.documentElement.clientWidth,
                  tables: Array.from(document.querySelectorAll('table'))
                               .map(t => t.getBoundingClientRect().right),
                })"""
            )
        finally:
            browser.close()
    assert errors == []
    images = page_state["images"]
    assert {"effects.png", "signals.png", "space_time.png", "boxplots.png"} <= {
        alt for alt, _, _ in images
    }
    assert all(done and width > 0 for _, done, width in images), images
    assert page_state["scroll"] <= page_state["client"] == 1024  # no horizontal overflow
    assert max(page_state["tables"]) <= 1024  # every table fits, the participants' included


def test_numbers_have_one_format():
    assert num(151.04, 0) == "151" and num(170.6, 0) == "171"
    assert num(1.23456, 2) == "1.23" and num(-0.001, 2) == "0.00"  # no "−0.00"
    assert num(float("nan"), 2) == "—" and num(None, 1) == "—"
    assert p_value(0.03791) == "0.0379" and p_value(4e-5) == "< 0.0001"


def test_the_metrics_table_has_units_and_the_metrics_decimals():
    table = pd.DataFrame({
        "participant": [1, 2, 3, 1, 2, 3],
        "condition": ["manual"] * 3 + ["haptic"] * 3,
        **{m: [np.nan] * 6 for m in metrics.METRICS},
    })  # fmt: skip
    table["jam_lifetime_s"] = [100.0, 200.0, 480.0, 0.0, 0.0, 30.0]
    table["jam_solved"] = [1.0, 1.0, 0.0, 1.0, 1.0, 1.0]
    rows = {r[0]: r for r in summary_table(table, ["manual", "haptic"])}
    # manual: mean 260, SD = √((160² + 60² + 220²)/2) = √38800 = 196.98
    assert rows["jam lifetime"] == ["jam lifetime", "s", "260 ± 197", "10 ± 17"]
    assert rows["jam solved"] == ["jam solved", "sessions", "2/3", "3/3"]
    assert rows["ego speed SD"][1] == "m/s" and rows["ego speed SD"][2] == "—"


def test_dz_is_t_over_root_n_with_the_noncentral_t_interval():
    # the study's d_z (mean/SD of the differences) is t/√n
    rng = np.random.default_rng(3)
    a, b = rng.normal(1.0, 1.0, 24), rng.normal(0.5, 1.0, 24)
    res = paired_t(a, b)
    d, lo, hi = dz_interval(res["statistic"], 24)
    assert d == pytest.approx(res["cohen_dz"], rel=1e-12) and lo < d < hi
    # for many pairs the exact interval approaches d ± 1.96·√(1/n + d²/2n): n = 400, t = 4
    # gives d = 0.2 and ±1.96·√(1/400 + 0.04/800) = ±0.0990 (exact: skewed by < 0.003)
    d, lo, hi = dz_interval(4.0, 400)
    assert d == 0.2 and lo == pytest.approx(0.2 - 0.0990, abs=3e-3)
    assert hi == pytest.approx(0.2 + 0.0990, abs=3e-3)
    # a t of 0 is no effect, symmetric; a negative t mirrors a positive one
    assert dz_interval(0.0, 24)[1] == pytest.approx(-dz_interval(0.0, 24)[2])
    d, lo, hi = dz_interval(2.2, 24)
    assert dz_interval(-2.2, 24) == pytest.approx((-d, -hi, -lo))
    assert all(math.isnan(x) for x in dz_interval(float("nan"), 24))
    # two pairs (df = 1): SciPy's noncentral t gives NaN far in its tail (t = −3.62, λ ≈ 8.4),
    # where dz_interval takes its limit; the interval still comes out, the mirror image of
    # t = +3.62's
    d, lo, hi = dz_interval(3.620140526183386, 2)
    assert dz_interval(-3.620140526183386, 2) == pytest.approx((-d, -hi, -lo))


@pytest.mark.parametrize(("t", "n"), [(2.2, 24), (-7.09, 24), (3.62, 2), (40.0, 6), (999.0, 3)])
def test_the_dz_interval_bounds_are_the_noncentral_t_quantiles(t, n):
    from scipy.stats import nct

    # at the bounds' noncentralities λ = d·√n the observed t is the 97.5 % and 2.5 % quantile
    d, lo, hi = dz_interval(t, n)
    root = math.sqrt(n)
    assert nct.cdf(t, n - 1, lo * root) == pytest.approx(0.975, abs=1e-9)
    assert nct.cdf(t, n - 1, hi * root) == pytest.approx(0.025, abs=1e-9)
    assert lo < d < hi


def test_no_dz_interval_for_a_t_beyond_any_study():
    # |t| > 1000 (numerically identical differences give 1e16): d_z alone, no interval
    d, lo, hi = dz_interval(1e6, 7)
    assert d == pytest.approx(1e6 / math.sqrt(7)) and math.isnan(lo) and math.isnan(hi)


def test_risk_difference_uses_the_agresti_min_interval():
    # seed Table 2: jam solved, manual vs haptic, 0 pairs solved in manual only, 7 in haptic
    # only, 24 pairs: p_a − p_b = −7/24; with ½ added to each cell (n + 2 = 26):
    # 0.5/26 − 7.5/26 = −0.26923, var = (8/26 − 0.26923²)/26 = 0.0090466, ±1.96·0.095114
    d, lo, hi = risk_difference_interval(0, 7, 24)
    assert d == pytest.approx(-7 / 24)
    assert lo == pytest.approx(-0.26923 - 0.18642, abs=1e-4)
    assert hi == pytest.approx(-0.26923 + 0.18642, abs=1e-4)
    # no discordant pair: no difference, and a CI that is not a point
    d, lo, hi = risk_difference_interval(0, 0, 24)
    assert d == 0 and lo < 0 < hi


def test_effect_sizes_cover_every_seed_comparison(small_study):
    e = effect_sizes(small_study.stats)
    assert len(e) == len(seed_findings()["comparisons"])
    t = next(c for c in seed_findings()["comparisons"] if c["test"] == "paired t")
    assert e.iloc[0]["seed"] == pytest.approx(t["statistic"] / math.sqrt(24))
    assert set(e.effect) == {"d_z", "risk difference"}
    # no Van der Laan answers in this study: its rows hold the seed's effect only
    vdl = e[e.finding.str.startswith("Van der Laan")]
    assert vdl.this_run.isna().all() and vdl.seed.notna().all()


def test_the_header_states_session_and_failure_times():
    text = session_text(load_study_config(), cut_s=75.0)
    assert "A manual session lasts 480 s." in text
    assert "fails silently at 480 s" in text and "10 s after the driver regained control" in text
    assert "at 540 s at the latest" in text and "[75 s, 480 s)" in text


def test_every_metric_is_declared_once_in_the_registry(small_study):
    assert [m for m in small_study.metrics.columns if m in metrics.BY_NAME] == list(metrics.METRICS)
    assert set(small_study.stats.metric) <= set(metrics.BY_NAME)
    assert set(metrics.BINARY_METRICS) == {"jam_solved", "collision"}
    for m in metrics.REGISTRY:
        failing = m.conditions is not None
        assert failing == (m.name in ("min_gap_after_failure_m", "collision") or not m.per_session)


def test_the_ego_figure_has_a_title_and_labelled_reference_lines(small_study):
    rec = Recording.read(small_study.directory / "runs" / "sub-01_cond-haptic")
    fig = ego_signals(rec)
    title = fig._suptitle.get_text()
    assert "haptic" in title and f"seed {rec.scenario.seed}" in title
    labels = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts}
    assert {"speed limit 7 m/s", "gap 0: collision", "silent failure 40 s"} <= labels
    plt.close(fig)
