"""The seed's metrics (App. C) on synthetic signals whose answers are known by construction."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phantomjam.recording import RecordingError
from phantomjam.study.config import MetricParams
from phantomjam.study.metrics import (
    SessionData,
    braking_instances,
    jam_lifetime_s,
    min_gap_after,
    session_metrics,
    smooth,
    speed_sd,
    study_cut_s,
    throughput_vpm,
    transient_end_s,
    wave_speed_sd_mps,
)

DT = 0.1


def test_transient_end_is_the_first_gap_minimum():
    # gap falls 50 → 30 m until t = 20 s, then rises: the first minimum is at 20 s
    t = np.arange(0, 60, DT)
    gap = np.where(t < 20, 50 - t, 30 + (t - 20))
    assert transient_end_s(t, gap) == pytest.approx(20.0)


def test_transient_end_ignores_wiggles_below_min_drop():
    # a 1 cm bump at 5 s (rounding-level) is no minimum at min_drop 5 cm; the real one at 20 s is
    t = np.arange(0, 60, DT)
    gap = np.where(t < 20, 50 - t, 30 + (t - 20)) + np.where(np.abs(t - 5.05) < 0.06, 0.01, 0)
    assert transient_end_s(t, gap, min_drop_m=0.05) == pytest.approx(20.0)
    assert math.isnan(transient_end_s(t, 50 - t))  # never stops decreasing


def test_study_cut_rounds_the_largest_up_to_5_s():
    assert study_cut_s([70.8, 42.0, math.nan]) == 75.0  # the seed's 70.8 s → 75 s
    assert study_cut_s([75.0]) == 75.0
    assert study_cut_s([math.nan]) == 0.0


def test_speed_sd_is_the_sample_sd():
    # [1, 2, 3, 4]: mean 2.5, Σ(x − x̄)² = 5, N − 1 = 3 → √(5/3)
    assert speed_sd([1, 2, 3, 4]) == pytest.approx(math.sqrt(5 / 3))


def test_smooth_is_a_centred_moving_mean():
    # window 3 over an impulse of 3: 1 on each of the three samples around it
    np.testing.assert_allclose(smooth([0, 0, 3, 0, 0], 3), [0, 1, 1, 1, 0])
    # at the ends the window shrinks: (6 + 0)/2 = 3
    np.testing.assert_allclose(smooth([6, 0, 0], 3), [3, 2, 0])


def _presses(t, centres, width=1.0, depth=0.5):
    b = np.zeros_like(t)
    for c in centres:
        b[np.abs(t - c) < width / 2] = depth
    return b


def test_braking_instances_merge_peaks_within_5_s():
    # presses at 10 and 12 s (2 s apart: one instance), 30 and 34.5 s (one), 50 s (one)
    t = np.arange(0, 60, DT)
    b = _presses(t, [10, 12, 30, 34.5, 50])
    assert braking_instances(t, b, smoothing_s=0.5, merge_s=5.0) == 3
    assert braking_instances(t, b, smoothing_s=0.5, merge_s=1.0) == 5  # none merged


def test_braking_instances_count_a_press_at_the_edge_and_skip_tiny_ones():
    t = np.arange(0, 20, DT)
    b = np.where(t > 15, 0.4, 0.0)  # pressed until the end of the window
    assert braking_instances(t, b, smoothing_s=0.0) == 1
    assert braking_instances(t, 0.01 * _presses(t, [5]), min_peak=0.02) == 0


def test_jam_lifetime():
    t = np.arange(0, 100, DT)
    v = np.full((t.size, 3), 5.0)
    v[t <= 40.0, 1] = 0.0  # vehicle 1 stands until 40 s
    assert jam_lifetime_s(t, v, end_s=100.0) == (pytest.approx(40.0), True)
    v[t >= 90.0, 2] = 0.05  # vehicle 2 stands (below 0.1 m/s) at the end: not solved
    assert jam_lifetime_s(t, v, end_s=100.0) == (100.0, False)
    # the window ends at 80 s: the late standstill is outside it
    assert jam_lifetime_s(t, v, end_s=80.0) == (pytest.approx(40.0), True)
    assert jam_lifetime_s(t, np.full((t.size, 3), 5.0), end_s=100.0) == (0.0, True)


def test_throughput_counts_origin_crossings_per_minute():
    # two cars at 10 m/s on a 100 m ring, sampled at 0, 0.1, …, 59.9 s: the car from 5 m
    # crosses the origin at 9.5, 19.5, …, 59.5 s (6 times), the one from 55 m at 4.5, …, 54.5 s
    # (6 times); 12 crossings in the 599 intervals, which span 59.9 s → 12 / (59.9/60) per min
    t = np.arange(0, 60, DT)
    pos = np.mod(np.stack([5 + 10 * t, 55 + 10 * t], axis=1), 100.0)
    assert throughput_vpm(t, pos, 100.0, end_s=60.0) == pytest.approx(12 * 60 / 59.9)
    # [0, 30 s), samples 0…29.9 s: car 1 at 9.5, 19.5, 29.5 s, car 2 at 4.5, 14.5, 24.5 s:
    # 6 crossings in 29.9 s
    assert throughput_vpm(t, pos, 100.0, end_s=30.0) == pytest.approx(6 * 60 / 29.9)


def test_throughput_divides_by_the_intervals_it_counts_over():
    # one car at 10 m/s on a 100 m ring from 55 m, sampled each second at 0…9 s: 55, 65, 75,
    # 85, 95, 5, 15, 25, 35, 45 m — one crossing (between 4 and 5 s) in 9 intervals = 9 s, so
    # 1 / (9/60) = 6.67 per minute (dividing by the 10 samples' 10 s gave 6, 10 % low)
    t = np.arange(10.0)
    pos = np.mod(55 + 10 * t, 100.0)[:, None]
    assert throughput_vpm(t, pos, 100.0, end_s=10.0) == pytest.approx(60 / 9)
    assert math.isnan(throughput_vpm(t[:1], pos[:1], 100.0, end_s=10.0))  # no interval at all


def test_min_gap_after_the_failure():
    t = np.arange(0, 60, DT)
    gap = 10 - 0.1 * t  # 10 m falling to 4.01 m
    gap[t < 30] = -1.0  # a collision before the failure does not count
    assert min_gap_after(t, gap, 30.0) == pytest.approx(10 - 0.1 * 59.9)


def _session(failure=30.0) -> SessionData:
    t = np.arange(0, 60, DT)
    speed = 5 + np.sin(t)
    gap = np.where(t < 30, 8.0, 8 - (t - 30))  # closes 1 m/s after 30 s: −21.9 m at the end
    traffic_v = np.stack([speed, np.where(t < 10, 0.0, 5.0)], axis=1)
    pos = np.mod(np.cumsum(traffic_v, axis=0) * DT, 100.0)
    return SessionData(t, speed, gap, _presses(t, [20, 40]), t, traffic_v, pos, 100.0, failure)


def test_session_metrics_windows():
    m = session_metrics(_session(), cut_s=5.0, end_s=30.0, p=MetricParams(brake_smoothing_s=0.5))
    keep = (np.arange(0, 60, DT) >= 5 - 1e-6) & (np.arange(0, 60, DT) < 30 - 1e-6)
    assert m["ego_speed_sd_mps"] == pytest.approx(speed_sd(5 + np.sin(np.arange(0, 60, DT)[keep])))
    assert m["braking_instances"] == 1  # the press at 40 s is after the window
    # vehicle 1 in [5, 30): 50 samples at 0 m/s, then 200 at 5 m/s → mean 4 m/s and sample SD
    # √((50·4² + 200·1²)/249) = √(1000/249); vehicle 0 is the ego, 5 + sin t
    ego_v = 5 + np.sin(np.arange(0, 60, DT)[keep])
    assert m["mean_speed_mps"] == pytest.approx((ego_v.mean() + 4.0) / 2)
    assert m["mean_speed_sd_mps"] == pytest.approx((speed_sd(ego_v) + math.sqrt(1000 / 249)) / 2)
    assert m["jam_lifetime_s"] == pytest.approx(9.9) and m["jam_solved"] == 1.0
    assert m["min_gap_after_failure_m"] == pytest.approx(8 - 29.9) and m["collision"] == 1.0
    none = session_metrics(_session(None), 5.0, 30.0, MetricParams())
    assert math.isnan(none["min_gap_after_failure_m"]) and math.isnan(none["collision"])


def test_wave_amplitude_is_the_speed_sd_over_the_last_minute():
    # Two cars over [0, 120 s) at 10 Hz. Car 0 stands still until 30 s, then drives 5 m/s:
    # over the last minute [60, 120) it is constant, SD 0. Car 1 alternates 4.5 and 7 m/s every
    # 0.1 s (a "solved" jam still oscillating): 600 samples, 300 of each, mean 5.75, squared
    # deviations 1.25² each, sample SD √(600·1.5625/599) = 1.25·√(600/599) = 1.251043…
    t = np.arange(0, 120, DT)
    car0 = np.where(t < 30, 0.0, 5.0)
    car1 = np.where(np.arange(t.size) % 2 == 0, 4.5, 7.0)
    v = np.stack([car0, car1], axis=1)
    expected = (0.0 + 1.25 * math.sqrt(600 / 599)) / 2
    assert wave_speed_sd_mps(t, v, end_s=120.0) == pytest.approx(expected)
    # the window closes at the end: the samples from 120 s on do not count
    t2 = np.arange(0, 150, DT)
    v2 = np.concatenate([v, np.full((300, 2), 100.0)])
    assert wave_speed_sd_mps(t2, v2, end_s=120.0) == pytest.approx(expected)
    # a window of 100 s reaches back into car 0's standstill: [20, 120) holds 100 samples at 0
    # and 900 at 5 m/s, mean 4.5, SD √((100·4.5² + 900·0.5²)/999) = √(2250/999)
    long = wave_speed_sd_mps(t, v, end_s=120.0, window_s=100.0)
    car1_sd = 1.25 * math.sqrt(1000 / 999)
    assert long == pytest.approx((math.sqrt(2250 / 999) + car1_sd) / 2)
    assert wave_speed_sd_mps(t, np.full_like(v, 6.0), end_s=120.0) == 0.0  # a settled ring


def test_from_csv_matches_the_arrays(tmp_path):
    s = _session()
    ego = {k: getattr(s, k) for k in ("time_s", "speed_mps", "gap_m", "brake_pedal")}
    pd.DataFrame(ego).to_csv(tmp_path / "ego.csv", index=False)
    n_t, n_v = s.traffic_speed_mps.shape
    pd.DataFrame({
        "time_s": np.repeat(s.traffic_time_s, n_v),
        "vehicle": np.tile(np.arange(n_v), n_t),
        "speed_mps": s.traffic_speed_mps.ravel(),
        "position_m": s.traffic_position_m.ravel(),
    }).to_csv(tmp_path / "vehicles.csv", index=False)  # fmt: skip
    c = SessionData.from_csv(tmp_path / "ego.csv", tmp_path / "vehicles.csv", 100.0, 30.0)
    p = MetricParams()
    assert session_metrics(c, 5.0, 30.0, p) == pytest.approx(session_metrics(s, 5.0, 30.0, p))
    pd.DataFrame({"time_s": [0.0]}).to_csv(tmp_path / "bad.csv", index=False)
    with pytest.raises(RecordingError, match="bad.csv lacks columns speed_mps"):
        SessionData.from_csv(tmp_path / "bad.csv", tmp_path / "vehicles.csv", 100.0)


@settings(max_examples=30, deadline=None)
@given(
    shift=st.floats(0, 50),
    scale=st.floats(0.1, 10),
)
def test_speed_sd_is_shift_invariant_and_scales(shift, scale):
    x = np.sin(np.arange(100) * 0.3)
    assert speed_sd(x * scale + shift) == pytest.approx(scale * speed_sd(x), rel=1e-6)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0, 60), min_size=1, max_size=8), st.floats(0.5, 10))
def test_merging_never_adds_instances(centres, merge):
    t = np.arange(0, 70, DT)
    b = _presses(t, centres, width=0.3)
    merged = braking_instances(t, b, smoothing_s=0.0, merge_s=merge)
    assert 1 <= merged <= braking_instances(t, b, smoothing_s=0.0, merge_s=0.0)


# Signals with plateaus and ties (small integers), where the peak rules are easiest to get
# wrong, and non-finite samples (a lab's recording may hold them)
_SAMPLES = st.one_of(st.integers(-3, 3), st.sampled_from([math.nan, math.inf, -math.inf]))
_TIED = st.lists(_SAMPLES, min_size=0, max_size=60).map(lambda v: np.array(v, float))


@given(_TIED)
def test_peaks_are_scipy_find_peaks(x):
    from scipy.signal import find_peaks

    from phantomjam.study import peaks

    assert peaks.local_maxima(x).tolist() == find_peaks(x)[0].tolist()


@given(_TIED, st.sampled_from([0.0, 0.5, 1.0, 2.0, 5.0]))
def test_the_first_prominent_peak_is_scipy_find_peaks_first(x, min_prominence):
    from scipy.signal import find_peaks

    from phantomjam.study import peaks

    want = find_peaks(x, prominence=min_prominence if min_prominence > 0 else None)[0]
    got = peaks.first_prominent(x, min_prominence)
    assert got == (int(want[0]) if want.size else None)
    for p in find_peaks(x)[0]:  # and each peak's prominence is SciPy's
        from scipy.signal import peak_prominences

        want_p = peak_prominences(x, [p])[0][0]
        got_p = peaks.prominence(x, p)
        assert got_p == want_p or (math.isnan(got_p) and math.isnan(want_p))
