<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>agent_driver_map_adapter_node</name>
  <version>0.1.0</version>
  <description>agent_driver node map_adapter (see docs/tools.md).</description>
  <maintainer email="maintainers@agent-driver.dev">agent_driver maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>agent_driver_msgs</depend>

  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
