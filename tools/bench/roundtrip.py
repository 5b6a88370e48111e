"""state -> controller -> input round trip through fmrc, divided by a raw zenoh-python ping-pong.

Both run in the same invocation, through the same router, with the same
payload: a VectorStamped of n·m numbers one way and n numbers back for fmrc,
the very same bytes for the raw pair.  Target: ratio of medians <= 1.3.

    .venv/bin/python tools/bench/roundtrip.py [--count 3000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from fmrc.bus import Bus, BusConfig, encode, free_tcp_endpoint, wait_for_endpoint  # noqa: E402
from fmrc.bus.baseline import ping  # noqa: E402
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped  # noqa: E402
from fmrc.launch import stop_process  # noqa: E402
from fmrc.msgs import Header, Time  # noqa: E402

# the smallest honest controller: decode the typed state, answer with a typed input (its first n
# numbers negated); the raw pong it is compared with does no work at all
ECHO_CONTROLLER = r"""
import sys
from fmrc.bus import Bus, BusConfig
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.msgs import Header
n = int(sys.argv[2])
bus = Bus(BusConfig(connect=[sys.argv[1]], listen=sys.argv[3:]), "echo_controller")
pub = bus.publisher("input")
def on_state(msg):
    pub.put(VectorStamped(Header(msg.header.stamp), Vector([-v for v in msg.v.point[:n]])))
bus.subscribe("state", VectorStamped, on_state)
print("ready", flush=True)
sys.stdin.read()
bus.close()
"""


def fmrc_roundtrip(ep: str, n: int, m: int, count: int, listen: list[str], warmup: int = 200) -> list[float]:
    ctl = subprocess.Popen([sys.executable, "-c", ECHO_CONTROLLER, ep, str(n), *listen], stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    ctl.stdout.readline()
    bus = Bus(BusConfig(connect=[ep], listen=listen), "bench_runner")
    got = threading.Event()
    bus.subscribe("input", VectorStamped, lambda msg: got.set())
    pub = bus.publisher("state")
    time.sleep(0.5)
    x = np.random.default_rng(0).normal(size=n * m)
    rtts = []
    for i in range(warmup + count):
        got.clear()
        t0 = time.perf_counter()
        pub.put(VectorStamped(Header(Time.now()), Vector(x.tolist())))
        if not got.wait(5.0):
            raise RuntimeError("the controller did not answer")
        if i >= warmup:
            rtts.append(time.perf_counter() - t0)
    bus.close()
    ctl.stdin.close()
    ctl.wait(10)
    return rtts


def raw_roundtrip(ep: str, payload: bytes, count: int) -> list[float]:
    pong = subprocess.Popen([sys.executable, "-m", "fmrc.bus.baseline", ep, "raw/ping", "raw/pong"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    pong.stdout.readline()
    rtts = ping(ep, "raw/ping", "raw/pong", payload, count)
    pong.stdin.close()
    pong.wait(10)
    return rtts


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=3000)
    ap.add_argument("--topology", choices=["peers", "clients"], default="peers",
                    help="peers with loopback listeners, as `fmrc run` starts them (default), or clients of the router")
    args = ap.parse_args()
    listen = ["tcp/127.0.0.1:0"] if args.topology == "peers" else []
    os.environ["FMRC_BASELINE_PEER"] = "1" if listen else "0"  # the raw pair, in this process and its child
    ep = free_tcp_endpoint()
    router = subprocess.Popen([sys.executable, "-m", "fmrc", "router", "--listen", ep],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert wait_for_endpoint(ep)
    print(f"# {' '.join(sys.argv)}  (router + 2 {args.topology} processes on loopback, {args.count} round trips each)")
    print(f"{'n*m':>6} {'bytes':>6} {'fmrc p50 us':>12} {'raw p50 us':>11} {'ratio p50':>9} "
          f"{'fmrc p99 us':>12} {'raw p99 us':>11} {'ratio p99':>9}")
    try:
        for n, m in ((3, 1), (10, 10), (100, 10)):
            x = np.random.default_rng(0).normal(size=n * m)
            payload = encode(VectorStamped(Header(Time.now()), Vector(x.tolist())))
            # alternate the two so that machine noise hits both alike
            f1 = fmrc_roundtrip(ep, n, m, args.count // 2, listen)
            r1 = raw_roundtrip(ep, payload, args.count // 2)
            f2 = fmrc_roundtrip(ep, n, m, args.count // 2, listen)
            r2 = raw_roundtrip(ep, payload, args.count // 2)
            f, r = np.array(f1 + f2) * 1e6, np.array(r1 + r2) * 1e6
            fp50, rp50, fp99, rp99 = np.percentile(f, 50), np.percentile(r, 50), np.percentile(f, 99), np.percentile(r, 99)
            print(f"{n * m:>6} {len(payload):>6} {fp50:>12.1f} {rp50:>11.1f} {fp50 / rp50:>9.2f} "
                  f"{fp99:>12.1f} {rp99:>11.1f} {fp99 / rp99:>9.2f}")
    finally:
        stop_process(router)


if __name__ == "__main__":
    main()
