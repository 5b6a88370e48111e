"""`fmrc secure init`: everything an organiser needs to run a competition across machines.

Writes into DIR:

- ``ca.pem`` (the competition's CA certificate), ``ca.key``, ``router.pem``, ``router.key``;
- ``credentials.txt``: the router's user/password dictionary (``user:password`` lines), one
  user per team plus ``organiser``;
- ``router.json5``: the router's Zenoh configuration (TLS listener, authentication, access
  control generated from the domains' protocol tables, see `fmrc.secure.acl`);
- ``organiser.json5``: the client configuration of fmrc's own nodes;
- ``<team>.json5``: each team's complete Zenoh client configuration, certificates embedded
  (``*_base64`` keys), so that it works as is with any Zenoh binding on any machine.

Every file holding a secret is readable by its owner only (0600).  This module writes files
and imports no zenoh; `fmrc.bus` opens them (``fmrc router --zenoh-config DIR/router.json5``).
"""

from __future__ import annotations

import base64
import ipaddress
import json
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..config import ConfigError
from .acl import ORGANISER, access_control, check_team_name
from .pki import CertificateAuthority, KeyPair

# fmrc.bus.config.TRANSPORT_DEFAULTS, the embedded defaults every fmrc node gets (short lease:
# a lost machine is noticed within about a second; a blocked publisher gives up on a link after
# 250 ms); tests/test_secure.py checks that the two agree
TRANSPORT = {"link": {"tx": {"lease": 1000, "keep_alive": 4,
                             "queue": {"congestion_control": {"block": {"wait_before_close": 250_000}}}}}}
PRIVATE = 0o600


@dataclass(frozen=True)
class Written:
    directory: Path
    router: Path
    organiser: Path
    teams: dict[str, Path]
    endpoint: str
    mtls: bool


def parse_endpoint(endpoint: str) -> tuple[str, str, int]:
    """``tls/HOST:PORT`` -> (proto, host, port).  ``tcp/`` only on loopback (no encryption)."""
    proto, sep, rest = endpoint.partition("/")
    host, colon, port_text = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not colon or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise ConfigError(f"--endpoint {endpoint!r}: expected tls/HOST:PORT, e.g. tls/192.168.1.10:7447")
    if proto == "tcp":
        if host != "localhost" and not _is_loopback(host):
            raise ConfigError(f"--endpoint {endpoint!r}: plain tcp/ is for loopback only; links between machines "
                              "use tls/HOST:PORT")
    elif proto != "tls":
        raise ConfigError(f"--endpoint {endpoint!r}: expected a tls/ (or, on loopback, tcp/) endpoint")
    return proto, host, int(port_text)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def _write(path: Path, data: bytes | str, private: bool) -> Path:
    raw = data.encode() if isinstance(data, str) else data
    # created with its final mode: a secret is never readable by others, not even for a moment
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, PRIVATE if private else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(raw)
    os.chmod(path, PRIVATE if private else 0o644)  # an existing file keeps its mode through O_CREAT
    return path


def _json5(what: str, conf: dict) -> str:
    return f"// {what}\n// written by `fmrc secure init`; JSON is JSON5\n" + json.dumps(conf, indent=2) + "\n"


def client_config(endpoint: str, user: str, password: str, ca: bytes | None, client: KeyPair | None) -> dict:
    """A complete Zenoh client configuration (any binding)."""
    conf: dict = {
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": user, "password": password}}, **json.loads(json.dumps(TRANSPORT))},
    }
    if ca is not None:
        tls: dict = {"root_ca_certificate_base64": _b64(ca), "verify_name_on_connect": True}
        if client is not None:
            tls.update(enable_mtls=True,  # without it a Zenoh client does not present its certificate
                       connect_certificate_base64=_b64(client.certificate),
                       connect_private_key_base64=_b64(client.private_key))
        conf["transport"]["link"]["tls"] = tls
    return conf


def init(directory: str | Path, teams: Sequence[str], endpoint: str, *, listen: str | None = None,
         mtls: bool = False, protocols: Sequence | None = None) -> Written:
    """Write the CA, certificates, credentials and Zenoh configurations for ``teams``."""
    proto, host, _ = parse_endpoint(endpoint)
    if listen is not None and listen.partition("/")[0] != proto:
        raise ConfigError(f"--listen {listen!r}: expected a {proto}/ endpoint like --endpoint, e.g. {proto}/0.0.0.0:7447")
    if not teams:
        raise ConfigError("--teams: name at least one team")
    try:
        teams = [check_team_name(t) for t in teams]
    except ValueError as exc:
        raise ConfigError(f"--teams: {exc}") from None
    if len(set(teams)) != len(teams):
        raise ConfigError(f"--teams: a team is named twice in {','.join(teams)}")
    if mtls and proto != "tls":
        raise ConfigError("--mtls needs a tls/ endpoint")
    if protocols is None:
        from ..domains import registry

        protocols = [d.protocol for d in registry.domains()]
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    passwords = {name: secrets.token_urlsafe(24) for name in (ORGANISER, *teams)}
    credentials = _write(out / "credentials.txt", "".join(f"{u}:{p}\n" for u, p in passwords.items()), True)
    router_conf: dict = {
        "mode": "router",
        "listen": {"endpoints": [listen or endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(credentials.resolve())}},
                      **json.loads(json.dumps(TRANSPORT))},
        "access_control": access_control(teams, protocols, mtls=mtls),
    }
    ca_pem: bytes | None = None
    certs: dict[str, KeyPair] = {}
    if proto == "tls":
        ca = CertificateAuthority()
        ca_pem = ca.pem.certificate
        _write(out / "ca.pem", ca_pem, False)
        _write(out / "ca.key", ca.pem.private_key, True)
        server = ca.issue(host, server_host=host)
        _write(out / "router.pem", server.certificate, False)
        _write(out / "router.key", server.private_key, True)
        tls = {"listen_certificate": str((out / "router.pem").resolve()),
               "listen_private_key": str((out / "router.key").resolve()), "enable_mtls": mtls}
        if mtls:
            tls["root_ca_certificate"] = str((out / "ca.pem").resolve())
        router_conf["transport"]["link"]["tls"] = tls
        certs = {name: ca.issue(name) for name in (ORGANISER, *teams)} if mtls else {}
    router = _write(out / "router.json5", _json5(f"router of the competition on {endpoint}", router_conf), True)
    organiser = _write(out / "organiser.json5", _json5("fmrc's own nodes (the organiser)", client_config(
        endpoint, ORGANISER, passwords[ORGANISER], ca_pem, certs.get(ORGANISER))), True)
    team_files = {}
    for team in teams:
        team_files[team] = _write(out / f"{team}.json5", _json5(
            f"team {team}: use as is (namespace {team}, e.g. {team}/input)",
            client_config(endpoint, team, passwords[team], ca_pem, certs.get(team))), True)
    return Written(out, router, organiser, team_files, endpoint, mtls)
