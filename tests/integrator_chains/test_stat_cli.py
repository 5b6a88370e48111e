"""`fmrc stat` and `fmrc score` on the reference's real results file, as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ..conftest import REPO, fixture_path


def fmrc(*args, check=True):
    out = subprocess.run([sys.executable, "-m", "fmrc", *map(str, args)], capture_output=True, text=True,
                         cwd=REPO, timeout=120)
    if check:
        assert out.returncode == 0, out.stderr
    return out


@pytest.fixture
def reference():
    return fixture_path("integrator_chains-results-reference-run.json")


def test_summary_and_per_trial_summary(reference):
    out = fmrc("stat", reference).stdout
    assert "number of trials: 4" in out and "seed: (not recorded)" in out
    out = fmrc("stat", reference, "-s").stdout
    assert out.count("trial ") == 4 and "no trajectory included." in out


def test_word_reads_the_output_not_the_input(reference):
    word = json.loads(fmrc("stat", reference, "-t", "0", "--word").stdout)
    # trial 0: y = x[0] = -7.02 lies in goal_0 and obstacle_0; the input column (4.58) would say
    # goal_0 and obstacle_1, as the reference's tdstat did
    assert word[0] == ["goal_0", "obstacle_0"]
    norep = json.loads(fmrc("stat", reference, "-t", "0", "--wordmodrep").stdout)
    assert len(norep) < len(word) and all(a != b for a, b in zip(norep, norep[1:]))


def test_unrealizable_trial_is_reported_not_a_crash(reference):
    out = fmrc("stat", reference, "-t", "2", "--traj", check=False)
    assert out.returncode == 1 and "has no trajectory (declared unrealizable)" in out.stderr
    report = json.loads(fmrc("stat", reference, "-t", "2", "--checksat").stdout)
    assert report["satisfied"] is False
    assert fmrc("stat", reference, "-t", "9", check=False).returncode == 2


def test_checksat_finds_the_start_inside_obstacle_0(reference):
    report = json.loads(fmrc("stat", reference, "-t", "0", "--checksat").stdout)
    kinds = {(v["kind"], v.get("region")) for v in report["violations"]}
    assert ("start_in_obstacle", "obstacle_0") in kinds and report["safe"] is False


def test_checksat_prints_validity_and_the_state_mismatch(reference):
    report = json.loads(fmrc("stat", reference, "-t", "1", "--checksat").stdout)
    # the reference integrates with forward Euler and prints 6 digits: far from the exact ZOH,
    # yet every row is the successor of the previous one under its own integrator
    assert report["valid"] is True and report["max_state_mismatch"] > 1e-4
    assert report["state_tolerance"] == {"atol": 1e-9, "rtol": 1e-5}


def test_plots_are_png_files(reference, tmp_path):
    out = fmrc("stat", reference, "-t", "1", "--traj", "-o", tmp_path / "traj.png").stdout.split()
    assert out == [str(tmp_path / "traj.png")]
    data = (tmp_path / "traj.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    fmrc("stat", reference, "-t", "0", "--time", "--state", "0,1,2", "--input", "*", "-o", tmp_path / "t.png")
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
    bad = fmrc("stat", reference, "-t", "0", "--time", "--state", "7", check=False)
    assert bad.returncode == 2 and "outside [0, 2]" in bad.stderr


def test_rerun_recording_holds_the_logged_entities(reference, tmp_path):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "trial1.rrd"
    fmrc("stat", reference, "-t", "1", "--rrd", rrd)
    entities = {}
    for chunk in RrdReader(str(rrd)).stream():
        entities[str(chunk.entity_path)] = entities.get(str(chunk.entity_path), 0) + chunk.num_rows
    for path in ("/world/goals/goal_0", "/world/goals/goal_3", "/world/path", "/world/output", "/labels",
                 "/output/y0", "/input/u1"):
        assert path in entities, sorted(entities)
    assert entities["/world/output"] == 377  # the initial state and the 376 rows of trial 1


def test_score_command_tables_and_json(reference):
    out = fmrc("score", f"ref/example={reference}", "--trials").stdout
    assert "leaderboard" in out and "start_in_obstacle" in out and "incorrect_unrealizable" in out
    report = json.loads(fmrc("score", f"ref/example={reference}", "--json").stdout)
    assert report["domain"] == "integrator_chains" and report["teams"][0]["team"] == "ref"
    assert report["teams"][0]["score"] == pytest.approx(sum(t["score_2016"] for t in report["trials"]))
