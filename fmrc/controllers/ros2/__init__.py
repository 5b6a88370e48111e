"""Example ROS 2 controllers: ordinary rclpy nodes that play fmrc trials through `fmrc bridge ros2`.
They import rclpy and the dynamaestro interfaces only (run them with .venv-ros2/bin/python)."""
