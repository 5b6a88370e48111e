"""Incremental, parallel generation of the report's files.

Every output of the site is made by a `Job`: a top-level function with
picklable arguments, the files it writes (relative to the site's directory)
and a key, the hash of everything the files depend on (the inputs' bytes, the
rules, the code and templates that make them).  The manifest
(``.fmrc-report/manifest.json``) remembers the key of every job that
succeeded; a job whose key is unchanged and whose files all exist is skipped,
so a rerun on the same inputs writes nothing, and a changed results file
redoes only the jobs whose key it enters.  Files that an earlier build made
and this one no longer does are removed.  Jobs run in a process pool of at
most ``os.cpu_count()`` workers, cheap ones in batches, with a progress bar.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

STATE_DIR = ".fmrc-report"
MANIFEST = f"{STATE_DIR}/manifest.json"
BATCH = 24  # cheap jobs (pages, copies) per pool task: their cost is below a task's round trip


def digest(*parts: Any) -> str:
    """Stable hash of bytes, strings and JSON-able values."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, (bytes, bytearray, memoryview)):
            b = bytes(p)
        elif isinstance(p, str):
            b = p.encode()
        else:
            b = json.dumps(p, sort_keys=True, default=str).encode()
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


_CODE: dict[tuple[str, ...], str] = {}


def code_hash(*packages: str) -> str:
    """Hash of the sources (and templates, styles) of the given fmrc sub-packages or modules:
    a change of the code that makes an output makes it again."""
    if packages not in _CODE:
        root = Path(__file__).resolve().parents[1]
        files: list[Path] = []
        for name in packages:
            p = root.joinpath(*name.split("."))
            if p.is_dir():
                files += sorted(f for f in p.rglob("*") if f.suffix in (".py", ".html", ".css") and f.is_file())
            else:
                files.append(p.with_suffix(".py"))
        _CODE[packages] = digest(*[(str(f.relative_to(root)), f.read_bytes()) for f in files])
    return _CODE[packages]


def write_bytes(path: Path, data: bytes) -> None:
    """Atomic write: an interrupted build never leaves half a file behind."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


@dataclass
class Job:
    outputs: list[str]  # relative to the site's directory; outputs[0] names the job
    key: str
    fn: Callable[..., Any]  # fn(site_dir: Path, *args) -> result (picklable)
    args: tuple = ()
    heavy: bool = True  # pictures and recordings; False: pages and copies, run in batches
    label: str = ""

    @property
    def id(self) -> str:
        return self.outputs[0]


@dataclass
class Outcome:
    done: dict[str, Any] = field(default_factory=dict)  # job id -> result, for the jobs run now
    skipped: int = 0
    failed: dict[str, str] = field(default_factory=dict)  # job id -> error text


def _run_batch(site: str, batch: list[tuple[str, Callable, tuple]]) -> list[tuple[str, bool, Any]]:
    out = []
    for job_id, fn, args in batch:
        try:
            out.append((job_id, True, fn(Path(site), *args)))
        except Exception as exc:  # one bad trial must not stop the others; the caller reports it
            out.append((job_id, False, f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"))
    return out


class Builder:
    """Runs jobs against a site directory, with the manifest of earlier builds."""

    def __init__(self, site: Path, workers: int | None = None, progress: bool = True):
        self.site = Path(site)
        self.workers = max(1, min(workers or os.cpu_count() or 1, os.cpu_count() or 1))
        self.progress = progress
        self.site.mkdir(parents=True, exist_ok=True)
        try:
            self.old: dict[str, dict] = json.loads((self.site / MANIFEST).read_text())["jobs"]
        except (OSError, ValueError, KeyError, TypeError):
            self.old = {}
        self.new: dict[str, dict] = {}
        self.tried: set[str] = set()  # jobs run by this build (their old files may be gone)
        self.written = 0
        self.skipped = 0  # jobs found up to date
        self._pool: ProcessPoolExecutor | None = None

    def up_to_date(self, job: Job) -> bool:
        entry = self.old.get(job.id)
        return (entry is not None and entry.get("key") == job.key and entry.get("outputs") == job.outputs
                and all((self.site / o).exists() for o in job.outputs))

    def run(self, jobs: Iterable[Job], what: str) -> Outcome:
        jobs = list(jobs)
        ids = [j.id for j in jobs]
        if len(set(ids)) != len(ids):
            raise AssertionError("two jobs write the same file")
        result = Outcome()
        todo = []
        for job in jobs:
            if self.up_to_date(job):
                self.new[job.id] = self.old[job.id]
                result.skipped += 1
                self.skipped += 1
            else:
                todo.append(job)
        if not todo:
            return result
        self.tried.update(j.id for j in todo)
        try:
            self._execute(todo, what, result)
        finally:  # a build killed later keeps what this phase made
            self._save({**{k: v for k, v in self.old.items() if k not in self.tried}, **self.new})
        return result

    def _execute(self, todo: list[Job], what: str, result: Outcome) -> None:
        by_id = {j.id: j for j in todo}
        batches = [[j] for j in todo if j.heavy]
        light = [j for j in todo if not j.heavy]
        batches += [light[i: i + BATCH] for i in range(0, len(light), BATCH)]
        with self._bar(what, len(todo)) as advance:
            if self.workers == 1 or len(batches) == 1:
                for batch in batches:
                    for job_id, ok, value in _run_batch(str(self.site), [(j.id, j.fn, j.args) for j in batch]):
                        self._finish(by_id[job_id], ok, value, result)
                        advance()
            else:
                pool = self._executor()
                pending = {pool.submit(_run_batch, str(self.site), [(j.id, j.fn, j.args) for j in b]) for b in batches}
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        for job_id, ok, value in fut.result():
                            self._finish(by_id[job_id], ok, value, result)
                            advance()

    def _finish(self, job: Job, ok: bool, value: Any, result: Outcome) -> None:
        if ok:
            self.new[job.id] = {"key": job.key, "outputs": job.outputs}
            result.done[job.id] = value
            self.written += len(job.outputs)
        else:
            result.failed[job.id] = value

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            # spawn: the parent runs the progress bar's thread, which a fork must not copy
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
        return self._pool

    def _bar(self, what: str, total: int):
        from contextlib import contextmanager

        @contextmanager
        def bar():
            if not self.progress:
                yield lambda: None
                return
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                          console=Console(stderr=True)) as prog:
                task = prog.add_task(what, total=total)
                yield lambda: prog.advance(task)

        return bar()

    def finish(self) -> tuple[int, list[str]]:
        """Remove what earlier builds made and this one did not; write the manifest if it changed.
        Returns (files written, files removed)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        keep = {o for e in self.new.values() for o in e["outputs"]}
        removed = []
        for entry in self.old.values():
            for o in entry.get("outputs", []):
                p = self.site / o
                if o not in keep and p.is_file() and p.resolve().is_relative_to(self.site.resolve()):
                    p.unlink()
                    removed.append(o)
                    for parent in p.parents:  # and the directories it leaves empty
                        if parent == self.site or any(parent.iterdir()):
                            break
                        parent.rmdir()
        self._save(self.new)
        return self.written, removed

    def _save(self, jobs: dict[str, dict]) -> None:
        data = json.dumps({"jobs": dict(sorted(jobs.items()))}, indent=1).encode()
        path = self.site / MANIFEST
        if not path.exists() or path.read_bytes() != data:
            write_bytes(path, data)
