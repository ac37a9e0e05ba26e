"""Figures of one recording: the space-time diagram of the ring and the ego's signals."""

from __future__ import annotations

import functools
import io
import math
import multiprocessing
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from phantomjam import devices  # noqa: E402
from phantomjam.io import atomic_write_bytes  # noqa: E402
from phantomjam.recording import Recording  # noqa: E402


def _speed_image(rec: Recording, max_columns: int = 1200, max_rows: int = 520):
    """The ring as an image: one column per (sub-sampled) traffic sample, one row per
    position bin, each cell the speed of the vehicle whose body covers it (NaN: empty road).
    Returns (image, time of each column)."""
    t = rec.traffic_time_s
    pos, speed = rec.traffic["position_m"], rec.traffic["speed_mps"]
    every = max(1, -(-t.size // max_columns))
    t, pos, speed = t[::every], pos[::every], speed[::every]
    length = rec.scenario.ring.length_m
    rows = min(max_rows, max(1, round(length)))
    bin_m = length / rows
    image = np.full((rows, t.size), np.nan, dtype=np.float32)
    cols = np.broadcast_to(np.arange(t.size)[:, None], pos.shape)
    # a vehicle's body reaches from its front (its position) one length back
    for k in range(max(1, math.ceil(rec.scenario.ring.vehicle_length_m / bin_m))):
        r = np.floor(pos / bin_m - k).astype(np.int64) % rows
        image[r.ravel(), cols.ravel()] = speed.ravel()
    return image, t


def space_time(rec: Recording, ax=None, title: str | None = None):
    """Position on the ring against time, every vehicle's body coloured by its speed; the ego's
    front in black. A stop-and-go wave shows as red bands moving backwards."""
    if ax is None:
        _, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    speed = rec.traffic["speed_mps"]
    vmax = max(rec.scenario.ring.speed_limit_mps, float(np.nanmax(speed)) if speed.size else 1)
    length, end = rec.scenario.ring.length_m, rec.scenario.time.duration_s
    image, t = _speed_image(rec)
    cmap = plt.get_cmap("RdYlGn").with_extremes(bad="white")
    step = float(t[1] - t[0]) if t.size > 1 else rec.scenario.time.dt_s
    im = ax.imshow(image, origin="lower", aspect="auto", interpolation="nearest", cmap=cmap,
                   vmin=0, vmax=vmax, extent=(t[0] if t.size else 0, (t[-1] + step) if t.size
                                              else end, 0, length))  # fmt: skip
    ego = rec.traffic["position_m"][:, 0].astype(float)
    wrapped = np.flatnonzero(np.diff(ego) < -0.5 * length) + 1  # break the line at each lap
    ax.plot(np.insert(rec.traffic_time_s.astype(float), wrapped, np.nan),
            np.insert(ego, wrapped, np.nan), color="k", lw=0.6, label="ego (front)")  # fmt: skip
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position on the ring [m]")
    ax.set_xlim(0, end)
    ax.set_ylim(0, length)
    ax.set_title(title or "space-time diagram (colour: speed; white: empty road)")
    ax.legend(loc="upper right", fontsize=7)
    ax.figure.colorbar(im, ax=ax, label="speed [m/s]")
    return ax


def describe(rec: Recording) -> str:
    """A figure title for one recording: condition, driver, ring and seed."""
    sc = rec.scenario
    return (f"{sc.ego.condition}, driver {sc.ego.driver}, {sc.ring.vehicles} vehicles on "
            f"{sc.ring.length_m:g} m, seed {sc.seed}")  # fmt: skip


def ego_signals(rec: Recording, fig=None):
    """Ego speed, gap to its leader, and pedal input (accelerator up, brake down, seed Fig. 7),
    with the speed limit, a zero gap and the failure (if any) drawn and labelled."""
    fig = fig or plt.figure(figsize=(10, 7), constrained_layout=True)
    axs = fig.subplots(3, 1, sharex=True)
    t, e = rec.time_s, rec.ego
    limit = rec.scenario.ring.speed_limit_mps
    axs[0].plot(t, e["speed_mps"], lw=0.8, label="ego speed")
    axs[0].axhline(limit, color="grey", ls=":", lw=0.8, label=f"speed limit {limit:g} m/s")
    axs[0].set_ylabel("ego speed [m/s]")
    axs[1].plot(t, e["gap_m"], lw=0.8, label="gap")
    axs[1].axhline(0, color="r", lw=0.6, label="gap 0: collision")
    axs[1].set_ylabel("gap to leader [m]")
    gmax = np.percentile(e["gap_m"], 99) if e["gap_m"].size else 1
    axs[1].set_ylim(min(0, float(np.min(e["gap_m"]))) - 0.5, gmax * 1.2 + 1)
    axs[2].plot(t, e["accel_pedal"], lw=0.8, label="accelerator")
    axs[2].plot(t, -e["brake_pedal"], lw=0.8, label="brake (down)")
    axs[2].axhline(0, color="grey", lw=0.5)
    axs[2].set_ylim(-1.05, 1.05)
    axs[2].set_ylabel("pedal input [-]")
    axs[2].set_xlabel("time [s]")
    failure = rec.scenario.failure_time_s
    if failure is not None:
        for ax in axs:
            ax.axvline(failure, color="grey", ls="--", lw=0.8,
                       label=f"silent failure {failure:g} s")  # fmt: skip
    for ax in axs:
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"ego signals: {describe(rec)}")
    return fig


def plot_recording(rec: Recording, out_dir: str | Path) -> list[Path]:
    """Write space_time.png and ego.png into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    space_time(rec, ax, title=f"space-time diagram: {describe(rec)}")
    paths.append(save_figure(fig, out / "space_time.png"))
    paths.append(save_figure(ego_signals(rec), out / "ego.png"))
    return paths


def margins(fig, left=0.8, right=0.3, bottom=0.55, top=0.45, wspace=0.3, hspace=0.4):
    """Fixed margins in inches, the same whatever the figure's size: a layout engine
    (constrained, tight) measures every text and costs about as much as the drawing itself."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                        wspace=wspace, hspace=hspace)  # fmt: skip


def figure_png(fig, dpi: int = 130) -> bytes:
    """The figure rendered as PNG (zlib's fastest level: ≈ 15 % of a figure's time at the
    default level 6, for files ≈ 10 % larger); the figure is closed."""
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": 1})
    finally:
        plt.close(fig)
    return buf.getvalue()


_BUILDERS: list[Callable[[], object]] = []  # the figures render_pngs hands its processes


def _render(i: int, dpi: int) -> bytes:
    return figure_png(_BUILDERS[i](), dpi)


def render_pngs(builders: list[Callable[[], object]], dpi: int = 130, processes: int = 2):
    """The figure each builder makes, rendered as PNG, in ``builders``' order. Rendering is
    most of a report's time and runs on one core, so where this process may fork
    (phantomjam.devices.can_fork) the figures are made in ``processes`` forked processes: they
    share the builders' data by the fork, and only the PNG bytes come back."""
    if processes < 2 or len(builders) < 2 or not devices.can_fork():
        return [figure_png(build(), dpi) for build in builders]
    _BUILDERS[:] = builders
    context = multiprocessing.get_context("fork")
    try:
        with context.Pool(min(processes, len(builders)), devices.die_with_parent) as pool:
            return pool.map(functools.partial(_render, dpi=dpi), range(len(builders)), 1)
    finally:
        _BUILDERS.clear()


def save_figure(fig, path: Path, dpi: int = 130) -> Path:
    """Render the figure into ``path`` (written to a temporary name and renamed)."""
    atomic_write_bytes(path, figure_png(fig, dpi))
    return path
