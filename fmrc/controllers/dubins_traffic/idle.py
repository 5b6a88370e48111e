"""The least a Dubins-traffic controller can be: it answers every state at once with (0, 0).

The ego car stands where it was spawned; everything else is the controller SDK
(`fmrc.domains.dubins_traffic.client.DubinsClient`: READY/START, `ego/odom`, one command per
odometry message).  It measures the framework (lockstep steps per second, what a session costs
besides the competitor's own policy) and gives a session whose ego does not depend on what the
pose tracker reports, hence reproduces exactly.
"""

from __future__ import annotations

import sys

import numpy as np

from fmrc.domains.dubins_traffic.client import DubinsClient
from fmrc.domains.dubins_traffic.instance import ProblemInstance
from fmrc.launch import controller_main


class StandStill:
    def __init__(self, instance: ProblemInstance) -> None:
        self.instance = instance

    def act(self, t: float, pose: np.ndarray, others: dict[str, np.ndarray]) -> tuple[float, float]:
        return 0.0, 0.0


def main(argv: list[str] | None = None) -> int:
    return controller_main("dubins_idle_controller", lambda bus, args: DubinsClient(bus, StandStill).run(args.trials),
                           description=__doc__.split("\n")[0], argv=argv)


if __name__ == "__main__":
    sys.exit(main())
