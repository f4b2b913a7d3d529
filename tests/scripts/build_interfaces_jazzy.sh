#!/usr/bin/env bash
# Builds our ROS 2 interface packages against the PyPI Jazzy wheels in <repo>/.venv,
# so real rclpy can publish, subscribe and call them:
#   msgs/vendor/autoware_perception_msgs, msgs/vendor/autoware_planning_msgs,
#   msgs/agent_driver_msgs
# into the merged prefix <repo>/build/ros_install (tests/env.sh puts it on the paths).
# The standard packages (std_msgs, geometry_msgs, ...) come from the wheels themselves.
# Only the C generators and typesupports are built (generator_c/py, typesupport_c,
# fastrtps_c, introspection_c): that is all rclpy loads, and skipping the C++ ones cuts
# the build time by about three. Set AGENT_DRIVER_ROSIDL_CPP=1 to build the C++ ones too.
# Skips everything when the inputs (package sources, this script, the installed
# requirements) are unchanged since the last successful build. Run by tests/setup_env.sh.
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
venv="$repo/.venv"
build="$repo/build/ros_build"
inst="$repo/build/ros_install"
pkgs=(msgs/vendor/autoware_perception_msgs msgs/vendor/autoware_planning_msgs msgs/agent_driver_msgs)

log() { printf 'build_interfaces_jazzy: %s\n' "$*" >&2; }

if [ ! -x "$venv/bin/python3" ] || [ ! -f "$venv/.agent_driver_requirements.sha256" ]; then
  log "no test venv at $venv; run tests/setup_env.sh first"
  exit 1
fi

# Toolchain = which wheels are installed + this script; sources = the package files.
# A toolchain change wipes the build trees; a source change rebuilds incrementally.
cpp=${AGENT_DRIVER_ROSIDL_CPP:-0}
toolchain=$( (cat "$venv/.agent_driver_requirements.sha256" "${BASH_SOURCE[0]}"; echo "cpp=$cpp") \
  | sha256sum | cut -d' ' -f1)
sources=$(cd "$repo" && find "${pkgs[@]}" -type f -print0 | LC_ALL=C sort -z \
  | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)
stamp="$inst/.agent_driver_build.stamp"
if [ "$(cat "$stamp" 2>/dev/null || true)" = "$toolchain $sources" ]; then
  log "inputs unchanged, build skipped ($inst)"
  exit 0
fi
if [ "$(cut -d' ' -f1 "$build/.toolchain" 2>/dev/null || true)" != "$toolchain" ]; then
  rm -rf "$build"
fi
mkdir -p "$build"
printf '%s\n' "$toolchain" > "$build/.toolchain"
# Install afresh, so files of deleted messages do not linger in the prefix.
rm -rf "$inst"
mkdir -p "$inst"

jobs=$(nproc 2>/dev/null || echo 2)
extra=()
if [ "$cpp" != 1 ]; then
  # Runs right after project(): registers the rosidl generators early (their package
  # configs guard against a second inclusion, so the later find_package() calls add
  # nothing), then drops the C++ ones from rosidl's extension list.
  cat > "$build/c_only_generators.cmake" <<'CMAKE'
find_package(ament_cmake_core REQUIRED)
find_package(rosidl_default_generators REQUIRED)
list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces EXCLUDE REGEX
  "^rosidl_(generator_cpp|typesupport_cpp|typesupport_fastrtps_cpp|typesupport_introspection_cpp):")
CMAKE
  extra+=("-DCMAKE_PROJECT_INCLUDE=$build/c_only_generators.cmake")
fi
# Only the venv and our prefix are visible to the build: a sourced ROS installation on
# the host (AMENT_PREFIX_PATH, PYTHONPATH, ...) must not mix its packages in.
# AMENT_PREFIX_PATH is required: rosidl finds the typesupports through the ament index.
run() {
  env -u PYTHONPATH -u LD_LIBRARY_PATH -u COLCON_PREFIX_PATH -u ROS_DISTRO \
    AMENT_PREFIX_PATH="$inst:$venv" CMAKE_PREFIX_PATH="$inst:$venv" PATH="$venv/bin:$PATH" "$@"
}
for p in "${pkgs[@]}"; do
  name=$(basename "$p")
  log "building $name"
  start=$SECONDS
  run cmake -S "$repo/$p" -B "$build/$name" --log-level=WARNING \
    -DCMAKE_INSTALL_PREFIX="$inst" -DPython3_EXECUTABLE="$venv/bin/python3" \
    -DBUILD_TESTING=OFF "${extra[@]}" > "$build/$name.configure.log" 2>&1 \
    || { cat "$build/$name.configure.log" >&2; log "configure of $name failed"; exit 1; }
  run cmake --build "$build/$name" -j "$jobs" > "$build/$name.build.log" 2>&1 \
    || { tail -n 60 "$build/$name.build.log" >&2; log "build of $name failed (full log: $build/$name.build.log)"; exit 1; }
  run cmake --install "$build/$name" > "$build/$name.install.log" 2>&1 \
    || { cat "$build/$name.install.log" >&2; log "install of $name failed"; exit 1; }
  log "built $name in $((SECONDS - start)) s"
done
printf '%s %s\n' "$toolchain" "$sources" > "$stamp"
log "installed into $inst"
