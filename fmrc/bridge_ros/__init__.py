"""The ROS 2 bridge: ordinary rclpy nodes play fmrc trials through it (`fmrc bridge ros2`).

The only package of fmrc that imports rclpy and ROS message types; nothing else depends on it.
Generated from the domains' protocol tables (fmrc/domains/*/protocol.py): see bridge.py.
"""
