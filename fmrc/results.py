"""Results files: the reference's JSON format, written so that a crash loses at most one trial.

Layout: ``{"version": 0, "date": ..., "trialconf": ..., <fmrc keys>, "trials": [`` then
one trial per line-group, then ``]}``.  Each finished trial is appended in place
(the closing ``]}`` is overwritten and rewritten after it) and fsync'ed, so the
file on disk is valid JSON after every trial.  A ``kill -9`` during the few
microseconds of a write can leave a torn tail; ``fmrc mend FILE`` (``mend``
below) cuts it back to the last whole trial.  Shared by every domain.
"""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

_TAIL = b"\n]}\n"
_TRIALS_OPEN = b'"trials": ['
_encoder = msgspec.json.Encoder()


class ResultsError(ValueError):
    pass


class Trajectory:
    """Rows ``[sec, nsec, *values]`` of a trial, kept compact while the trial runs.

    A Python list of floats costs 32 bytes a number and is tracked by the garbage
    collector, whose passes over long trials show up as step-timing spikes; here
    a row is one float array (8 bytes a number, not tracked).  Rows are turned
    into lists only when read or written.
    """

    def __init__(self) -> None:
        self._stamps: list[tuple[int, int]] = []
        self._values: list[np.ndarray] = []

    def append(self, sec: int, nsec: int, values: np.ndarray) -> None:
        self._stamps.append((sec, nsec))
        self._values.append(np.array(values, dtype=float))

    def __len__(self) -> int:
        return len(self._stamps)

    def __getitem__(self, i: int) -> list:
        sec, nsec = self._stamps[i]
        return [sec, nsec, *self._values[i].tolist()]

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def __eq__(self, other: object) -> bool:
        return list(self) == list(other) if isinstance(other, (list, Trajectory)) else NotImplemented

    def encode_chunks(self, rows_per_chunk: int = 256):
        """The JSON list of rows, in pieces, so a long trial is never one huge bytes object."""
        yield b"["
        for start in range(0, len(self), rows_per_chunk):
            rows = (self[i] for i in range(start, min(start + rows_per_chunk, len(self))))
            yield (b",\n" if start else b"") + b",\n".join(_encoder.encode(r) for r in rows)
        yield b"]"


def trajectory_rows(trial: dict[str, Any], width: int) -> np.ndarray:
    """A recorded trial's rows ``[sec, nsec, *values]`` as floats (T, width); (0, width) when it has none."""
    return np.asarray(list(trial.get("trajectory") or []), dtype=float).reshape(-1, width)


def row_stamps_ns(trial: dict[str, Any]) -> list[int]:
    """The exact stamps (ns) of a recorded trial's rows (floats would round them)."""
    return [int(row[0]) * 1_000_000_000 + int(row[1]) for row in trial.get("trajectory") or []]


def _encode_trial(trial: dict[str, Any]):
    """JSON of a trial in pieces; Trajectory values are written a few rows at a time."""
    lazy = {k: v for k, v in trial.items() if isinstance(v, Trajectory)}
    plain = {k: (f"\0{k}\0" if k in lazy else v) for k, v in trial.items()}
    data = _encoder.encode(plain)
    for k, traj in lazy.items():
        before, _, data = data.partition(_encoder.encode(f"\0{k}\0"))
        yield before
        yield from traj.encode_chunks()
    yield data


def utc_date() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S")


class ResultsWriter:
    def __init__(self, path: str | Path, header: dict[str, Any], overwrite: bool = False):
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise ResultsError(f"results file {self.path} exists; choose another --results or remove it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        head = {"version": 0, "date": utc_date(), **header}
        head.pop("trials", None)
        body = json.dumps(head, allow_nan=False)[:-1].encode()  # drop the closing brace
        if len(head) > 0:
            body += b", "
        self.count = 0
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "wb") as f:
            f.write(body + _TRIALS_OPEN + _TAIL)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        _fsync_dir(self.path.parent)

    def append(self, trial: dict[str, Any]) -> None:
        with open(self.path, "r+b") as f:
            f.seek(-len(_TAIL), os.SEEK_END)
            f.write(b",\n" if self.count else b"\n")
            for chunk in _encode_trial(trial):
                f.write(chunk)
            f.write(_TAIL)
            f.truncate()
            f.flush()
            os.fsync(f.fileno())
        self.count += 1


def load(path: str | Path) -> dict[str, Any]:
    """Read a results file (the reference's or fmrc's); a torn one gets a clear error."""
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ResultsError(f"cannot read results file {path}: {exc.strerror}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ResultsError(f"results file {path} is not valid JSON ({exc}); if a run was killed, "
                           f"`fmrc mend {path}` keeps every whole trial") from None
    if not isinstance(data, dict) or not isinstance(data.get("trials"), list):
        raise ResultsError(f"results file {path} has no list of trials")
    return data


def mend(path: str | Path) -> tuple[int, int]:
    """Cut a torn results file back to its last whole trial. Returns (trials kept, bytes dropped)."""
    path = Path(path)
    raw = path.read_bytes()
    start = raw.find(_TRIALS_OPEN)
    if start < 0:
        raise ResultsError(f"{path}: no trials list found; the header itself is damaged")
    text = raw.decode("utf-8", "replace")
    pos = len(raw[: start + len(_TRIALS_OPEN)].decode("utf-8", "replace"))
    decoder = json.JSONDecoder()
    trials = []
    while True:
        while pos < len(text) and text[pos] in " \t\r\n,":
            pos += 1
        if pos >= len(text) or text[pos] != "{":
            break
        try:
            obj, end = decoder.raw_decode(text, pos)
        except json.JSONDecodeError:
            break
        trials.append(text[pos:end])
        pos = end
    header = text[: len(raw[: start + len(_TRIALS_OPEN)].decode("utf-8", "replace"))]
    fixed = (header + ("\n" if trials else "") + ",\n".join(trials)).encode() + _TAIL
    json.loads(fixed)  # never write something unreadable
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(fixed)
    os.replace(tmp, path)
    return len(trials), max(0, len(raw) - len(fixed))


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
