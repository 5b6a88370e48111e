"""The benchmarks are run by hand, so nothing else would notice when a change breaks one: every
script must at least load (its imports of the project resolve) without running."""

from __future__ import annotations

import runpy
import sys

import pytest

from .conftest import REPO

SCRIPTS = sorted((REPO / "tools" / "bench").glob("*.py"))


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_benchmark_script_loads(script, monkeypatch):
    monkeypatch.syspath_prepend(str(script.parent))
    namespace = runpy.run_path(str(script), run_name="loaded_by_test")
    assert script.name == "common.py" or callable(namespace.get("main")), f"{script.name} has no main()"
    sys.modules.pop("common", None)
