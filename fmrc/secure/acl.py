"""Zenoh access control generated from the domains' protocol tables (default deny).

A team is the role ``controller`` in its own namespace (the team's name).  From every
``ProtocolEntry`` of every domain it gets exactly:

- the keys where ``controller`` is a sender: ingress ``put`` (topics), or ingress ``query`` and
  egress ``reply`` (services: its own mode key; the organiser's mode key names only the
  organiser as sender, so RESET/RESTART/PAUSE stay the organiser's);
- the keys where ``controller`` is a receiver and the entry is not ``organiser_only``: ingress
  ``declare_subscriber``, egress ``put`` and, for latched topics, ingress ``query`` / egress
  ``reply`` (the late joiner's ``get``);
- its liveliness tokens under ``fmrc/nodes/<team>/**``, but not under the names of fmrc's own
  nodes (``fmrc/nodes/<team>/dynamaestro/**`` ...): an explicit deny, which beats the allow.

``<car>`` in a key is the team's own car, ``ego``: other cars' ``odom`` is not the team's.
Nothing else: no queryables, no liveliness subscribers, nothing outside its namespace.  The
organiser (fmrc's own nodes) may do everything.  Zenoh denies a subscription on a wider key
expression than a rule allows (``team1/**`` against ``team1/state``): teams subscribe to the
exact keys.  Rules only act where they are configured, on the router: every link of a team must
end at the router.  A team's configuration says ``mode: "client"``; fmrc's own nodes are clients
without listeners under a secure set-up and the router's gossip is off, so even a team that makes
itself a peer has nobody but the router to link to.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

from ..domains.spec import ProtocolEntry

ORGANISER = "organiser"
CONTROLLER = "controller"
TEAM_CAR = "ego"  # <car> in a team's keys
NODES_PREFIX = "fmrc/nodes"  # fmrc.bus.session.NODES_PREFIX (this module writes files, it imports no zenoh)
# node names of fmrc's own processes that live in a namespace besides the runners'
RESERVED_NODE_NAMES = ("fmrc_run", "fmrc_run_peer_view", "fmrc_router", "fmrc_probe", "fmrc_nodes_cli", "fmrc_echo")
ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]
_TEAM_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,62}")


def check_team_name(name: str) -> str:
    """A team name is its namespace, its user name and its certificate's common name."""
    if not _TEAM_NAME.fullmatch(name):
        raise ValueError(f"team name {name!r}: expected a letter then letters, digits, '_' or '-' (at most 63)")
    if name == ORGANISER or name.startswith("fmrc"):
        raise ValueError(f"team name {name!r} is reserved for the organiser's own nodes")
    return name


def _team_key(team: str, key: str) -> str:
    return f"{team}/{key.replace('<car>', TEAM_CAR)}"


def team_keys(team: str, protocols: Iterable[Sequence[ProtocolEntry]]) -> dict[str, list[str]]:
    """What ``team`` may do, by kind: ``put``, ``subscribe``, ``latched`` (get), ``call``."""
    out: dict[str, list[str]] = {"put": [], "subscribe": [], "latched": [], "call": []}
    for protocol in protocols:
        for e in protocol:
            key = _team_key(team, e.key)
            if CONTROLLER in e.senders:
                out["call" if e.service else "put"].append(key)
            if CONTROLLER in e.receivers and not e.organiser_only and not e.service:
                out["subscribe"].append(key)
                if e.latched:
                    out["latched"].append(key)
    return {kind: sorted(set(keys)) for kind, keys in out.items()}


def reserved_node_names(protocols: Iterable[Sequence[ProtocolEntry]]) -> list[str]:
    """Names a team's liveliness tokens may not take: fmrc's runners, monitors and trackers are
    named after the first part of the keys they send, plus the session's own helpers."""
    names = set(RESERVED_NODE_NAMES)
    for protocol in protocols:
        for e in protocol:
            if CONTROLLER not in e.senders and "/" in e.key and not e.key.startswith("<"):
                names.add(e.key.split("/")[0])
    return sorted(names)


def access_control(teams: Sequence[str], protocols: Sequence[Sequence[ProtocolEntry]], *,
                   mtls: bool = False) -> dict:
    """The router's ``access_control`` section.  Subjects are user names (``transport/auth/usrpwd``);
    with ``mtls`` a transport must also present the certificate of the same common name."""
    rules: list[dict] = [{"id": "organiser_all", "permission": "allow", "flows": ["ingress", "egress"],
                          "messages": ALL_MESSAGES, "key_exprs": ["**"]}]
    subjects: list[dict] = [_subject(ORGANISER, mtls)]
    policies: list[dict] = [{"id": "organiser", "rules": ["organiser_all"], "subjects": [ORGANISER]}]
    reserved = reserved_node_names(protocols)
    for team in teams:
        check_team_name(team)
        keys = team_keys(team, protocols)
        team_rules = [
            _rule(f"{team}_put", ["ingress"], ["put"], keys["put"]),
            # the router tells a client which of its keys have subscribers / queryables (Zenoh
            # 1.x: a client's publisher sends nothing while it knows of no matching subscriber)
            _rule(f"{team}_put_matching", ["egress"], ["declare_subscriber"], keys["put"]),
            _rule(f"{team}_call_matching", ["egress"], ["declare_queryable"], keys["call"] + keys["latched"]),
            _rule(f"{team}_subscribe", ["ingress"], ["declare_subscriber"], keys["subscribe"]),
            _rule(f"{team}_receive", ["egress"], ["put"], keys["subscribe"]),
            _rule(f"{team}_get", ["ingress"], ["query"], keys["latched"]),
            _rule(f"{team}_call", ["ingress"], ["query"], keys["call"]),
            _rule(f"{team}_answers", ["egress"], ["reply"], keys["latched"] + keys["call"]),
            _rule(f"{team}_token", ["ingress"], ["liveliness_token"], [f"{NODES_PREFIX}/{team}/**"]),
        ]
        team_rules = [r for r in team_rules if r["key_exprs"]]
        team_rules.append({"id": f"{team}_impersonate", "permission": "deny", "flows": ["ingress"],
                           "messages": ["liveliness_token"],
                           "key_exprs": [f"{NODES_PREFIX}/{team}/{name}/**" for name in reserved]})
        rules += team_rules
        subjects.append(_subject(team, mtls))
        policies.append({"id": team, "rules": [r["id"] for r in team_rules], "subjects": [team]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def _subject(identity: str, mtls: bool) -> dict:
    subject: dict = {"id": identity, "usernames": [identity]}
    if mtls:
        subject["cert_common_names"] = [identity]
    return subject
