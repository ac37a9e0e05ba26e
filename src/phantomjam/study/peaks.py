"""Peaks of a sampled signal, as MATLAB's findpeaks and ``scipy.signal.find_peaks`` find them.

A peak is a sample, or a flat run of equal samples (its middle sample, rounded down), higher
than the samples on both sides; the signal's first and last samples are never peaks. Its
prominence is its height above the higher of its two bases: on each side, the lowest sample
between the peak and the nearest sample higher than the peak (or the signal's end).

The study needs only these two rules (braking instances: peaks above a height; the transient
cut: the first peak of −gap with a prominence), and the whole of ``scipy.signal`` costs ≈ 1.5 s
of the analysis process's start (with the scipy.stats it imports); tests/test_study_metrics.py
checks both against ``scipy.signal.find_peaks`` on random signals with plateaus.
"""

from __future__ import annotations

import numpy as np


def local_maxima(x) -> np.ndarray:
    """Indices of the peaks of ``x``, in order (a NaN is never a peak nor beside one)."""
    x = np.asarray(x, float)
    if x.size < 3:
        return np.zeros(0, dtype=np.intp)
    starts = np.concatenate([[0], np.flatnonzero(x[1:] != x[:-1]) + 1])  # runs of equal samples
    ends = np.concatenate([starts[1:] - 1, [x.size - 1]])
    level = x[starts]
    inner = np.arange(1, starts.size - 1)  # the first and last runs touch the signal's ends
    up = level[inner] > level[inner - 1]
    down = level[inner] > level[inner + 1]
    peak = inner[up & down]
    return (starts[peak] + ends[peak]) // 2


def prominence(x, peak: int) -> float:
    """The prominence of the peak at index ``peak`` of ``x`` (a NaN bounds it like a higher
    sample, as in SciPy)."""
    x = np.asarray(x, float)
    top = x[peak]
    higher_left = np.flatnonzero(~(x[:peak] <= top))
    lo = higher_left[-1] + 1 if higher_left.size else 0
    higher_right = np.flatnonzero(~(x[peak + 1 :] <= top))
    hi = peak + 1 + higher_right[0] if higher_right.size else x.size
    return float(top - max(x[lo : peak + 1].min(), x[peak:hi].min()))


def first_prominent(x, min_prominence: float) -> int | None:
    """The first peak of ``x`` whose prominence is at least ``min_prominence``; None if none."""
    for peak in local_maxima(x):
        if prominence(x, peak) >= min_prominence:
            return int(peak)
    return None
