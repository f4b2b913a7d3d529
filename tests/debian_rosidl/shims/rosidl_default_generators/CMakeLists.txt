# Debian has no rosidl_default_generators; a package that finds it gets the generators
# Debian does ship. Python bindings and the FastRTPS typesupports are not in Debian.
cmake_minimum_required(VERSION 3.10)
project(rosidl_default_generators NONE)
find_package(ament_cmake REQUIRED)
ament_export_dependencies(
  rosidl_cmake
  rosidl_generator_c
  rosidl_generator_cpp
  rosidl_typesupport_introspection_c
  rosidl_typesupport_introspection_cpp)
ament_package()
