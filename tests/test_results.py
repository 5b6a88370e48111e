"""Results files: reference layout, appends that survive kill -9, and `fmrc mend`."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from fmrc.results import ResultsError, ResultsWriter, load, mend

from .conftest import REPO, fixture_path

WRITER = r"""
import sys
from fmrc.results import ResultsWriter
w = ResultsWriter(sys.argv[1], {"trialconf": {"version": 0}, "seed": 1})
k = 0
while True:
    w.append({"duration": 30, "start_time": [k, 0], "trajectory": [[k, 0, 0.5] + [float(i) for i in range(300)]] * 50})
    print(k, flush=True)
    k += 1
"""


def test_layout_is_the_reference_one_and_valid_after_every_trial(tmp_path):
    path = tmp_path / "r.json"
    w = ResultsWriter(path, {"trialconf": {"version": 0}, "seed": 3})
    assert load(path)["trials"] == []
    for k in range(3):
        w.append({"duration": 30, "start_time": [k, 0]})
        data = load(path)
        assert [t["start_time"][0] for t in data["trials"]] == list(range(k + 1))
    assert data["version"] == 0 and data["seed"] == 3 and len(data["date"]) == 19
    with pytest.raises(ResultsError, match="exists"):
        ResultsWriter(path, {})


def test_reference_results_file_loads():
    data = load(fixture_path("integrator_chains-results-reference-run.json"))
    assert len(data["trials"]) == 4


def test_missing_and_torn_files_get_clear_errors(tmp_path):
    with pytest.raises(ResultsError, match="cannot read"):
        load(tmp_path / "absent.json")
    path = tmp_path / "torn.json"
    w = ResultsWriter(path, {"trialconf": {}})
    w.append({"a": 1})
    w.append({"b": [1, 2, 3]})
    raw = path.read_bytes()
    path.write_bytes(raw[:-12])  # a crash in the middle of the second trial
    with pytest.raises(ResultsError, match="fmrc mend"):
        load(path)
    kept, _ = mend(path)
    assert kept == 1 and load(path)["trials"] == [{"a": 1}]


def test_kill_9_at_any_instant_loses_at_most_the_trial_in_progress(tmp_path):
    rng = random.Random(0)
    for attempt in range(8):
        path = tmp_path / f"k{attempt}.json"
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, cwd=REPO, text=True)
        last = -1
        first = proc.stdout.readline()  # at least one trial is on disk
        last = int(first)
        time.sleep(rng.uniform(0.0, 0.3))
        os.kill(proc.pid, signal.SIGKILL)
        for line in proc.stdout.read().split():
            last = int(line)
        proc.wait()
        try:
            data = load(path)
        except ResultsError:
            kept, _ = mend(path)
            data = load(path)
        # every trial whose append returned is there; at most the one being written is missing
        assert last + 1 <= len(data["trials"]) <= last + 2
        assert [t["start_time"][0] for t in data["trials"]] == list(range(len(data["trials"])))


def test_fmrc_mend_command(tmp_path):
    path = tmp_path / "r.json"
    w = ResultsWriter(path, {"trialconf": {}})
    w.append({"a": 1})
    path.write_bytes(path.read_bytes()[:-3])
    out = subprocess.run([sys.executable, "-m", "fmrc", "mend", str(path)], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert out.returncode == 0 and "kept 1 whole trials" in out.stdout
    assert json.loads(path.read_text())["trials"] == [{"a": 1}]
