"""Command line: ``phantomjam simulate`` and ``phantomjam plot``.

Exit codes: 0 success, 2 bad input (a config field, a file), with a message that names it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from phantomjam.config import ConfigError, load_scenario
from phantomjam.recording import Recording, RecordingError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="phantomjam: haptic shared control against phantom traffic jams on a ring road.",
)

ConfigOpt = Annotated[Path | None, typer.Option("--config", help="TOML config file.")]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a field: KEY=VALUE, e.g. ring.length_m=230 (repeat)."),
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Seed of every random draw.")]


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=2)


@app.command()
def simulate(
    config: ConfigOpt = None,
    set_: SetOpt = None,
    seed: SeedOpt = None,
    out: Annotated[Path, typer.Option("--out", help="Recording folder.")] = Path("out/simulate"),
    plot: Annotated[bool, typer.Option(help="Also write the figures.")] = True,
) -> None:
    """Run one session on the ring and record it (vehicles.parquet, ego.parquet, manifest)."""
    try:
        scenario = load_scenario(config, set_ or [], seed)
    except ConfigError as e:
        raise _fail(str(e)) from None
    from phantomjam.simulation import simulate as run

    start = time.perf_counter()
    rec = run(scenario)
    wall = time.perf_counter() - start
    rec.write(out)
    s = rec.summary
    typer.echo(
        f"simulated {scenario.time.duration_s:g} s, {scenario.ring.vehicles} vehicles on "
        f"{scenario.ring.length_m:g} m, ego driver {scenario.ego.driver!r}, seed "
        f"{scenario.seed} in {wall:.2f} s (incl. compilation)"
    )
    jam = "solved" if s.jam_solved else "not solved"
    typer.echo(
        f"jam lifetime {s.jam_lifetime_s:.1f} s ({jam}); "
        f"collision: {'yes, first at %.1f s' % s.first_collision_s if s.collision else 'no'}"
    )
    typer.echo(f"recording: {out}")
    if plot:
        _plot(rec, out / "figures")


@app.command()
def plot(directory: Annotated[Path, typer.Argument(help="A recording folder.")]) -> None:
    """Write the space-time diagram and the ego's signals of a recording as PNGs."""
    try:
        rec = Recording.read(directory)
    except RecordingError as e:
        raise _fail(str(e)) from None
    _plot(rec, directory / "figures")


def _plot(rec: Recording, out: Path) -> None:
    from phantomjam.analysis.plots import plot_recording

    for p in plot_recording(rec, out):
        typer.echo(f"figure: {p}")


if __name__ == "__main__":
    app()
