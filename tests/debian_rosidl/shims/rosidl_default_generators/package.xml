<?xml version="1.0"?>
<package format="3">
  <name>rosidl_default_generators</name>
  <version>0.0.0</version>
  <description>CI stand-in: the rosidl generators Debian bookworm ships (C, C++, C/C++ introspection typesupports).</description>
  <maintainer email="maintainers@agent-driver.dev">agent_driver maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
