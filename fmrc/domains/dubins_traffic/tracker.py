"""Pose tracker emulator (pure core; its node: ``tracker_node``): what an overhead camera would tell the ego car.

From the true states it measures, at ``rate`` Hz of simulated time, the ego
car's pose and the poses of the other cars within the instance's sensing
radius, adds Gaussian noise (``noise_xy`` m, ``noise_theta`` rad), loses a
whole measurement with probability ``dropout``, and publishes each one
``latency`` simulated seconds after it was taken (its stamp stays the time it
was taken).  Everything is driven by the states' stamps, so it behaves the
same under both clocks, and it is seeded, so a trial replays identically.
"""

from __future__ import annotations

import json
import zlib
from collections import deque
from dataclasses import dataclass

import numpy as np

from ...msgs import Header, Time
from .instance import EGO
from .messages import ModelStates, Pose, TrackedPoses, pose_msgs


@dataclass(frozen=True)
class TrackerConfig:
    rate: float = 20.0
    noise_xy: float = 0.0
    noise_theta: float = 0.0
    latency: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.rate <= 0 or min(self.noise_xy, self.noise_theta, self.latency) < 0 or not 0 <= self.dropout < 1:
            raise ValueError(f"bad tracker configuration {self}")


class TrackerCore:
    @classmethod
    def for_trial(cls, problemjson: str, config: TrackerConfig) -> TrackerCore:
        """The tracker of the trial whose instance was published as `problemjson` (seeded by it)."""
        radius = json.loads(problemjson).get("sensing_radius", 3.0)
        return cls(float(radius), config, zlib.crc32(problemjson.encode()))

    def __init__(self, sensing_radius: float, config: TrackerConfig, seed: int) -> None:
        self.radius, self.config = sensing_radius, config
        self.rng = np.random.default_rng(seed)
        self._next_ns: int | None = None
        self._queue: deque[tuple[int, TrackedPoses]] = deque()
        self.measured = self.dropped = 0

    def observe(self, stamp_ns: int, names: list[str], poses: np.ndarray) -> list[TrackedPoses]:
        """Measurements due for publication at this state (oldest first)."""
        return self._observe(stamp_ns, names, poses, None)

    def observe_states(self, msg: ModelStates) -> list[TrackedPoses]:
        """`observe` of a state as published (the poses as its receivers decode them)."""
        rows = msg.rows()
        return self._observe(msg.header.stamp.to_ns(), list(msg.name), None, rows)

    def _observe(self, stamp_ns: int, names: list[str], poses: np.ndarray | None,
                 rows: list[tuple[float, float, float]] | None) -> list[TrackedPoses]:
        """`observe` of `poses`, or of `rows` (their plain floats: numpy only where the noise needs it)."""
        c = self.config
        if EGO in names and (self._next_ns is None or stamp_ns >= self._next_ns):
            self._next_ns = (stamp_ns if self._next_ns is None else self._next_ns) + round(1e9 / c.rate)
            self._next_ns = max(self._next_ns, stamp_ns + 1)
            if self.rng.random() < c.dropout:
                self.dropped += 1
            else:
                self.measured += 1
                if poses is None:
                    poses = np.array(rows)
                first: dict[str, int] = {}
                for i, n in enumerate(names):
                    first.setdefault(n, i)
                ego = poses[first[EGO]]
                near = (np.hypot(poses[:, 0] - ego[0], poses[:, 1] - ego[1]) <= self.radius).tolist()
                keep = [EGO] + [n for n, v in zip(names, near, strict=True) if v and n != EGO]
                idx = [first[n] for n in keep]
                if c.noise_xy or c.noise_theta:
                    measured = poses[idx].copy()
                    measured[:, :2] += self.rng.normal(0.0, c.noise_xy, (len(idx), 2)) if c.noise_xy else 0.0
                    measured[:, 2] += self.rng.normal(0.0, c.noise_theta, len(idx)) if c.noise_theta else 0.0
                    pose = pose_msgs(measured)
                else:  # exact: "+ 0.0" as the noise's addition does it (it turns -0.0 into 0.0)
                    picked = poses[idx].tolist() if rows is None else [rows[i] for i in idx]
                    pose = [Pose.planar(x + 0.0, y + 0.0, t + 0.0) for x, y, t in picked]
                msg = TrackedPoses(Header(Time.from_ns(stamp_ns)), keep, pose)
                self._queue.append((stamp_ns + round(c.latency * 1e9), msg))
        out = []
        while self._queue and self._queue[0][0] <= stamp_ns:
            out.append(self._queue.popleft()[1])
        return out
