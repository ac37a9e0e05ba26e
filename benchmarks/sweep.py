"""Sweep throughput on Dask (sessions/s with 1 and 2 local workers) and RL environment speed
(Gymnasium env steps/s, vector env ring-steps/s).

    python -m uv run python benchmarks/sweep.py [--sessions 256] [--condition direct]
        [--workers 1 2]

Sweep: ``--sessions`` default sessions (480 s, 21 cars, human-like ego) with different seeds,
in chunks of ``--chunk`` sessions, on a fresh LocalCluster per worker count. ``total`` is the
whole ``run_sweep`` call (cluster start, imports and compilation in every worker, results,
figure); ``steady`` counts the sessions of the chunks finished after the first one over the time
between the first and the last file (the rate a long sweep runs at).

Gymnasium: ``phantomjam/Ring-v0`` with its defaults (pedal action, one 0.1 s traffic step per
``env.step``), random actions, ``--gym-steps`` calls after a warm-up, per wall second and per
CPU second of the process (the latter is what a step costs when other jobs share the machine);
the vector env: 1024 rings of the same task, ``env.step`` of all of them jitted.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def sweep_rate(sessions: int, chunk: int, workers: int, condition: str) -> dict:
    from phantomjam.sweep import load_sweep_spec, run_sweep

    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        duration = 540 if condition in ("haptic", "automated") else 480
        (d / "base.toml").write_text(
            f'[time]\nduration_s = {duration}\n[ego]\ncondition = "{condition}"\n'
        )
        (d / "spec.toml").write_text(
            f'[sweep]\nseeds = {sessions}\nchunk_sessions = {chunk}\nbase = "base.toml"\n'
        )
        spec = load_sweep_spec(d / "spec.toml")
        start = time.perf_counter()
        t0 = time.time()
        run_sweep(spec, d / "out", workers=workers, progress=False, echo=lambda *_: None)
        total = time.perf_counter() - start
        times = sorted(p.stat().st_mtime for p in (d / "out" / "results").glob("*.parquet"))
    steady = (len(times) - 1) * chunk / (times[-1] - times[0]) if len(times) > 1 else float("nan")
    return {"workers": workers, "sessions": sessions, "total_s": total,
            "sessions_per_s_total": sessions / total, "sessions_per_s_steady": steady,
            "first_chunk_s": times[0] - t0}  # fmt: skip


def gym_rate(steps: int) -> dict:
    import gymnasium as gym

    import phantomjam.envs  # noqa: F401  (registers the env)

    env = gym.make("phantomjam/Ring-v0")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(0, 1, (steps, 2)).astype(np.float32)
    for a in actions[:200]:  # warm-up: compilation
        env.step(a)
    env.reset(seed=1)
    start, cpu = time.perf_counter(), time.process_time()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu
    # CPU seconds of this process (every thread): what a step costs, whatever else runs
    return {"gym_steps_per_s": steps / wall, "gym_steps_per_cpu_s": steps / cpu}


def vector_rate(rings: int, calls: int) -> dict:
    import phantomjam as pj
    from phantomjam.envs import VectorRing

    venv = VectorRing(pj.load_scenario(), rings)
    state = venv.reset()
    a = venv.sample_actions(0)
    state = venv.step(state, a)
    state.env.obs.block_until_ready()
    start = time.perf_counter()
    for _ in range(calls):
        state = venv.step(state, a)
    state.env.obs.block_until_ready()
    wall = time.perf_counter() - start
    return {"vector_rings": rings, "vector_ring_steps_per_s": rings * calls / wall,
            "vector_vehicle_steps_per_s": rings * calls * 21 / wall}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=256)
    ap.add_argument("--chunk", type=int, default=32)
    ap.add_argument("--condition", default="direct", choices=["direct", "manual", "haptic"])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--gym-steps", type=int, default=5000)
    ap.add_argument("--no-sweep", action="store_true")
    args = ap.parse_args()
    if not args.no_sweep:
        for w in args.workers:
            r = sweep_rate(args.sessions, args.chunk, w, args.condition)
            fields = [f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()]
            print(" ".join(fields), f"condition={args.condition}", flush=True)
    g = gym_rate(args.gym_steps)
    v = vector_rate(1024, 50)
    print(" ".join(f"{k}={val:.4g}" for k, val in {**g, **v}.items()))


if __name__ == "__main__":
    main()
