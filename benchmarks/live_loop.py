"""The drive's real-time loop: tick lateness over a replay drive and the websocket round trip.

    python3 -m uv run python benchmarks/live_loop.py               # 5-minute replay drive
    python3 -m uv run python benchmarks/live_loop.py --duration 60 # shorter

Phase 1 runs ``phantomjam drive --input replay:… --only manual`` for ``--duration`` seconds of
real time with two pages' worth of websocket load: a driver-role client receiving every frame
and an experimenter client that pings 20 times a second (the round trip: ping sent → pong
received, through the server's event loop). The tick lateness (how late each tick starts
against its absolute deadline) comes from the run's manifest. Phase 2 (``--input-s``) drives
with the browser source: a client sends pedal samples at 60 Hz, as the page does, and measures
input → frame: from a sample's timestamp to the first frame computed with it (this includes
the wait for the next 10 Hz tick, on average half a tick). Beside the drive, the same clock
with nothing to do runs in a process of its own: what the machine alone costs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
from websockets.sync.client import connect


def _serve(out: Path, args: list[str]) -> tuple[subprocess.Popen, str]:
    """``phantomjam drive`` in its own process (as in a lab: the browser is another process)."""
    cmd = [sys.executable, "-m", "phantomjam.cli", "drive", "--out", str(out), "--participant",
           "1", "--port", "0", "--no-browser", "--only", "manual", *args]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for line in proc.stdout:
        if line.startswith("driver's page:"):
            url = line.split()[-1].rstrip("/")
            return proc, url.replace("http", "ws") + "/ws"
    raise RuntimeError("phantomjam drive did not start")


BARE_LOOP = """
import json, sys
from phantomjam.clock import Clock, lateness_summary
n = int(sys.argv[1])
count = [0]
def tick(late):
    count[0] += 1
    return count[0] >= n
c = Clock(0.1, tick)
c.run()
print(json.dumps(lateness_summary(c.lateness_s)))
"""


def bare_loop(ticks: int) -> subprocess.Popen:
    """The same clock with nothing to do, in a process of its own: the machine's own wake-up
    lateness (its load, its scheduler) measured at the same time as the drive's."""
    cmd = [sys.executable, "-c", BARE_LOOP, str(ticks)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)


def _percentiles(x) -> str:
    x = np.asarray(x, dtype=float)
    p50, p99 = np.percentile(x, [50, 99])
    return f"p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {x.max():.2f} ms (n = {x.size})"


def replay_phase(duration_s: float, tmp: Path) -> None:
    run = tmp / "recorded"
    run.mkdir()
    t = np.arange(int(duration_s * 10) + 1) * 0.1
    accel = 0.35 + 0.15 * np.sin(2 * np.pi * t / 20)  # a driver easing on and off
    pd.DataFrame({"time_s": t, "accel_pedal": accel, "brake_pedal": 0.0}).to_parquet(
        run / "ego.parquet"
    )
    out = tmp / "study_replay"
    proc, ws_url = _serve(out, ["--set", f"session.duration_s={duration_s}", "--input",
                                f"replay:{run}"])  # fmt: skip
    baseline = bare_loop(int(duration_s * 10))
    rtt, frames = [], [0]
    stop = threading.Event()

    def driver_page():
        with connect(ws_url + "?role=driver", max_size=None) as ws:
            while not stop.is_set():
                try:
                    if json.loads(ws.recv(timeout=1)).get("type") == "frame":
                        frames[0] += 1
                except TimeoutError:
                    continue
                except Exception:
                    return

    reader = threading.Thread(target=driver_page, daemon=True)
    reader.start()
    with connect(ws_url + "?role=experimenter", max_size=None) as ws:
        while proc.poll() is None:
            sent = time.perf_counter()
            try:
                ws.send(json.dumps({"type": "ping", "t_ms": sent * 1e3}))
                while True:
                    msg = json.loads(ws.recv(timeout=2))
                    if msg.get("type") == "pong":
                        rtt.append((time.perf_counter() - msg["t_ms"] / 1e3) * 1e3)
                        break
            except Exception:
                break
            time.sleep(0.05)
    stop.set()
    proc.wait()
    man = json.loads((out / "runs" / "sub-01_cond-manual" / "manifest.json").read_text())
    lat = man["drive"]["tick_lateness"]
    print(f"replay drive {duration_s:g} s: {lat['ticks']} ticks, tick lateness p50 "
          f"{lat['p50_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms, max {lat['max_ms']:.3f} ms, "
          f"overruns {man['drive']['overruns']}; frames received {frames[0]}")  # fmt: skip
    print(f"websocket round trip (ping → pong): {_percentiles(rtt)}")
    bare = json.loads(baseline.communicate()[0])
    print(f"the bare clock (no work, own process, same time): p50 {bare['p50_ms']:.3f} ms, p99 "
          f"{bare['p99_ms']:.3f} ms, max {bare['max_ms']:.3f} ms; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")  # fmt: skip


def input_phase(duration_s: float, tmp: Path) -> None:
    out = tmp / "study_browser"
    proc, ws_url = _serve(out, ["--set", f"session.duration_s={duration_s}"])
    latency = []
    with connect(ws_url + "?role=driver", max_size=None) as ws:
        stop = threading.Event()

        def pedal():  # the page: a sample every animation frame (60 Hz)
            while not stop.is_set():
                msg = {"type": "input", "accel": 0.3, "brake": 0.0, "t_ms": time.time() * 1e3,
                       "device": "gamepad", "id": "benchmark"}  # fmt: skip
                try:
                    ws.send(json.dumps(msg))
                except Exception:
                    return
                time.sleep(1 / 60)

        sender = threading.Thread(target=pedal, daemon=True)
        sender.start()
        step = None
        while proc.poll() is None:
            try:
                msg = json.loads(ws.recv(timeout=2))
            except TimeoutError:  # compiling the drive: nothing to send yet
                continue
            except Exception:
                break
            if msg.get("type") == "state" and msg.get("phase") == "ready" and step is None:
                step = msg["step"]
                ws.send(json.dumps({"type": "advance", "step": step}))
            if msg.get("type") == "frame" and msg.get("input_t_ms"):
                latency.append(time.time() * 1e3 - msg["input_t_ms"])
        stop.set()
    proc.wait()
    print(f"input → frame on the page (browser source, {duration_s:g} s): {_percentiles(latency)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=300.0, help="replay drive [s]")
    ap.add_argument("--input-s", type=float, default=30.0, help="browser-source drive [s]")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        replay_phase(args.duration, Path(tmp))
        if args.input_s > 0:
            input_phase(args.input_s, Path(tmp))


if __name__ == "__main__":
    main()
