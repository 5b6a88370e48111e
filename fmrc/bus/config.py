"""How a node joins the bus.

Zenoh's own defaults listen on every interface and scout by multicast; fmrc never
uses them silently.  The embedded default is: a router (``fmrc router``, started
by ``fmrc run``) listening on ``tcp/127.0.0.1:7447``, every node a client of it,
multicast scouting off.  ``--listen``/``--connect`` and a Zenoh JSON5 file cover
multi-machine set-ups.
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # zenoh is imported when a configuration is turned into zenoh's: offline commands never do
    import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_MODES = ("peer", "client", "router")

# Embedded transport defaults (docs/protocol.md, "Identity and liveliness"): a node announces a
# lease of LEASE_MS and sends KEEP_ALIVE keep-alives per lease, so that a frozen or unplugged
# peer's link (and its liveliness token) is gone about a second after its last sign of life
# instead of Zenoh's 10 s.  A publisher blocked by a full queue (congestion control BLOCK, a
# stopped subscriber) gives up on that link after BLOCK_WAIT_US and closes it, instead of 5 s.
LEASE_MS = 1000
KEEP_ALIVE = 4
BLOCK_WAIT_US = 250_000
TRANSPORT_DEFAULTS = {
    "transport/link/tx/lease": LEASE_MS,
    "transport/link/tx/keep_alive": KEEP_ALIVE,
    "transport/link/tx/queue/congestion_control/block/wait_before_close": BLOCK_WAIT_US,
}


class BusError(RuntimeError):
    """The bus could not be configured, joined or used."""


@dataclass
class BusConfig:
    """Where a node listens and connects, plus an optional Zenoh config file.

    ``mode`` None picks ``peer`` when the node listens and ``client`` otherwise.
    With neither ``listen`` nor ``connect`` the node connects to DEFAULT_ENDPOINT.
    """

    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    mode: str | None = None
    config_file: str | None = None
    namespace: str = ""

    def resolved_mode(self) -> str:
        if self.mode is not None:
            if self.mode not in _MODES:
                raise BusError(f"unknown Zenoh mode {self.mode!r}; expected one of {', '.join(_MODES)}")
            return self.mode
        return "peer" if self.listen else "client"

    def to_zenoh(self) -> zenoh.Config:
        import zenoh

        for ep in self.listen + self.connect:
            _check_endpoint(ep)
        if self.config_file:
            path = Path(self.config_file)
            if not path.is_file():
                raise BusError(f"Zenoh config file {path} does not exist")
            try:
                conf = zenoh.Config.from_file(str(path))
            except Exception as exc:  # zenoh raises its own ZError with the parser's message
                raise BusError(f"Zenoh config file {path} is invalid: {exc}") from None
            if self.mode:
                conf.insert_json5("mode", json.dumps(self.resolved_mode()))
            if self.listen:
                conf.insert_json5("listen/endpoints", json.dumps(self.listen))
            if self.connect:
                conf.insert_json5("connect/endpoints", json.dumps(self.connect))
            return conf
        mode = self.resolved_mode()
        connect = self.connect or ([] if self.listen or mode == "router" else [DEFAULT_ENDPOINT])
        listen = self.listen or ([DEFAULT_ENDPOINT] if mode == "router" else [])
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("listen/endpoints", json.dumps(listen))
        conf.insert_json5("connect/endpoints", json.dumps(connect))
        conf.insert_json5("scouting/multicast/enabled", "false")
        for key, value in TRANSPORT_DEFAULTS.items():
            conf.insert_json5(key, json.dumps(value))
        return conf


def config_endpoints(path: str, section: str) -> list[str]:
    """The ``listen`` or ``connect`` endpoints of a Zenoh configuration file."""
    import zenoh

    try:
        conf = zenoh.Config.from_file(path)
    except Exception as exc:
        raise BusError(f"Zenoh config file {path} is invalid: {exc}") from None
    return json.loads(conf.get_json(f"{section}/endpoints") or "[]") or []


def refused_hint(conf: zenoh.Config) -> str:
    """What to check when a router refused a node that authenticates (user/password, TLS)."""
    hints = []
    if conf.get_json("transport/auth/usrpwd/user") not in ("null", None):
        hints.append("its user/password (transport/auth/usrpwd) is not the router's")
    if '"tls/' in (conf.get_json("connect/endpoints") or ""):
        hints.append("its certificates (transport/link/tls) are not the competition's")
    return ("; the router refused or did not answer: " + " or ".join(hints)) if hints else ""


def _check_endpoint(ep: str) -> None:
    proto, sep, rest = ep.partition("/")
    if not sep or not proto or not rest:
        raise BusError(f"endpoint {ep!r} is not of the form PROTO/ADDRESS, e.g. {DEFAULT_ENDPOINT}")


def tcp_host_port(ep: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp/HOST:PORT`` or ``tls/HOST:PORT`` endpoint (TLS runs over TCP), else None."""
    proto, _, rest = ep.partition("/")
    if proto not in ("tcp", "tls"):
        return None
    host, _, port = rest.split("#")[0].rpartition(":")
    try:
        return host.strip("[]"), int(port)
    except ValueError:
        return None


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A loopback endpoint on a port that is free now (for tests and private runs).

    Drawn at random below Linux's ephemeral range (32768-60999): a port the kernel hands out for
    port 0 is soon handed out again, to outgoing connections and to other processes drawing
    endpoints at the same moment (parallel test workers), so such a port is often taken by the
    time the router binds it."""
    import random

    draw = random.SystemRandom()
    for _ in range(200):
        port = draw.randrange(20000, 32768)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
            return f"tcp/{host}:{port}"
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return f"tcp/{host}:{s.getsockname()[1]}"


def wait_for_endpoint(ep: str, timeout: float = 10.0) -> bool:
    """Wait until something accepts TCP connections on ``ep`` (a router being started)."""
    import time

    hp = tcp_host_port(ep)
    if hp is None:
        return True
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(hp, timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False
