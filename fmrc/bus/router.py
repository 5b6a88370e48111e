"""`fmrc router`: a Zenoh router (zenoh-python's router mode) for nodes to meet at."""

from __future__ import annotations

import logging
import os
import threading

import zenoh

from .config import BusConfig, BusError
from .names import ROUTER_NODE
from .session import NODES_PREFIX, close_at_exit, forget_at_exit, identity

# what a competition's router logs of Zenoh's own (RUST_LOG overrides): every accepted TLS link with
# its certificate's common name, every refused authentication ("Invalid password"), and transports
# that match no access-control subject; access-control denials are silent (Zenoh traces them only)
log = logging.getLogger("fmrc.router")

ROUTER_LOG = ("warn,zenoh_link_tls::unicast=debug,zenoh_transport::unicast::establishment::accept=debug,"
              "zenoh::net::routing::interceptor::access_control=info")


def run_router(config: BusConfig, ready: threading.Event | None = None, stop=None) -> None:
    """Serve until SIGINT/SIGTERM (or ``stop``, a ``fmrc.launch.StopFlag``, is raised).
    Routers route between clients and peers."""
    from ..launch import NODE_EXIT_BOUND_S, StopFlag

    router_config = BusConfig(
        listen=config.listen, connect=config.connect, mode="router", config_file=config.config_file
    )
    if config.config_file:  # a configured router (authentication, TLS, access control) says whom it refused
        zenoh.init_log_from_env_or(ROUTER_LOG)
    try:
        session = zenoh.open(router_config.to_zenoh())
    except BusError:
        raise
    except Exception as exc:
        raise BusError(f"cannot start the router on {', '.join(router_config.listen) or 'its default endpoint'}: {exc}") from None
    close_at_exit(session)
    try:
        # the router is a node too: `fmrc nodes` lists it, and `fmrc run` tells its own router
        # apart from one that was already serving the endpoint
        token = session.liveliness().declare_token(f"{NODES_PREFIX}/{identity(ROUTER_NODE)}")  # noqa: F841 (held: dropping it undeclares it)
        own_process = stop is None and threading.current_thread() is threading.main_thread()
        if stop is None:
            stop = StopFlag()
            if own_process:
                stop.install(exit_within=NODE_EXIT_BOUND_S)
        if ready is not None:
            ready.set()
        # said once its endpoints are bound: a launcher that waits for it knows the router serving
        # them is this one, not another that won the port (the token says the same, for a remote peer)
        log.info("router ready (%s)", identity(ROUTER_NODE))
        stop.wait()
    finally:
        if own_process:
            forget_at_exit(session)
            if not _closed_within(session, ROUTER_CLOSE_S):
                # a router has nothing to save, and its launcher may be gone (SIGKILLed): exit now
                logging.shutdown()
                os._exit(0)
        else:
            session.close()  # undeclares the token


# `fmrc router` stopped: its session's close (the token undeclared, each link told) gets this long;
# one that hangs is cut short (suspected once, of links of nodes killed mid-handshake with their launcher)
ROUTER_CLOSE_S = 1.0


def _closed_within(session: zenoh.Session, seconds: float) -> bool:
    def close() -> None:
        try:
            session.close()
        except zenoh.ZError as exc:  # a link that cannot flush: closing must not fail
            log.warning("the router's session close did not complete (%s)", exc)

    closer = threading.Thread(target=close, daemon=True, name="router-close")
    closer.start()
    closer.join(seconds)
    if closer.is_alive():
        log.warning("the router's session did not close within %g s; exiting all the same", seconds)
        return False
    return True
