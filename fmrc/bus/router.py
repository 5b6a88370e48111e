"""`fmrc router`: a Zenoh router (zenoh-python's router mode) for nodes to meet at."""

from __future__ import annotations

import signal
import threading

import zenoh

from .config import BusConfig, BusError


def run_router(config: BusConfig, ready: threading.Event | None = None, stop: threading.Event | None = None) -> None:
    """Serve until SIGINT/SIGTERM (or ``stop``). Routers route between clients and peers."""
    router_config = BusConfig(
        listen=config.listen, connect=config.connect, mode="router", config_file=config.config_file
    )
    try:
        session = zenoh.open(router_config.to_zenoh())
    except BusError:
        raise
    except Exception as exc:
        raise BusError(f"cannot start the router on {', '.join(router_config.listen) or 'its default endpoint'}: {exc}") from None
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    if ready is not None:
        ready.set()
    try:
        stop.wait()
    finally:
        session.close()
