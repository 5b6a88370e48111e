"""Finding the problem domains: the entry-point group ``fmrc.domains``, plus the built-in ones.

A domain is registered in its distribution's pyproject.toml as

    [project.entry-points."fmrc.domains"]
    my_domain = "my_package.domain:DOMAIN"

where ``DOMAIN`` is a `fmrc.domains.spec.Domain` whose name is the entry point's name.  The
built-in domains are registered the same way; a source checkout whose installed metadata
predates a domain still finds it, because every sub-package of `fmrc.domains` that has a
``domain`` module is a built-in domain.  A domain that cannot even be imported is listed as
broken with the reason (`fmrc domains`), never a traceback for the other commands.

`builtin_domains()` yields the built-in domains one at a time, without reading the metadata of
every installed distribution: `fmrc run|node NAME` (what a session starts for each node) stops at
the built-in domain that provides NAME, so it imports neither the entry points nor the domains
after it; only a third-party NAME pays for the whole `discover()`.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from typing import Any

from .spec import Domain

GROUP = "fmrc.domains"


@dataclass(frozen=True)
class Broken:
    """A registered domain that could not be loaded."""

    name: str
    reason: str


@cache
def builtin_entry_points() -> dict[str, str]:
    """name -> "module:DOMAIN" of every domain shipped inside the fmrc package."""
    from .. import domains as package

    found = {}
    for info in pkgutil.iter_modules(package.__path__):
        module = f"{package.__name__}.{info.name}.domain"
        if info.ispkg and importlib.util.find_spec(module) is not None:
            found[info.name] = f"{module}:DOMAIN"
    return found


def _load(value: str) -> Any:
    module, _, attr = value.partition(":")
    obj = importlib.import_module(module)
    for part in filter(None, attr.split(".")):
        obj = getattr(obj, part)
    return obj


def _load_domain(name: str, values: list[str]) -> Domain | Broken:
    """The first of `values` ("module:attr") that loads as the Domain `name`, or why none does."""
    errors = []
    for value in dict.fromkeys(values):
        try:
            domain = _load(value)
        except Exception as exc:  # a third-party domain's bug must not take `fmrc` down
            errors.append(f"{value}: {type(exc).__name__}: {exc}")
            continue
        if not isinstance(domain, Domain) or domain.name != name:
            errors.append(f"{value} is not the Domain named {name!r}")
            continue
        return domain
    return Broken(name, "; ".join(errors))


@cache
def _builtin(name: str) -> Domain | Broken:
    return _load_domain(name, [builtin_entry_points()[name]])


def builtin_domains() -> Iterator[Domain | Broken]:
    """The built-in domains by name, each imported only when the caller gets to it."""
    for name in sorted(builtin_entry_points()):
        yield _builtin(name)


@cache
def discover() -> tuple[tuple[Domain, ...], tuple[Broken, ...]]:
    """The loadable domains (sorted by name) and the broken ones."""
    import importlib.metadata  # slow to import and to scan: only when every domain is wanted

    candidates: dict[str, list[str]] = {}
    for ep in importlib.metadata.entry_points(group=GROUP):
        candidates.setdefault(ep.name, []).append(ep.value)
    for name, value in builtin_entry_points().items():
        candidates.setdefault(name, []).append(value)
    found = [_load_domain(name, values) for name, values in sorted(candidates.items())]
    return tuple(d for d in found if isinstance(d, Domain)), tuple(d for d in found if isinstance(d, Broken))


def domains() -> tuple[Domain, ...]:
    return discover()[0]


def broken() -> tuple[Broken, ...]:
    return discover()[1]


def find(name: str | None) -> Domain | None:
    return next((d for d in domains() if d.name == name), None)


def problem_domain(data: Any) -> str | None:
    """The problem domain a results file (parsed JSON) belongs to: its trialconf's
    ``problem_domain``, or for a file that names none (the 2016 reference's) the domain that
    claims untagged results."""
    if isinstance(data, dict):
        named = (data.get("trialconf") or {}).get("problem_domain")
        if named is not None:
            return named
    return next((d.name for d in domains() if d.untagged_results), None)
