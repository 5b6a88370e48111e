"""The domain registry: the entry points in pyproject.toml, a domain from another
distribution, a broken one, and a domain whose optional dependency is not installed (simulated
by an import hook in the child process: the package is absent, our code runs unchanged)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tomllib

import pytest

from fmrc.domains import registry
from fmrc.domains.spec import ProtocolEntry
from fmrc.msgs import Clock, ModeReply, ModeRequest

from .conftest import REPO

# Installed as sitecustomize.py: the named top-level packages behave as if not installed.
HIDE_PACKAGES = '''
import sys

HIDDEN = {hidden!r}


class HideUninstalled:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in HIDDEN:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None


sys.meta_path.insert(0, HideUninstalled())
'''

# A domain shipped by another distribution: a module and its dist-info with the entry point.
TOY_DOMAIN = '''
from fmrc.domains.spec import Domain, ProtocolEntry
from fmrc.msgs import Clock


def register_cli(commands, bus_args):
    run = commands["run"].add_parser("toy", help="a toy domain")
    run.add_argument("--greeting", default="hello")
    bus_args(run)
    run.set_defaults(func=lambda args, bus_config: print("toy says", args.greeting) or 0)


DOMAIN = Domain(name="toy", title="Toy", summary="a domain from another distribution",
                protocol=(ProtocolEntry("toy/clock", Clock, ("runner",), ("controller",), "the toy's time"),),
                register_cli=register_cli)
'''


def fmrc(args: list[str], *pythonpath) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*map(str, pythonpath), *filter(None, [env.get("PYTHONPATH")])])
    return subprocess.run([sys.executable, "-m", "fmrc", *args], capture_output=True, text=True, cwd=REPO,
                          env=env, timeout=120)


def statuses(listing: str) -> dict[str, str]:
    """name -> available | unavailable | broken, from `fmrc domains`."""
    return {line.split()[0]: line.split()[1] for line in listing.splitlines() if not line.startswith(" ")}


def test_the_entry_points_in_pyproject_are_the_builtin_domains_and_all_load():
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["entry-points"]["fmrc.domains"]
    assert declared == registry.builtin_entry_points()
    assert sorted(declared) == [d.name for d in registry.domains()]
    assert registry.broken() == ()


def test_a_protocol_entry_refuses_what_it_cannot_be():
    with pytest.raises(ValueError, match="unknown role 'robot'"):
        ProtocolEntry("k", Clock, ("robot",), ("runner",), "x")
    with pytest.raises(ValueError, match="reply type"):
        ProtocolEntry("k", ModeRequest, ("controller",), ("runner",), "x", service=True)
    with pytest.raises(ValueError, match="reply type"):
        ProtocolEntry("k", ModeRequest, ("controller",), ("runner",), "x", reply=ModeReply)
    entry = ProtocolEntry("k", ModeRequest, ("controller",), ("runner",), "x", reply=ModeReply, service=True)
    assert (entry.kind, entry.direction) == ("service", "controller -> runner")


def test_schema_lists_every_key_of_every_domain_with_its_direction():
    out = fmrc(["schema"])
    assert out.returncode == 0, out.stderr
    schema = json.loads(out.stdout)
    assert list(schema) == [d.name for d in registry.domains()]
    for domain in registry.domains():
        assert list(schema[domain.name]) == [e.key for e in domain.protocol]
        for e in domain.protocol:
            got = schema[domain.name][e.key]
            assert (got["kind"], got["direction"], got["latched"], got["service"]) == \
                (e.kind, e.direction, e.latched, e.service)
            assert got["message"]["$ref"] == f"#/$defs/{e.message.__name__}"
            assert ("reply" in got) == (e.reply is not None)


def test_a_domain_of_another_distribution_is_found_and_a_broken_one_is_reported(tmp_path):
    (tmp_path / "toy_domain.py").write_text(TOY_DOMAIN)
    dist = tmp_path / "toy_domain-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-domain\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[fmrc.domains]\ntoy = toy_domain:DOMAIN\n"
                                           "broken_toy = toy_domain_missing:DOMAIN\n")

    listing = fmrc(["domains"], tmp_path)
    assert listing.returncode == 0, listing.stderr
    status = statuses(listing.stdout)
    assert set(status) == {d.name for d in registry.domains()} | {"toy", "broken_toy"}
    assert (status["toy"], status["broken_toy"]) == ("available", "broken")
    assert "a domain from another distribution" in listing.stdout
    assert "No module named 'toy_domain_missing'" in listing.stdout

    run = fmrc(["run", "toy", "--greeting", "hi"], tmp_path)
    assert (run.returncode, run.stdout.strip()) == (0, "toy says hi"), run.stderr
    usage = fmrc(["--help"], tmp_path)
    assert usage.returncode == 0 and "broken_toy: broken" in usage.stdout
    schema = json.loads(fmrc(["schema"], tmp_path).stdout)
    assert schema["toy"]["toy/clock"]["direction"] == "runner -> controller"


def _commands_runnable_without_arguments(domain) -> list[list[str]]:
    """The domain's `fmrc run|node NAME` commands that need no further argument."""
    root = argparse.ArgumentParser().add_subparsers()
    commands = {c: root.add_parser(c).add_subparsers() for c in ("run", "node")}
    domain.register_cli(commands, lambda parser: None)
    found = []
    for command, action in commands.items():
        for name, parser in action.choices.items():
            try:
                parser.parse_known_args([])  # a missing positional makes argparse exit
            except SystemExit:
                continue
            found.append([command, name])
    return found


NEEDY = [d for d in registry.domains() if d.requires]


def test_some_domain_has_an_optional_dependency():
    assert NEEDY  # else the test below tests nothing


@pytest.mark.parametrize("domain", NEEDY, ids=lambda d: d.name)
def test_a_domain_whose_optional_dependency_is_missing_says_which_extra_to_install(domain, tmp_path):
    modules = [r.module for r in domain.requires]
    (tmp_path / "sitecustomize.py").write_text(HIDE_PACKAGES.format(hidden=modules))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))}
    probe = subprocess.run([sys.executable, "-c", f"import {modules[0]}"], capture_output=True, text=True, env=env,
                           timeout=60)
    assert probe.returncode != 0 and "ModuleNotFoundError" in probe.stderr  # the package really is gone
    installs = [(r.package, f"pip install 'fmrc[{r.extra}]'") for r in domain.requires]

    commands = _commands_runnable_without_arguments(domain)
    assert commands
    for command in commands:
        out = fmrc(command, tmp_path)
        assert out.returncode == 2, (command, out.stdout, out.stderr)
        assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert out.stderr.startswith(f"fmrc {' '.join(command)}: error: the {domain.name} domain needs ")
        for package, install in installs:
            assert package in out.stderr and install in out.stderr

    listing = fmrc(["domains"], tmp_path).stdout
    status = statuses(listing)
    assert status[domain.name] == "unavailable"
    assert all(status[d.name] == "available" for d in registry.domains() if not d.requires), listing
    assert all(install in listing for _, install in installs)
    usage = fmrc(["--help"], tmp_path)
    assert usage.returncode == 0 and f"{domain.name}: needs" in usage.stdout
    assert all(install in usage.stdout for _, install in installs)

    # without the hook (the test environment has every extra) the same domain is available
    assert statuses(fmrc(["domains"]).stdout)[domain.name] == "available"
    assert "unavailable domains" not in fmrc(["--help"]).stdout


def test_a_builtin_domains_command_loads_neither_the_entry_points_nor_the_domains_after_it(tmp_path):
    """`fmrc node NAME` of a built-in domain (what `fmrc run` starts many times) skips the
    installed-metadata scan, the domains after NAME's and the stat options; a third-party name still
    finds its domain, and a router needs no domain at all."""
    (tmp_path / "toy_domain.py").write_text(TOY_DOMAIN)
    dist = tmp_path / "toy_domain-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-domain\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[fmrc.domains]\ntoy = toy_domain:DOMAIN\n")
    probe = ("import sys\nfrom fmrc.cli import build_parser\n"
             "args = build_parser(sys.argv[1:]).parse_args(sys.argv[1:])\n"
             "print(getattr(args, 'func', print).__name__, 'importlib.metadata' in sys.modules,"
             " 'fmrc.domains.integrator_chains.stat' in sys.modules,"
             " 'fmrc.domains.integrator_chains.domain' in sys.modules,"
             " 'fmrc.domains.dubins_traffic.domain' in sys.modules)")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), *filter(None, [env.get("PYTHONPATH")])])

    def run(*argv: str) -> list[str]:
        done = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True, cwd=REPO,
                              env=env, timeout=120)
        assert done.returncode == 0, done.stderr
        return done.stdout.split()

    assert run("node", "dubins-monitor") == ["serve_monitor", "False", "False", "False", "True"]
    assert run("node", "dynamaestro") == ["serve_runner", "False", "False", "True", "True"]
    assert run("router", "--listen", "tcp/127.0.0.1:0") == ["print", "False", "False", "False", "False"]
    assert run("run", "toy")[1:] == ["True", "False", "True", "True"]
    assert "toy" in fmrc(["run", "--help"], tmp_path).stdout
