"""`fmrc bridge ros2`: the command line of the ROS 2 bridge."""

from __future__ import annotations

import argparse
import logging
import sys

from ..bus import BusConfig

ROS_SETUP_HINT = "the ROS 2 bridge runs in the ROS 2 environment: `make ros2`, then .venv-ros2/bin/fmrc bridge ros2"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--domain", default="integrator_chains",
                   help="problem domain whose protocol is bridged (default integrator_chains)")
    p.add_argument("--car", action="append", default=[], metavar="NAME",
                   help="Dubins traffic: the car(s) the ROS controller drives (default ego)")
    p.add_argument("--node-name", default="ros2_bridge", help="the bridge's ROS node and fmrc node name")
    p.add_argument("--executor", choices=("events", "single"), default="events",
                   help="ROS 2 executor: events (the EventsExecutor, the default) or single "
                        "(the SingleThreadedExecutor; tools/bench/ros2_bridge.py compares them)")


def run(args: argparse.Namespace, bus_config: BusConfig) -> int:
    from ..domains import registry

    domain = registry.find(args.domain.replace("-", "_"))
    if domain is None:
        names = ", ".join(d.name for d in registry.domains())
        print(f"fmrc bridge ros2: error: unknown domain {args.domain!r}; domains: {names}", file=sys.stderr)
        return 2
    try:
        import rclpy

        from .bridge import Bridge
    except ImportError as exc:
        print(f"fmrc bridge ros2: error: {exc}; {ROS_SETUP_HINT}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    rclpy.init()
    bridge = Bridge(domain, bus_config, tuple(args.car) or ("ego",), args.node_name, args.executor)
    try:
        bridge.spin()
    finally:
        bridge.close()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
