"""Build the `dynamaestro` ROS 2 interface package (ros2/dynamaestro) with plain cmake into a ROS 2 venv.

Run with the ROS 2 venv's Python: `.venv-ros2/bin/python tools/ros2/build_interfaces.py`.
The PyPI ROS wheels' exported CMake files name the include directories of the machine that built
them (/opt/python/cpXY-cpXY/...); CMake refuses to generate until they name this venv's Python and
numpy includes, so they are rewritten first (idempotent: a rewritten file has nothing left to match).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / "ros2" / "dynamaestro"
FOREIGN_INCLUDE = re.compile(r"/opt/python/cp3\d+-cp3\d+/"
                             r"(include/python3\.\d+|lib/python3\.\d+/site-packages/numpy/_core/include)")


def rewrite_include_paths(prefix: Path) -> int:
    """Point the wheels' exported include paths at this venv's Python and numpy; returns files changed."""
    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()

    def local(match: re.Match[str]) -> str:
        return python_include if match.group(1).startswith("include") else numpy_include

    changed = 0
    for cmake_file in (prefix / "share").glob("*/cmake/*.cmake"):
        text = cmake_file.read_text()
        new = FOREIGN_INCLUDE.sub(local, text)
        if new != text:
            cmake_file.write_text(new)
            changed += 1
    return changed


def build(prefix: Path, build_dir: Path) -> None:
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(prefix)
    env["CMAKE_PREFIX_PATH"] = str(prefix)
    env["PATH"] = f"{prefix / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    if build_dir.exists():
        shutil.rmtree(build_dir)
    build_dir.mkdir(parents=True)
    configure = ["cmake", "-S", str(PACKAGE), "-B", str(build_dir), f"-DCMAKE_INSTALL_PREFIX={prefix}",
                 f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF", "-DCMAKE_BUILD_TYPE=Release"]
    subprocess.run(configure, check=True, env=env, stdout=subprocess.DEVNULL)
    subprocess.run(["cmake", "--build", str(build_dir), "--parallel", str(os.cpu_count() or 2)],
                   check=True, env=env, stdout=subprocess.DEVNULL)
    subprocess.run(["cmake", "--install", str(build_dir)], check=True, env=env, stdout=subprocess.DEVNULL)


def main() -> int:
    prefix = Path(sys.prefix)
    if prefix == Path(sys.base_prefix):
        print("build_interfaces.py: run it with the ROS 2 venv's python (.venv-ros2/bin/python)", file=sys.stderr)
        return 2
    for tool in ("cmake", "g++"):
        if shutil.which(tool) is None:
            print(f"build_interfaces.py: `{tool}` is missing (Debian: apt-get install cmake g++)", file=sys.stderr)
            return 2
    changed = rewrite_include_paths(prefix)
    print(f"rewrote the include paths of {changed} exported CMake file(s)")
    build(prefix, prefix / "build" / "dynamaestro")
    print(f"built and installed the dynamaestro interfaces into {prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
