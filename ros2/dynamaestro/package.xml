<?xml version="1.0"?>
<package format="3">
  <name>dynamaestro</name>
  <version>0.1.0</version>
  <description>The 2016 fmrbenchmark's dynamaestro interfaces (Vector, VectorStamped, LabelStamped, ProblemInstanceJSON, DMMode, MMode) for ROS 2, used by fmrc's ROS 2 bridge</description>
  <maintainer email="fmrc@example.org">fmrc</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <depend>builtin_interfaces</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
