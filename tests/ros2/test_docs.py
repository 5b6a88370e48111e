"""docs/protocol.md names the ROS 2 name and type of every key a controller sends or receives, as the
bridge makes them (runs without ROS 2: the bridge's type table imports no rclpy)."""

from __future__ import annotations

import pytest

from fmrc.bridge_ros.types import ROS_TYPES, ros_table, ros_type_name
from fmrc.domains import registry

from ..test_protocol_doc import section


@pytest.mark.parametrize("domain", registry.domains(), ids=lambda d: d.name)
def test_each_domain_section_has_the_ros2_table_generated_from_its_protocol(domain):
    table = ros_table(domain.protocol)
    assert table in section(domain.name), (
        f"the {domain.title} section of docs/protocol.md must contain this table (fmrc.bridge_ros.types.ros_table):\n"
        f"{table}")


def test_the_reference_types_where_the_reference_used_them():
    by_key = {(d.name, e.key): ros_type_name(e) for d in registry.domains() for e in d.protocol
              if "controller" in e.senders or "controller" in e.receivers}  # what the bridge carries
    assert by_key["integrator_chains", "state"] == by_key["integrator_chains", "input"] == "dynamaestro/msg/VectorStamped"
    assert by_key["integrator_chains", "dynamaestro/mode"] == "dynamaestro/srv/DMMode"
    assert by_key["dubins_traffic", "dubins_traffic_maestro/mode"] == "dynamaestro/srv/MMode"
    assert by_key["dubins_traffic", "<car>/mobile_base/commands/velocity"] == "geometry_msgs/msg/Twist"
    assert by_key["dubins_traffic", "ego/odom"] == "nav_msgs/msg/Odometry"
    assert by_key["integrator_chains", "clock"] == "rosgraph_msgs/msg/Clock"
    assert by_key["cart_clearing", "joint_states"] == "sensor_msgs/msg/JointState"
    assert by_key["cart_clearing", "arm_controller/commands"] == "std_msgs/msg/Float64MultiArray"
    assert {by_key["cart_clearing", k] for k in ("end_effector/grasp", "end_effector/release", "cart_station/ready",
                                                  "cart_station/done")} == {"std_srvs/srv/Trigger"}
    assert len(set(ROS_TYPES.values())) == len(ROS_TYPES)


def test_a_service_without_a_ros_service_type_is_refused_with_its_key():
    """A request and a reply cannot travel as JSON text in one std_msgs/String: a new domain's service
    that names no srv type fails with a message naming the key, not deep inside rclpy."""
    from fmrc.domains.cart_clearing.messages import PartnerTake, TriggerReply
    from fmrc.domains.spec import ProtocolEntry

    entry = ProtocolEntry("probe/take", PartnerTake, ("controller",), ("runner",), "a service", reply=TriggerReply,
                          service=True)
    with pytest.raises(ValueError, match="probe/take: no ROS 2 service type"):
        ros_type_name(entry)


def test_only_the_bridge_and_the_example_ros_nodes_import_rclpy():
    """Nothing else in fmrc depends on ROS 2: the main install and its tests work without it."""
    from ..conftest import REPO

    allowed = (REPO / "fmrc" / "bridge_ros", REPO / "fmrc" / "controllers" / "ros2")
    importers = [p for p in (REPO / "fmrc").rglob("*.py")
                 if any(line.lstrip().startswith(("import rclpy", "from rclpy")) for line in p.read_text().splitlines())]
    assert importers and all(p.parent in allowed for p in importers), importers
    # the CLI reaches the bridge lazily: its module imports no rclpy at the top
    assert "rclpy" not in (REPO / "fmrc" / "bridge_ros" / "app.py").read_text().split("def run")[0]
