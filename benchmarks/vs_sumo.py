"""Engine speed: one 480 s session, a batch of sessions, and the same ring in SUMO.

    python benchmarks/vs_sumo.py [--batch 1024] [--repeats 3]

Prints vehicle-steps per second (one vehicle advanced by one 0.1 s traffic step) and ends with
one line ``single_s=… batch_vsteps_per_s=… sumo_vsteps_per_s=… batch_ratio=…
batch_vsteps_per_core_s=… sumo_vsteps_per_core_s=… batch_ratio_per_core=…``. Compile time is
reported separately; timings are the best of ``--repeats`` warm runs. *Per core* divides by CPU
seconds (``time.process_time``: every thread of the process, so the batch's two XLA devices
count twice) instead of wall seconds: SUMO steps in one thread, the batch is sharded over every
core, and CPU time is also what stays put when other processes share the machine. The SUMO
ring (IDM, 0.1 s step, no noise, the scenario's ring and IDM parameters in every repeat) is
:mod:`sumo_ring`; phantomjam runs its default scenario (ACC traffic with noise, human-like ego
through pedals and car dynamics), i.e. more work per vehicle-step.
Not part of the test suite: timings never gate a test.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(__file__))

import phantomjam  # noqa: E402
from phantomjam import load_scenario, simulate, simulate_batch, with_updates  # noqa: E402


def best(fn, repeats: int) -> float:
    return best_wall_cpu(fn, repeats)[0]


def best_wall_cpu(fn, repeats: int) -> tuple[float, float]:
    """The best wall time and the best CPU time (this process, all threads) of ``repeats``
    calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return min(wall), min(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024, help="sessions in the batch")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-sumo", action="store_true", help="skip SUMO")
    ap.add_argument(
        "--condition",
        default="direct",
        help="ego.condition: direct (pedal positions straight to the car) or "
        "manual / haptic / automated (1 kHz pedal and controller loop)",
    )
    ap.add_argument(
        "--set", nargs="*", default=[], metavar="KEY=VALUE",
        help="more scenario overrides, e.g. time.ego_substeps=50 (a 500 Hz pedal loop)",
    )  # fmt: skip
    args = ap.parse_args()

    sc = load_scenario(overrides=[f"ego.condition='{args.condition}'", *args.set])
    n, steps = sc.ring.vehicles, sc.time.steps
    print(f"phantomjam {phantomjam.__version__}, jax {jax.__version__}, devices {jax.devices()}")
    print(
        f"scenario: {n} vehicles, {sc.time.duration_s:g} s at dt {sc.time.dt_s} s "
        f"= {steps} steps, traffic model {sc.traffic.model}, ego {sc.ego.driver}"
    )

    t = time.perf_counter()
    simulate(sc)
    compile_single = time.perf_counter() - t
    single = best(lambda: simulate(sc), args.repeats)
    single_norec = best(lambda: simulate(sc, record=False), args.repeats)
    print(
        f"single session: compile+first run {compile_single:.2f} s; warm {single:.4f} s with "
        f"recording ({n * steps / single:.3g} vsteps/s), {single_norec:.4f} s without"
    )

    batch = [with_updates(sc, seed=i) for i in range(args.batch)]
    t = time.perf_counter()
    simulate_batch(batch, record=False)
    compile_batch = time.perf_counter() - t
    batch_s, batch_cpu_s = best_wall_cpu(lambda: simulate_batch(batch, record=False), args.repeats)
    batch_rate = args.batch * n * steps / batch_s
    batch_core_rate = args.batch * n * steps / batch_cpu_s
    print(
        f"batch of {args.batch} on {len(jax.devices())} devices: compile+first run "
        f"{compile_batch:.2f} s; warm {batch_s:.3f} s = {batch_rate:.3g} vsteps/s; "
        f"{batch_cpu_s:.3f} CPU s = {batch_core_rate:.3g} vsteps per core-second"
    )

    sumo_rate = sumo_core_rate = float("nan")
    if not args.no_sumo:
        from sumo_ring import run_sumo_ring

        ring = dict(
            n_vehicles=n,
            length_m=sc.ring.length_m,
            vehicle_length_m=sc.ring.vehicle_length_m,
            duration_s=sc.time.duration_s,
            step_s=sc.time.dt_s,
            v0_mps=sc.desired_speed_mps,
            time_headway_s=sc.traffic.time_headway_s,
            accel_mps2=sc.traffic.max_accel_mps2,
            decel_mps2=sc.traffic.comfort_decel_mps2,
            min_gap_m=sc.traffic.min_gap_m,
            delta=sc.traffic.delta,
        )
        runs = [run_sumo_ring(**ring) for _ in range(args.repeats)]  # the same ring each time
        sumo_rate = max(r["vsteps_per_s"] for r in runs)
        sumo_core_rate = max(r["vsteps_per_cpu_s"] for r in runs)
        wall_s, cpu_s = min(r["wall_s"] for r in runs), min(r["cpu_s"] for r in runs)
        print(
            f"SUMO (libsumo, IDM, {sc.time.dt_s} s): {wall_s:.3f} s = {sumo_rate:.3g} "
            f"vsteps/s; {cpu_s:.3f} CPU s = {sumo_core_rate:.3g} vsteps per core-second; "
            f"single-session ratio {n * steps / single / sumo_rate:.2f}"
        )
    print(
        f"single_s={single:.4f} batch_vsteps_per_s={batch_rate:.4g} "
        f"sumo_vsteps_per_s={sumo_rate:.4g} batch_ratio={batch_rate / sumo_rate:.1f} "
        f"batch_vsteps_per_core_s={batch_core_rate:.4g} "
        f"sumo_vsteps_per_core_s={sumo_core_rate:.4g} "
        f"batch_ratio_per_core={batch_core_rate / sumo_core_rate:.1f}"
    )


if __name__ == "__main__":
    main()
