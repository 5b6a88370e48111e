"""`fmrc plot RESULTS -t N` for Dubins results (the trial asked for, bad N refused) draws what a person
looks for; `fmrc stat RESULTS -t N --rrd OUT` writes a rerun recording of a Dubins trial."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from fmrc.results import ResultsWriter

from ..conftest import REPO
from .test_views_score_agents import simulated_trial

ENV = {**os.environ, "RERUN_ANALYTICS": "false"}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Two played trials; the second's monitor report holds a collision (a recorded report is what
    the picture reads)."""
    first = simulated_trial(seconds=3, ego="still")
    second = simulated_trial(seconds=4, seed=2)
    second["monitor"]["infractions"].append({
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}, "kind": "collision", "cars": ["ego", "a0"],
        "position": {"x": 1.0, "y": 2.0, "z": 0.0}, "detail": "bodies overlap"})
    path = tmp_path_factory.mktemp("pictures") / "results.json"
    writer = ResultsWriter(path, {"problem_domain": "dubins_traffic", "trialconf": {"problem_domain": "dubins_traffic"}})
    writer.append(first)
    writer.append(second)
    return path, second


def fmrc(*argv) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fmrc", *map(str, argv)], capture_output=True, text=True,
                          timeout=60, cwd=REPO, env=ENV)


def test_the_trial_picture_has_a_legend_time_start_end_and_the_infractions(results, tmp_path):
    from fmrc.domains.dubins_traffic.plot import plot_path
    from fmrc.report.marks import before_save

    path, second = results
    seen = {}

    def inspect(fig):
        ax = fig.axes[0]
        seen["legend"] = [t.get_text() for t in ax.get_legend().get_texts()]
        seen["notes"] = [t.get_text() for t in ax.texts]
        seen["colorbar"] = [a.get_ylabel() for a in fig.axes[1:]]
        seen["arrows"] = sum(1 for t in ax.texts if type(t).__name__ == "Annotation" and not t.get_text())

    with before_save(inspect):
        plot_path(path, tmp_path / "t1.png", 1)
    legend = " | ".join(seen["legend"])
    for words in ("ego (controller), coloured by time", "e-agent a0", "e-agent a1", "start",
                  "end: the car's body at 4.0 s", "goal", "collision (where it began)"):
        assert words in legend, legend
    assert "ego's simulated time (s)" in seen["colorbar"]
    start_s = second["trajectory"][0][0] + second["trajectory"][0][1] * 1e-9
    assert any(n.startswith("collision ego/a0 @") and n.endswith(f"{-start_s:.1f}s") for n in seen["notes"])
    from fmrc.domains.dubins_traffic.instance import ProblemInstance

    segments = len(ProblemInstance.from_dict(second["problem_instance"]).rnd.segments)
    assert seen["arrows"] == 2 * segments  # one arrow per lane: every road two-way


def test_fmrc_plot_honours_t_and_refuses_a_bad_trial_number(results, tmp_path):
    from fmrc.config import ConfigError
    from fmrc.domains.dubins_traffic.plot import plot_path
    from fmrc.domains.dubins_traffic.replay import record_results

    path, _ = results
    for bad in (2, -1):
        with pytest.raises(ConfigError, match=r"outside the valid range \[0, 1\]"):
            plot_path(path, tmp_path / "bad.png", bad)
        with pytest.raises(ConfigError, match=r"outside the valid range \[0, 1\]"):
            record_results(path, tmp_path / "bad.rrd", bad)
    out = tmp_path / "t1.png"
    done = fmrc("plot", path, "-t", 1, "-o", out)
    assert done.returncode == 0 and out.read_bytes()[:4] == b"\x89PNG", done.stderr
    for bad in ("2",):
        done = fmrc("plot", path, "-t", bad, "-o", tmp_path / "bad.png")
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert "outside the valid range [0, 1]" in done.stderr
        assert not (tmp_path / "bad.png").exists()


def test_fmrc_stat_writes_a_rerun_recording_of_a_dubins_trial(results, tmp_path):
    from fmrc.domains.dubins_traffic.replay import entity_paths

    path, second = results
    rrd = tmp_path / "trial1.rrd"
    done = fmrc("stat", path, "-t", 1, "--rrd", rrd)
    assert done.returncode == 0, done.stderr
    paths = entity_paths(rrd)
    for car in second["cars"]:
        assert f"/world/cars/{car}/body" in paths and f"/labels/{car}" in paths
    assert {"/world/roads", "/world/infractions", "/infractions"} <= paths
    for argv, words in (((path, "-t", 5, "--rrd", rrd), "outside"),):
        done = fmrc("stat", *argv)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and words in done.stderr, done.stderr
