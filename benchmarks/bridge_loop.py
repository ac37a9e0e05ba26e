"""The UDP pedal bridge's timing on loopback (docs/performance.md § The pedal bridge).

Runs ``phantomjam pedal-sim`` in its own process and the host's UdpPedalSource (armed, a
constant haptic guidance) in this one, for each loop setting in turn, and reports:

* the host loop's period (p50/p99/max) and how late it woke after each deadline;
* the round trip: a command sent → the first state acknowledging it processed by the host
  (both 1 kHz loops included: up to a period of waiting at each end);
* the bare loopback round trip of a 52-byte datagram to an echo thread (the network floor);
* overruns (deadlines skipped by a loop more than a period late) and the longest gap between
  valid states;
* the watchdog: the software pedal frozen (SIGSTOP) mid-drive, how long after the last valid
  state the host trips (``--watchdog-trials`` times, then SIGCONT and re-arm).

    python3 -m uv run python benchmarks/bridge_loop.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np

from phantomjam.bridge import protocol as pp
from phantomjam.bridge.udp import BridgeConfig, Guidance, UdpPedalSource
from phantomjam.config import Scenario, with_updates

SETTINGS = (  # (label, spin_s, realtime priority)
    ("sleep + 0.5 ms spin, SCHED_FIFO", 0.0005, 10),
    ("sleep only, SCHED_FIFO", 0.0, 10),
    ("sleep + 0.5 ms spin, normal priority", 0.0005, 0),
    ("sleep only, normal priority", 0.0, 0),
)


def _ms(x: np.ndarray) -> dict:
    return {
        "p50": round(float(np.percentile(x, 50)) * 1e3, 3),
        "p99": round(float(np.percentile(x, 99)) * 1e3, 3),
        "max": round(float(x.max()) * 1e3, 3),
    }


def echo_round_trip(n: int = 2000) -> dict:
    """A command-sized datagram to an echo thread and back, once a millisecond."""
    echo = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    echo.bind(("127.0.0.1", 0))
    echo.settimeout(1.0)

    def serve():
        for _ in range(n):
            data, addr = echo.recvfrom(2048)
            echo.sendto(data, addr)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.settimeout(1.0)
    data = pp.encode(pp.Command(0, 1, 0, True, 100, 10, 0, 3, 100, 5e4))
    rtt = []
    for _ in range(n):
        start = time.perf_counter()
        c.sendto(data, echo.getsockname())
        c.recv(2048)
        rtt.append(time.perf_counter() - start)
        time.sleep(max(0.0, 0.001 - (time.perf_counter() - start)))
    t.join()
    echo.close()
    c.close()
    return _ms(np.asarray(rtt))


def _wait_for_link(src: UdpPedalSource, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    start = src.accepted_packets
    while src.accepted_packets == start or not src.channels[0].received_s:
        if time.monotonic() > deadline:
            raise RuntimeError(f"no state from the pedal in {timeout_s} s: {src.health()}")
        time.sleep(0.01)


def watchdog_trials(scenario, sim, sim_port: int, listen_port: int, n: int) -> list[float]:
    """Freeze the pedal process n times; the host's measured time from its last valid state to
    the watchdog's trip, for each (default settings: sleep + spin, SCHED_FIFO if allowed)."""
    src = UdpPedalSource(scenario, "127.0.0.1", sim_port, listen_port=listen_port)
    src.start()
    trips = []
    try:
        for _ in range(n):
            _wait_for_link(src)
            time.sleep(0.1)  # the last packets of the freeze drain
            src.arm()
            time.sleep(0.3)
            sim.send_signal(signal.SIGSTOP)
            deadline = time.monotonic() + 5
            while src.watchdog_trips == len(trips):
                if time.monotonic() > deadline:
                    raise RuntimeError("the watchdog did not trip within 5 s")
                time.sleep(0.005)
            trips.append([e for e in src.events if e["event"] == "watchdog"][-1])
            sim.send_signal(signal.SIGCONT)
    finally:
        src.stop()
    return [t["since_last_packet_ms"] for t in trips]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="per setting [s]")
    ap.add_argument("--watchdog-trials", type=int, default=10, help="freezes of the pedal")
    ap.add_argument("--out", help="also write the results as JSON here")
    args = ap.parse_args()
    scenario = with_updates(Scenario(), **{"ego.condition": "haptic"})
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        listen_port = s.getsockname()[1]
    sim = subprocess.Popen(
        [sys.executable, "-m", "phantomjam.cli", "pedal-sim", "--port", "0",
         "--reply-port", str(listen_port)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    line = sim.stdout.readline()
    sim_port = int(line.split(",")[0].rsplit(":", 1)[1])
    results = {"echo_round_trip_ms": echo_round_trip()}
    try:
        for label, spin_s, priority in SETTINGS:
            config = BridgeConfig(spin_s=spin_s, realtime_priority=priority)
            src = UdpPedalSource(
                scenario, "127.0.0.1", sim_port, listen_port=listen_port, config=config
            )
            src.start()
            _wait_for_link(src)
            src.guidance(Guidance(accel_pedal_ideal_rad=0.05))
            src.arm()
            time.sleep(1.0)  # settle, then measure a fresh window
            n_periods, n_rtt = len(src.loop_periods_s()), len(src.round_trips_s())
            overruns0 = src.counters()["overruns"]
            time.sleep(args.seconds)
            periods, lateness = src.loop_periods_s(), src.loop_lateness_s()
            rtt = src.round_trips_s()
            counters = src.health()["counters"]
            src.stop()
            results[label] = {
                "period_ms": _ms(periods[n_periods:]),
                "lateness_ms": _ms(lateness[n_periods:]),
                "round_trip_ms": _ms(rtt[n_rtt:]),
                "overruns": counters["overruns"] - overruns0,
                "max_state_gap_ms": counters["max_state_gap_ms"],
                "realtime": counters["realtime"],
            }
            time.sleep(0.3)
        results["watchdog_trip_ms"] = watchdog_trials(
            scenario, sim, sim_port, listen_port, args.watchdog_trials
        )
    finally:
        sim.send_signal(signal.SIGCONT)
        sim.send_signal(signal.SIGTERM)
        sim.communicate(timeout=10)
    print(f"echo round trip (ms): {results['echo_round_trip_ms']}")
    print(f"{'setting':40s} {'period p50/p99/max':>22s} {'late p99/max':>14s} "
          f"{'round trip p50/p99/max':>24s} {'overruns':>8s} {'gap max':>8s}")  # fmt: skip
    for label, *_ in SETTINGS:
        r = results[label]
        p, la, rt = r["period_ms"], r["lateness_ms"], r["round_trip_ms"]
        rt_flag = "" if r["realtime"] == (label.endswith("SCHED_FIFO")) else " (FIFO refused)"
        print(
            f"{label + rt_flag:40s} {p['p50']:6.3f}/{p['p99']:6.3f}/{p['max']:7.3f} "
            f"{la['p99']:6.3f}/{la['max']:7.3f} {rt['p50']:6.3f}/{rt['p99']:6.3f}/{rt['max']:7.3f}"
            f" {r['overruns']:8d} {r['max_state_gap_ms']:8.1f}"
        )
    w = results["watchdog_trip_ms"]
    print(f"watchdog trip after the last valid state (ms), {len(w)} trials: "
          f"min {min(w):.1f}, median {float(np.median(w)):.1f}, max {max(w):.1f}")  # fmt: skip
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
