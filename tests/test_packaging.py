"""What installing fmrc puts into site-packages, read from the same pyproject.toml the build reads."""

from __future__ import annotations

import tomllib
from importlib.machinery import PathFinder

from setuptools import find_namespace_packages

from .conftest import REPO

PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


def test_the_license_is_an_spdx_string_for_a_setuptools_that_reads_it():
    # a `license = {text = ...}` table makes setuptools >= 77 print a deprecation warning
    assert PYPROJECT["project"]["license"] == "BSD-3-Clause"
    assert "setuptools>=77" in PYPROJECT["build-system"]["requires"]


def test_every_installed_package_is_under_fmrc_the_bundled_controllers_included():
    find = PYPROJECT["tool"]["setuptools"]["packages"]["find"]
    packages = find_namespace_packages(where=str(REPO), include=find["include"])
    assert {p.split(".")[0] for p in packages} == {"fmrc"}
    assert {"fmrc.controllers", "fmrc.controllers.integrator_chains.reference",
            "fmrc.controllers.dubins_traffic"} <= set(packages)


def test_the_repository_root_has_no_controllers_package_left():
    # what a source checkout on sys.path (PYTHONPATH, an editable install) would make importable
    assert PathFinder.find_spec("controllers", [str(REPO)]) is None
    assert PathFinder.find_spec("fmrc", [str(REPO)]) is not None
