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
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import msgspec

_TAIL = b"\n]}\n"
_TRIALS_OPEN = b'"trials": ['
_encoder = msgspec.json.Encoder()


class ResultsError(ValueError):
    pass


def utc_date() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S")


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
        data = _encoder.encode(trial)
        with open(self.path, "r+b") as f:
            f.seek(-len(_TAIL), os.SEEK_END)
            f.write((b",\n" if self.count else b"\n") + data + _TAIL)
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
