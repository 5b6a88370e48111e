"""`fmrc report`: the site built from real sessions' results and the 2016 reference's own file,
its links, its agreement with `fmrc score --json`, incremental rebuilds, and a real browser."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

from fmrc.bus import free_tcp_endpoint, wait_for_endpoint
from fmrc.launch import stop_process

from .conftest import REPO, fixture_path, fmrc_in_process, start

pytestmark = pytest.mark.long  # started first under xdist (tests/conftest.py)

REFERENCE = "integrator_chains-results-reference-run.json"
DUBINS_CONF = {
    "version": 0, "problem_domain": "dubins_traffic",
    "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 3]},
    "e-agents": [{"type": "fmrc/wander", "name": "agent0"},
                 {"type": "fmrc/blocker", "name": "agent1", "params": {"stop_bounds": [1, 2]}}],
    "duration_bounds": [8, 8], "number_goals_bounds": [2, 2]}


# the tests of the module-scoped site: on one xdist worker (--dist loadgroup), so it is built once
SITE_GROUP = pytest.mark.xdist_group("report_site")


def fmrc(*args, timeout=600, check=True) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "fmrc", *map(str, args)], capture_output=True, text=True,
                         timeout=timeout, cwd=REPO)
    if check:
        assert out.returncode == 0, out.stderr + out.stdout
    return out


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, Path]:
    """Results files of real lockstep sessions: the reference controller of integrator chains on two
    seeds (two controllers of one team), and of Dubins traffic."""
    d = tmp_path_factory.mktemp("results")
    conf = d / "dubins-conf.json"
    conf.write_text(json.dumps(DUBINS_CONF))
    runs = {name: ["integrator-chains", "--trials", 3, "--seed", seed] for name, seed in (("ic-reference", 1),
                                                                                          ("ic-second", 2))}
    runs["dubins"] = ["dubins-traffic", "--trialconf", conf, "--trials", 2, "--seed", 1]
    # the three sessions at once: they mostly wait for each other's steps; each port is taken (its router
    # is up) before the next free one is drawn, so that no two sessions are given the same port
    procs = {}
    try:
        for name, argv in runs.items():
            ep = free_tcp_endpoint()
            procs[name] = start([sys.executable, "-m", "fmrc", "run", *map(str, argv), "--clock", "lockstep",
                                 "--step-budget", "5", "--listen", ep, "--results", str(d / f"{name}.json")],
                                d / f"{name}.log")
            assert wait_for_endpoint(ep, timeout=60), (d / f"{name}.log").read_text()
        for name, proc in procs.items():
            assert proc.wait(timeout=300) == 0, (d / f"{name}.log").read_text()
    finally:
        for proc in procs.values():
            stop_process(proc, grace=5)
    return {"ic-reference": d / "ic-reference.json", "ic-second": d / "ic-second.json",
            "reference-2016": fixture_path(REFERENCE), "dubins": d / "dubins.json"}


def specs(results: dict[str, Path], **replace: Path) -> list[str]:
    r = {**results, **replace}
    # team alpha has two controllers (a team scores its best); one Dubins file under two labels
    return [f"alpha/reference={r['ic-reference']}", f"alpha/second={r['ic-second']}",
            f"fmrbenchmark/2016={r['reference-2016']}", f"drivers/reference={r['dubins']}",
            f"others/same-file={r['dubins']}"]


@pytest.fixture(scope="module")
def site(results, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site") / "site"
    run = fmrc("report", *specs(results), "-o", out)
    assert "0 failed" in run.stdout, run.stdout + run.stderr
    return out


# -- reading pages --------------------------------------------------------------------------
class Page(HTMLParser):
    """Links, ids and tables (rows of cell texts, by table id) of an HTML page."""

    def __init__(self, html: str):
        super().__init__()
        self.links: list[str] = []
        self.ids: set[str] = set()
        self.tables: dict[str, list[list[str]]] = {}
        self.text: list[str] = []
        self._table: str | None = None
        self._row: list[str] | None = None
        self._cell: list[str] | None = None
        self.feed(html)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        for key in ("href", "src"):
            if a.get(key):
                self.links.append(a[key])
        if tag == "table":
            self._table = a.get("id", f"table{len(self.tables)}")
            self.tables[self._table] = []
        elif tag == "tr" and self._table:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[self._table].append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)

    def body(self, table: str) -> list[list[str]]:
        return self.tables[table][1:]  # without the header row


def internal(link: str) -> bool:
    return not urlsplit(link).scheme and not link.startswith("//")


def crawl(index: Path, read=lambda p: p.read_text()) -> dict[Path, Page]:
    """Every page reachable from the index; asserts that every internal link and anchor resolves."""
    root = index.parent.resolve()
    pages: dict[Path, Page] = {}
    todo = [index.resolve()]
    anchors: list[tuple[Path, Path, str]] = []
    while todo:
        path = todo.pop()
        if path in pages:
            continue
        pages[path] = page = Page(read(path))
        for link in page.links:
            assert internal(link), f"{path.relative_to(root)} links outside the site: {link}"
            parts = urlsplit(link)
            target = (path.parent / unquote(parts.path)).resolve() if parts.path else path
            assert target.is_relative_to(root), f"{path.relative_to(root)}: {link} leaves the site"
            assert target.is_file(), f"{path.relative_to(root)}: broken link {link}"
            if parts.fragment:
                anchors.append((path, target, parts.fragment))
            if target.suffix == ".html":
                todo.append(target)
    for path, target, fragment in anchors:
        assert fragment in pages[target].ids, f"{path.relative_to(root)}: no #{fragment} in {target.name}"
    return pages


def check_leaderboards(index: Page, results: dict[str, Path]) -> None:
    """The index's leaderboard rows are `fmrc score --json`'s."""
    ic = json.loads(fmrc_in_process("score", "--json", *specs(results)[:3]))
    assert ic["domain"] == "integrator_chains" and ic["primary"] == "organisers_2016"
    # the 2016 rule is the primary one: its board is fmrc score's list of teams
    rows = index.body("integrator_chains-organisers_2016")
    assert [r[:3] for r in rows] == [[str(i), t["team"], t["best_controller"]] for i, t in enumerate(ic["teams"], 1)]
    assert [float(r[3]) for r in rows] == pytest.approx([t["score"] for t in ic["teams"]], abs=5e-4)
    # weighted: a team's best controller by fmrc score's per-controller weighted totals
    best: dict[str, dict] = {}
    for c in sorted(ic["controllers"], key=lambda c: (-c["score_weighted"], c["team"], c["controller"])):
        best.setdefault(c["team"], c)
    rows = index.body("integrator_chains-weighted")
    assert [r[1:3] for r in rows] == [[c["team"], c["controller"]] for c in best.values()]
    assert [float(r[3]) for r in rows] == pytest.approx([c["score_weighted"] for c in best.values()], abs=5e-4)
    controllers = index.body("integrator_chains-controllers")
    assert [(r[0], r[1], int(r[2])) for r in controllers] == \
        [(c["team"], c["controller"], c["trials"]) for c in ic["controllers"]]
    assert len(ic["teams"]) == 2 and len(ic["controllers"]) == 3  # alpha's two controllers, one row on the board
    # Dubins traffic: every controller's totals are fmrc score's of its file
    dubins = json.loads(fmrc_in_process("score", "--json", results["dubins"]))["totals"]
    for board, key in (("dubins_traffic-score_2016", "score_2016"), ("dubins_traffic-score_weighted", "score_weighted")):
        rows = index.body(board)
        assert sorted(r[1] for r in rows) == ["drivers", "others"]
        assert [float(r[3]) for r in rows] == pytest.approx([dubins[key]] * 2, abs=5e-4)
    for r in index.body("dubins_traffic-controllers"):
        assert (int(r[2]), int(r[3]), int(r[4])) == (dubins["trials"], dubins["started"], dubins["collisions"])
        assert float(r[9]) == pytest.approx(dubins["score_2016"], abs=5e-4)


# -- the site -------------------------------------------------------------------------------
@SITE_GROUP
def test_leaderboards_are_fmrc_scores_and_every_link_of_every_page_resolves(site, results):
    pages = crawl(site / "index.html")
    index = pages[(site / "index.html").resolve()]
    check_leaderboards(index, results)
    names = {p.relative_to(site.resolve()).as_posix() for p in pages}
    # a page per controller and per trial of every file
    for ctl, n in (("integrator_chains/alpha--reference", 3), ("integrator_chains/alpha--second", 3),
                   ("integrator_chains/fmrbenchmark--2016", 4), ("dubins_traffic/drivers--reference", 2),
                   ("dubins_traffic/others--same-file", 2)):
        assert f"{ctl}/index.html" in names
        assert {f"{ctl}/trial-{k}.html" for k in range(n)} <= names
        assert f"{ctl}/trial-{n}.html" not in names
    # the rules used and the curves over problem size are linked from the index
    text = " ".join(index.text)
    assert "rules/integrator_chains-effective.json" in index.links and "rules/dubins_traffic-effective.json" in index.links
    assert json.loads((site / "rules/integrator_chains-effective.json").read_text())["primary"] == "organisers_2016"
    for svg in ("integrator_chains/decision-time.svg", "dubins_traffic/score-by-e-agents.svg",
                "dubins_traffic/score-by-road-size.svg"):
        assert svg in index.links and (site / svg).read_text().lstrip().startswith("<?xml")
    assert "n·m / decision time" in text and "unique goal visits" in text
    # plain HTML and CSS: no script anywhere
    for p in pages:
        assert "<script" not in p.read_text().lower()


@SITE_GROUP
def test_trial_pages_show_verdict_marked_pictures_violations_instance_and_replay(site, results, tmp_path):
    from fmrc.domains.dubins_traffic.replay import entity_paths

    ctl = site / "integrator_chains/fmrbenchmark--2016"
    # the reference's trial 0 starts inside an obstacle; its violations are typed and timed
    p0 = Page((ctl / "trial-0.html").read_text())
    kinds = [r[0] for r in p0.body("violation-list")]
    assert "start_in_obstacle" in kinds and "violated" in " ".join(p0.text)
    pngs = [link for link in p0.links if link.endswith(".png")]
    assert pngs and all((ctl / p).read_bytes()[:4] == b"\x89PNG" for p in pngs)
    assert "rerun integrator_chains/fmrbenchmark--2016/trial-0.rrd" in " ".join(p0.text)
    assert {"/world/path", "/violations"} <= entity_paths(ctl / "trial-0.rrd")
    # the picture is `fmrc stat --traj`'s, with the violations marked on it
    fmrc("stat", fixture_path(REFERENCE), "-t", 0, "--traj", "-o", tmp_path / "stat.png")
    ours = (ctl / "trial-0-y0.png").read_bytes()
    assert ours != (tmp_path / "stat.png").read_bytes()
    # ... and exactly it where there is nothing to mark
    ref = site / "integrator_chains/alpha--reference"
    satisfied = next(k for k in range(3) if "satisfied" in (ref / f"trial-{k}.html").read_text()
                     and "The exact checker found none" in (ref / f"trial-{k}.html").read_text())
    fmrc("stat", ref / "results.json", "-t", satisfied, "--traj", "--state", "0,1",
         "-o", tmp_path / "clean.png")
    assert (ref / f"trial-{satisfied}-y0-1.png").read_bytes() == (tmp_path / "clean.png").read_bytes()
    # the trial the reference wrongly declared unrealizable: no picture, and the page says why
    p3 = " ".join(Page((ctl / "trial-3.html").read_text()).text)
    assert "incorrect unrealizable" in p3 and "no trajectory: declared unrealizable" in p3
    # Dubins traffic: `fmrc plot`'s picture, the criteria, the recording
    d = site / "dubins_traffic/drivers--reference"
    fmrc("plot", results["dubins"], "-o", tmp_path / "plot.png")
    assert (d / "trial-0.png").read_bytes() == (tmp_path / "plot.png").read_bytes()  # trial 0 has no infraction
    dp = " ".join(Page((d / "trial-0.html").read_text()).text)
    assert "1. time to begin" in dp and "rerun dubins_traffic/drivers--reference/trial-0.rrd" in dp
    assert "/world/cars/ego/body" in entity_paths(d / "trial-0.rrd")


def test_dubins_infractions_are_listed_and_marked_on_the_picture(tmp_path):
    from fmrc.results import ResultsWriter

    from .dubins_traffic.test_views_score_agents import simulated_trial

    # an e-agent that breaks the traffic rules: the monitor records its wrong-lane infractions
    trial = simulated_trial(strategies=("wander",), seconds=15, params={"wander": {"rule_breaking": 1.0}})
    assert trial["monitor"]["infractions"]
    results = tmp_path / "breaker.json"
    ResultsWriter(results, {"trialconf": {"problem_domain": "dubins_traffic"}, "seed": 1}).append(trial)
    out = tmp_path / "site"
    fmrc("report", f"t/ref={results}", "-o", out, "--quiet")
    d = out / "dubins_traffic/t--ref"
    page = Page((d / "trial-0.html").read_text())
    kinds = {r[1] for r in page.body("infraction-list")}
    assert kinds and kinds <= {"collision", "lane_departure", "wrong_lane", "off_road"}
    assert len(page.body("infraction-list")) == len(trial["monitor"]["infractions"])
    fmrc("plot", results, "-o", tmp_path / "plot.png")
    assert (d / "trial-0.png").read_bytes() != (tmp_path / "plot.png").read_bytes()  # the marks
    crawl(out / "index.html")


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {p.relative_to(root).as_posix(): (p.stat().st_mtime_ns, p.stat().st_size)
            for p in root.rglob("*") if p.is_file()}


@SITE_GROUP
def test_a_rerun_writes_nothing_and_a_changed_file_redoes_only_its_pages(site, results, tmp_path):
    copy = tmp_path / "site"
    shutil.copytree(site, copy)  # copy2: the copy keeps the files' times
    before = snapshot(copy)
    run = fmrc("report", *specs(results), "-o", copy)
    assert " 0 files written, 0 removed, 0 failed" in run.stdout, run.stdout
    assert snapshot(copy) == before
    # one trial of the second controller loses its decision: it becomes "skipped"
    changed = tmp_path / "in" / results["ic-second"].name
    changed.parent.mkdir()
    data = json.loads(results["ic-second"].read_text())
    k = next(k for k, t in enumerate(data["trials"]) if "decision_time" in t)
    del data["trials"][k]["decision_time"]
    changed.write_text(json.dumps(data))
    run = fmrc("report", *specs(results, **{"ic-second": changed}), "-o", copy)
    assert " 0 failed" in run.stdout, run.stdout
    after = snapshot(copy)
    second = "integrator_chains/alpha--second/"
    its_pages = {f"{second}trial-{k}.html", f"{second}index.html", f"{second}results.json", "index.html",
                 f".fmrc-report/scores/{second[:-1]}.json", ".fmrc-report/manifest.json"}
    assert set(after) == set(before)
    rewritten = {p for p in after if after[p] != before[p]}
    assert its_pages <= rewritten
    # nothing of the other controllers, nor the second controller's other trials, was redone
    trial_k = {p for p in after if p.startswith(f"{second}trial-{k}.") or p.startswith(f"{second}trial-{k}-")}
    assert rewritten <= its_pages | trial_k | {"integrator_chains/decision-time.svg"}, sorted(rewritten)
    assert "skipped" in (copy / second / f"trial-{k}.html").read_text()
    # a file dropped from the command line takes its pages with it
    fmrc("report", *specs(results)[:2], "-o", copy)
    assert not (copy / "dubins_traffic").exists()
    assert not (copy / "integrator_chains/fmrbenchmark--2016/trial-0.html").exists()
    crawl(copy / "index.html")


def test_rules_file_is_copied_and_linked_and_bad_input_gets_a_clear_message(tmp_path):
    rules = tmp_path / "my-rules.json"
    rules.write_text(json.dumps({"primary": "weighted", "weighted": {"wrong_answer": 3.0}}))
    out = tmp_path / "site"
    fmrc("report", f"ref/2016={fixture_path(REFERENCE)}", "--rules", f"integrator_chains={rules}", "-o", out,
         "--quiet")
    index = crawl(out / "index.html")[(out / "index.html").resolve()]
    assert "rules/integrator_chains-my-rules.json" in index.links
    assert (out / "rules/integrator_chains-my-rules.json").read_bytes() == rules.read_bytes()
    assert json.loads((out / "rules/integrator_chains-effective.json").read_text())["weighted"]["wrong_answer"] == 3.0
    assert re.search(r'id="integrator_chains-weighted"[^>]*>\s*<caption>[^<]*<span class="badge">primary',
                     (out / "index.html").read_text())
    assert "−3.0 for a wrong answer" in " ".join(index.text)
    # bad input: a clear message and exit status 2, never a traceback
    torn = tmp_path / "torn.json"
    torn.write_text(fixture_path(REFERENCE).read_text()[:5000])
    for args, words in (([tmp_path / "absent.json"], "cannot read results file"),
                        ([torn], "fmrc mend"),
                        ([fixture_path(REFERENCE), "--rules", tmp_path / "absent-rules.json"], "cannot read rules"),
                        ([fixture_path(REFERENCE), "--rules", fixture_path("dubins_traffic-rnd-square.json")],
                         "unknown field `length`")):
        run = fmrc("report", *args, "-o", tmp_path / "bad", "--quiet", check=False)
        assert run.returncode == 2 and words in run.stderr and "Traceback" not in run.stderr, run.stderr


# -- the build machinery ----------------------------------------------------------------------
def _pid_job(site: Path, name: str) -> int:
    import time

    time.sleep(0.3)
    (site / name).write_text(str(os.getpid()))
    return os.getpid()


def _failing_job(site: Path) -> None:
    raise ValueError("this trial cannot be drawn")


def test_builder_runs_jobs_in_a_pool_reports_failures_and_retries_them(tmp_path):
    from fmrc.report.build import Builder, Job

    jobs = [Job([f"f{i}"], "k", _pid_job, (f"f{i}",)) for i in range(6)] + [Job(["bad"], "k", _failing_job)]
    b = Builder(tmp_path, workers=2, progress=False)
    res = b.run(jobs, "test")
    assert set(res.done) == {f"f{i}" for i in range(6)} and list(res.failed) == ["bad"]
    assert "this trial cannot be drawn" in res.failed["bad"]
    if (os.cpu_count() or 1) > 1:
        assert len(set(res.done.values())) == 2 and os.getpid() not in res.done.values()  # two workers
    b.finish()
    b = Builder(tmp_path, workers=2, progress=False)
    res = b.run(jobs, "test")
    assert res.skipped == 6 and list(res.failed) == ["bad"]  # only the failed job is tried again
    b.finish()


# -- a real browser ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def chromium(tmp_path_factory):
    from fmrc.report.browser import BrowserError, dump_dom, find_chromium

    if find_chromium() is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium; or set FMRC_CHROMIUM)")
    probe = tmp_path_factory.mktemp("probe") / "probe.html"
    probe.write_text("<!DOCTYPE html><title>probe</title><p id=x>fmrc</p>")
    try:
        assert 'id="x"' in dump_dom(probe)
    except BrowserError as exc:
        pytest.skip(f"Chromium cannot start here: {exc}")
    return dump_dom


def not_blank(png: Path) -> None:
    from PIL import Image

    img = Image.open(png).convert("RGB")
    colours = img.getcolors(maxcolors=1 << 20)
    assert colours is not None and len(colours) > 50, f"{png}: {len(colours or [])} colours"
    top = max(c for c, _ in colours)
    assert top < 0.95 * img.width * img.height, f"{png} is one colour"


@SITE_GROUP
def test_in_headless_chromium_the_leaderboard_links_and_pages_render(chromium, site, results, tmp_path):
    from fmrc.report.browser import screenshot

    index = site / "index.html"
    dom = Page(chromium(index))
    check_leaderboards(dom, results)
    # every internal link of every page, each page as Chromium rendered it (rendered a few at a time:
    # each is a browser process of its own)
    htmls = [p.resolve() for p in site.rglob("*.html")]
    with ThreadPoolExecutor(max_workers=4) as pool:
        rendered = dict(zip(htmls, pool.map(chromium, htmls)))
    pages = crawl(index, read=rendered.__getitem__)
    assert len(pages) == 1 + 5 + 3 + 3 + 4 + 2 + 2
    trial = site / "integrator_chains/fmrbenchmark--2016/trial-0.html"
    tdom = pages[trial.resolve()]
    assert "start_in_obstacle" in " ".join(tdom.text) and any(link.endswith(".rrd") for link in tdom.links)
    shots = Path(os.environ.get("FMRC_REPORT_SHOTS", tmp_path))
    for page, name in ((index, "report-index.png"), (trial, "report-trial.png")):
        not_blank(screenshot(page, shots / name))
