# Debian has no rosidl_default_runtime; this exports the runtime pieces Debian ships.
cmake_minimum_required(VERSION 3.10)
project(rosidl_default_runtime NONE)
find_package(ament_cmake REQUIRED)
ament_export_dependencies(
  rosidl_runtime_c
  rosidl_runtime_cpp
  rosidl_typesupport_introspection_c
  rosidl_typesupport_introspection_cpp)
ament_package()
