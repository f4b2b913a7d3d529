#!/usr/bin/env bash
# Install the Debian (bookworm) packages that tests/check_interfaces_debian.sh needs:
# rosidl 3.3 (C/C++ generators and introspection typesupports), ament_cmake, colcon and
# a C++ toolchain. A no-op (no apt-get update) when everything is already installed.
set -euo pipefail

PACKAGES=(
  # rosidl 3.3: adapter, parser, CLI, C/C++ generators, introspection typesupports
  rosidl-core rosidl-tools python3-rosidl
  # runtime dependencies of rosidl's CLI that Debian's python3-rosidl fails to declare:
  # without them msg2idl dies with "No module named 'catkin_pkg'" / "'em'", and
  # `rosidl generate` with "No module named 'ament_index_python'"
  python3-catkin-pkg python3-empy python3-ament-index
  # build tooling
  ament-cmake python3-ament-xmllint
  colcon python3-colcon-core python3-colcon-ros python3-colcon-cmake python3-colcon-output
  python3-colcon-test-result python3-colcon-package-selection
  python3-colcon-parallel-executor python3-colcon-library-path
  cmake make g++
)

missing=()
for p in "${PACKAGES[@]}"; do
  status=$(dpkg-query -W -f='${db:Status-Abbrev}' "$p" 2>/dev/null || true)
  [[ $status == ii* ]] || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "debian packages: all ${#PACKAGES[@]} already installed"
  exit 0
fi

SUDO=()
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "error: need root or sudo to install: ${missing[*]}" >&2; exit 1; }
  SUDO=(sudo)
fi
command -v apt-get >/dev/null || { echo "error: apt-get not found; this check needs Debian bookworm (or a derivative with its ros2-* packages)" >&2; exit 1; }

echo "debian packages: installing ${#missing[@]} missing: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
  -o Dpkg::Use-Pty=0 "${missing[@]}" >/dev/null
echo "debian packages: installed"
