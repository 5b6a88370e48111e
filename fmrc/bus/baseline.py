"""Raw zenoh-python ping-pong: the baseline the benchmarks divide fmrc's figures by.

It lives in fmrc/bus because only the bus imports zenoh.  Same session options
as fmrc (client of a router, express, reliable, congestion control BLOCK), but
no decoding, no validation, no typed messages.
"""

from __future__ import annotations

import os
import sys
import threading
import time

import zenoh

from .config import BusConfig


def _session(endpoint: str) -> zenoh.Session:
    # FMRC_BASELINE_PEER=1: a peer with a loopback listener, as the nodes of `fmrc run` are
    listen = ["tcp/127.0.0.1:0"] if os.environ.get("FMRC_BASELINE_PEER") == "1" else []
    return zenoh.open(BusConfig(connect=[endpoint], listen=listen).to_zenoh())


def _publisher(s: zenoh.Session, key: str) -> zenoh.Publisher:
    return s.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON, express=True,
                               congestion_control=zenoh.CongestionControl.BLOCK,
                               reliability=zenoh.Reliability.RELIABLE)


def pong(endpoint: str, ping_key: str, pong_key: str) -> None:
    """Echo every payload from ping_key to pong_key until stdin closes."""
    s = _session(endpoint)
    pub = _publisher(s, pong_key)
    sub = s.declare_subscriber(ping_key, lambda sample: pub.put(sample.payload.to_bytes()))
    print("ready", flush=True)
    sys.stdin.read()
    sub.undeclare()
    s.close()


def ping(endpoint: str, ping_key: str, pong_key: str, payload: bytes, count: int, warmup: int = 200) -> list[float]:
    """Round-trip times in seconds of ``count`` ping-pongs (after ``warmup`` unmeasured ones)."""
    s = _session(endpoint)
    pub = _publisher(s, ping_key)
    got = threading.Event()

    def on_pong(sample: zenoh.Sample) -> None:
        sample.payload.to_bytes()  # a real subscriber reads the payload: its cost is part of the round trip
        got.set()

    sub = s.declare_subscriber(pong_key, on_pong)
    time.sleep(0.5)
    rtts = []
    for i in range(warmup + count):
        got.clear()
        t0 = time.perf_counter()
        pub.put(payload)
        if not got.wait(5.0):
            raise RuntimeError("no pong within 5 s")
        if i >= warmup:
            rtts.append(time.perf_counter() - t0)
    sub.undeclare()
    s.close()
    return rtts


if __name__ == "__main__":  # python -m fmrc.bus.baseline ENDPOINT PING_KEY PONG_KEY
    pong(*sys.argv[1:4])
