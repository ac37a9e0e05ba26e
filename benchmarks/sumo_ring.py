"""The phantomjam ring road, run in SUMO through libsumo, for a speed comparison.

``benchmarks/vs_sumo.py`` compares phantomjam's engine with SUMO on the same workload. This
module is the SUMO half: the same single-lane ring as phantomjam's default scenario (21 vehicles
of 4.5 m on a 260 m circle), every vehicle driven by IDM with the same parameters, a 0.1 s step,
no noise. The network and the demand are generated on the fly in a temporary folder, so nothing
but the ``eclipse-sumo`` and ``libsumo`` wheels (the ``bench`` dependency group) is needed.

Only the stepping loop is timed; building the network and loading SUMO are not.

Run ``python benchmarks/sumo_ring.py`` to print the result for the defaults.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import libsumo

_N_EDGES = 4  # the ring is cut into this many equal edges (SUMO needs nodes to close a loop)
_ARC_POINTS = 8  # shape points per edge, so the ring looks round in sumo-gui; lengths are explicit


def _netconvert() -> str:
    """Path of the ``netconvert`` binary, preferring the one shipped with the eclipse-sumo wheel."""
    candidates = []
    try:
        import sumo  # the eclipse-sumo wheel; importing it also sets SUMO_HOME

        candidates.append(Path(sumo.SUMO_HOME) / "bin" / "netconvert")
    except ImportError:
        pass
    if "SUMO_HOME" in os.environ:
        candidates.append(Path(os.environ["SUMO_HOME"]) / "bin" / "netconvert")
    for path in candidates:
        if path.is_file():
            return str(path)
    found = shutil.which("netconvert")
    if found is None:
        raise FileNotFoundError("netconvert not found: install the eclipse-sumo wheel")
    return found


def _write_network(folder: Path, length_m: float, v0_mps: float) -> Path:
    """Write a closed circle of ``_N_EDGES`` one-lane edges and convert it to a SUMO network."""
    radius = length_m / (2.0 * math.pi)
    edge_len = length_m / _N_EDGES

    def point(angle: float) -> str:
        return f"{radius * math.cos(angle):.3f},{radius * math.sin(angle):.3f}"

    nodes = [
        f'    <node id="n{k}" x="{radius * math.cos(2 * math.pi * k / _N_EDGES):.3f}" '
        f'y="{radius * math.sin(2 * math.pi * k / _N_EDGES):.3f}" type="priority"/>'
        for k in range(_N_EDGES)
    ]
    edges = []
    for k in range(_N_EDGES):
        a0 = 2 * math.pi * k / _N_EDGES
        shape = " ".join(
            point(a0 + 2 * math.pi / _N_EDGES * j / _ARC_POINTS) for j in range(_ARC_POINTS + 1)
        )
        # The explicit length makes the lanes exactly length_m / _N_EDGES long, whatever
        # netconvert does to the geometry around the junctions.
        edges.append(
            f'    <edge id="e{k}" from="n{k}" to="n{(k + 1) % _N_EDGES}" numLanes="1" '
            f'speed="{v0_mps}" length="{edge_len}" shape="{shape}"/>'
        )
    (folder / "ring.nod.xml").write_text("<nodes>\n" + "\n".join(nodes) + "\n</nodes>\n")
    (folder / "ring.edg.xml").write_text("<edges>\n" + "\n".join(edges) + "\n</edges>\n")

    net = folder / "ring.net.xml"
    subprocess.run(
        [
            _netconvert(),
            "--node-files", str(folder / "ring.nod.xml"),
            "--edge-files", str(folder / "ring.edg.xml"),
            "--output-file", str(net),
            # No internal junction lanes: they would add length to the ring (and a curve speed
            # limit), so the ring would no longer be exactly length_m long.
            "--no-internal-links", "true",
            "--no-turnarounds", "true",
            "--geometry.remove", "false",
            "--no-warnings", "true",
        ],
        check=True,
        capture_output=True,
        text=True,
    )  # fmt: skip
    return net


def _write_routes(
    folder: Path,
    n_vehicles: int,
    length_m: float,
    vehicle_length_m: float,
    laps: int,
    *,
    v0_mps: float,
    time_headway_s: float,
    accel_mps2: float,
    decel_mps2: float,
    min_gap_m: float,
    delta: float,
) -> Path:
    """Write the IDM vehicle type, one looping route per start edge and the evenly spaced cars."""
    edge_len = length_m / _N_EDGES
    lines = [
        "<routes>",
        # speedFactor 1 and speedDev 0: SUMO would otherwise draw each car's desired speed from a
        # distribution around the speed limit; sigma 0 switches off IDM's driver imperfection.
        f'    <vType id="idm" carFollowModel="IDM" accel="{accel_mps2}" decel="{decel_mps2}" '
        f'emergencyDecel="{max(decel_mps2, 9.0)}" tau="{time_headway_s}" minGap="{min_gap_m}" '
        f'delta="{delta}" length="{vehicle_length_m}" maxSpeed="{v0_mps}" sigma="0" '
        'speedFactor="1" speedDev="0"/>',
    ]
    for k in range(_N_EDGES):
        # The ring starting at edge k; "repeat" appends it `laps` more times, so a car keeps
        # circling for the whole run without rerouting.
        edges = " ".join(f"e{(k + j) % _N_EDGES}" for j in range(_N_EDGES))
        lines.append(f'    <route id="r{k}" edges="{edges}" repeat="{laps}"/>')
    spacing = length_m / n_vehicles
    for i in range(n_vehicles):
        # Front bumper positions; the first car's rear starts at 0 so no car straddles the seam.
        pos = vehicle_length_m + i * spacing
        k = min(int(pos // edge_len), _N_EDGES - 1) % _N_EDGES
        lines.append(
            f'    <vehicle id="v{i}" type="idm" route="r{k}" depart="0" departLane="0" '
            f'departPos="{pos - k * edge_len:.6f}" departSpeed="0"/>'
        )
    lines.append("</routes>")
    routes = folder / "ring.rou.xml"
    routes.write_text("\n".join(lines) + "\n")
    return routes


def run_sumo_ring(
    n_vehicles: int = 21,
    length_m: float = 260.0,
    vehicle_length_m: float = 4.5,
    duration_s: float = 480.0,
    step_s: float = 0.1,
    *,
    v0_mps: float = 7.0,
    time_headway_s: float = 1.0,
    accel_mps2: float = 1.0,
    decel_mps2: float = 1.5,
    min_gap_m: float = 2.0,
    delta: float = 4.0,
) -> dict:
    """Run ``n_vehicles`` IDM cars on a one-lane ring of ``length_m`` in SUMO and time it.

    The cars start at rest, evenly spaced. They are inserted in one untimed step at t=0; then
    ``round(duration_s / step_s)`` calls of ``libsumo.simulationStep()`` are timed.

    Returns {"vehicle_steps": int, "wall_s": float, "vsteps_per_s": float, "cpu_s": float,
    "vsteps_per_cpu_s": float, "mean_speed_mps": float}: wall and CPU time (this process's,
    ``time.process_time``; SUMO steps in one thread, so CPU seconds are core-seconds) of the
    stepping loop; the mean speed is over all cars at the end (a sanity value).
    """
    n_steps = round(duration_s / step_s)
    if n_vehicles < 1 or n_steps < 1:
        raise ValueError("need at least one vehicle and one step")
    # SUMO refuses to insert a car closer than minGap to its leader (it then inserts only the
    # first car of each edge and silently delays the rest), so reject a ring that cannot fit.
    if length_m / n_vehicles < vehicle_length_m + min_gap_m:
        raise ValueError(
            f"{n_vehicles} cars of {vehicle_length_m} m with a {min_gap_m} m gap "
            f"do not fit on {length_m} m"
        )
    # Enough laps for a car at full speed for the whole run, plus slack.
    laps = math.ceil(v0_mps * (duration_s + step_s) / length_m) + 2

    with tempfile.TemporaryDirectory(prefix="sumo_ring_") as tmp:
        folder = Path(tmp)
        net = _write_network(folder, length_m, v0_mps)
        routes = _write_routes(
            folder,
            n_vehicles,
            length_m,
            vehicle_length_m,
            laps,
            v0_mps=v0_mps,
            time_headway_s=time_headway_s,
            accel_mps2=accel_mps2,
            decel_mps2=decel_mps2,
            min_gap_m=min_gap_m,
            delta=delta,
        )
        cmd = [
            "sumo",  # libsumo ignores the binary name; the simulation runs in this process
            "--net-file", str(net),
            "--route-files", str(routes),
            "--step-length", str(step_s),
            "--begin", "0",
            "--time-to-teleport", "-1",  # never remove stuck cars
            "--collision.action", "warn",  # keep colliding cars in the run
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--duration-log.disable", "true",
            "--xml-validation", "never",
            "--seed", "0",
        ]  # fmt: skip
        libsumo.start(cmd)
        try:
            length_sum = sum(libsumo.lane.getLength(f"e{k}_0") for k in range(_N_EDGES))
            if abs(length_sum - length_m) > 0.01 * length_m:
                raise RuntimeError(f"ring is {length_sum:.2f} m long, wanted {length_m} m")

            libsumo.simulationStep()  # inserts every car (depart=0); not timed
            present = libsumo.vehicle.getIDCount()
            if present != n_vehicles:
                raise RuntimeError(f"SUMO inserted {present} of {n_vehicles} cars")

            start, cpu_start = time.perf_counter(), time.process_time()
            for _ in range(n_steps):
                libsumo.simulationStep()
            wall_s = time.perf_counter() - start
            cpu_s = time.process_time() - cpu_start

            ids = libsumo.vehicle.getIDList()
            if len(ids) != n_vehicles:
                raise RuntimeError(f"{len(ids)} of {n_vehicles} cars left at the end")
            mean_speed = sum(libsumo.vehicle.getSpeed(v) for v in ids) / len(ids)
        finally:
            libsumo.close()

    vehicle_steps = n_vehicles * n_steps
    return {
        "vehicle_steps": vehicle_steps,
        "wall_s": wall_s,
        "vsteps_per_s": vehicle_steps / wall_s,
        "cpu_s": cpu_s,
        "vsteps_per_cpu_s": vehicle_steps / cpu_s,
        "mean_speed_mps": mean_speed,
    }


if __name__ == "__main__":
    print(run_sumo_ring())
