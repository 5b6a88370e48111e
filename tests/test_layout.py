"""The shape of the package: no import cycles among fmrc's modules, and offline work imports no zenoh."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# what `fmrc score`, `fmrc stat`, `fmrc plot` and the replays run on, in both domains
OFFLINE = [
    "fmrc.results", "fmrc.config", "fmrc.events",
    "fmrc.domains.integrator_chains.runner", "fmrc.domains.integrator_chains.checker",
    "fmrc.domains.integrator_chains.score", "fmrc.domains.integrator_chains.summary",
    "fmrc.domains.integrator_chains.stat", "fmrc.domains.integrator_chains.plot",
    "fmrc.domains.integrator_chains.replay",
    "fmrc.domains.dubins_traffic.runner", "fmrc.domains.dubins_traffic.monitor",
    "fmrc.domains.dubins_traffic.tracker", "fmrc.domains.dubins_traffic.eagents",
    "fmrc.domains.dubins_traffic.record", "fmrc.domains.dubins_traffic.score",
    "fmrc.domains.dubins_traffic.summary", "fmrc.domains.dubins_traffic.plot",
    "fmrc.domains.dubins_traffic.replay",
]


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in (ROOT / "fmrc").rglob("*.py"):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if package else parts)] = (path, package)
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the fmrc modules it imports anywhere in its text (at the top, in functions, under
    TYPE_CHECKING: a deferred import hides a cycle, it does not remove it).  Importing a package's
    own parents is implied by Python and not an edge."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, (path, package) in modules.items():
        base = name.split(".") if package else name.split(".")[:-1]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                prefix = base[: len(base) - node.level + 1] if node.level else []
                source = ".".join(prefix + ([node.module] if node.module else []))
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.add(sub if sub in modules else source)
        parents = {".".join(name.split(".")[:k]) for k in range(1, name.count(".") + 1)}
        graph[name] = {t for t in targets if t in modules and t != name and t not in parents}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle_and_the_graph_sees_deferred_imports():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    graph = import_graph()
    # a function-level import is an edge too (the domain's hooks import its app lazily)
    assert "fmrc.domains.dubins_traffic.app" in graph["fmrc.domains.dubins_traffic.domain"]


def test_no_import_cycles_among_fmrc_modules():
    assert cycles(import_graph()) == []


def test_offline_modules_and_pure_cores_of_both_domains_import_no_zenoh_and_no_bus():
    """A core is pure: offline work (scoring, replays, benchmarks) drives it without a bus."""
    code = ("import sys\n" + "".join(f"import {m}\n" for m in OFFLINE)
            + "print(sorted(m for m in sys.modules if m.split('.')[0] == 'zenoh' or m.startswith('fmrc.bus')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_a_node_module_does_import_the_bus():
    """The check above can fail: a node module in the same subprocess set-up pulls zenoh in."""
    code = ("import sys, fmrc.domains.dubins_traffic.monitor_node\n"
            "print('zenoh' in sys.modules, 'fmrc.bus.session' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.stdout.split() == ["True", "True"], out.stderr


def test_offline_commands_import_no_zenoh(tmp_path):
    """`fmrc score`, `stat`, `plot`, `schema`, `report` and `--help` run without loading zenoh: only
    joining the bus does.  All in one interpreter (each command through fmrc.cli.main), checked at
    the end; then opening the session module must bring zenoh in, so that the check can fail."""
    samples = ROOT / "tests" / "samples"
    results = str(samples / "integrator_chains-results-reference-run.json")
    commands = [
        ["score", results], ["stat", results], ["plot", results, "-o", str(tmp_path / "trial.png")],
        ["plot", str(samples / "dubins_traffic-rnd-square.json"), "-o", str(tmp_path / "rnd.png")],
        ["schema"], ["--help"], ["report", "--help"],
    ]
    code = (
        "import contextlib, io, sys\n"
        "from fmrc.cli import main\n"
        f"for argv in {commands!r}:\n"
        "    out = io.StringIO()\n"
        "    with contextlib.redirect_stdout(out):\n"
        "        try:\n"
        "            code = main(argv)\n"
        "        except SystemExit as exc:  # --help\n"
        "            code = exc.code\n"
        "    assert code == 0 and out.getvalue(), (argv, code)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'zenoh'))\n"
        "import fmrc.bus.session\n"
        "print('zenoh' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:2] == ["[]", "True"], out.stdout
    assert (tmp_path / "trial.png").stat().st_size > 0 and (tmp_path / "rnd.png").stat().st_size > 0
