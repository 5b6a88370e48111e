"""Reference controller of Dubins traffic: the pure driving policy on the controller SDK.

The driving (route, lanes, safety, overtaking, right of way) is
`fmrc.controllers.dubins_traffic.driving.DrivingPolicy`, one per trial; the bus side
(READY/START, the instance, `ego/odom`, the pose tracker's key, one command per odometry
message, the end of each trial) is `fmrc.domains.dubins_traffic.client.DubinsClient`.
It uses nothing but the public protocol, no organiser-only key.
"""

from __future__ import annotations

import sys

from fmrc.controllers.dubins_traffic.driving import DrivingPolicy
from fmrc.domains.dubins_traffic.client import DubinsClient
from fmrc.launch import controller_main


def main(argv: list[str] | None = None) -> int:
    return controller_main("dubins_reference_controller",
                           lambda bus, args: DubinsClient(bus, DrivingPolicy).run(args.trials),
                           description=__doc__.split("\n")[0], argv=argv)


if __name__ == "__main__":
    sys.exit(main())
