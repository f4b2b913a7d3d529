#!/usr/bin/env bash
# demo.sh — the main job. Does all set-up on a fresh machine, then runs the graph.
#
# Until the planner graph exists this is a smoke run of the probe graph: our Rust
# graph_probe node and a real rclpy node (ROS 2 Jazzy, rmw_fastrtps_cpp) exchange
# messages, a service call and a parameter change over DDS. On these machines DDS runs
# inside a private network namespace (../shared/tools/netns-run); pass --no-netns on a
# machine of your own.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
use_netns=1
[ "${1:-}" = "--no-netns" ] && use_netns=0
"$root/tests/setup_env.sh"
"$root/launch_scripts/cargo_patched.sh" build -q -p agent_driver_graph_probe
# shellcheck disable=SC1091
. "$root/tests/env.sh"
export AGENT_DRIVER_BIN_DIR="$root/target/rustdds-patched/debug"
cmd=("$root/.venv/bin/python3" "$root/launch_scripts/probe_demo.py")
if [ $use_netns -eq 1 ]; then
  exec "$root/../shared/tools/netns-run" "${cmd[@]}"
else
  exec "${cmd[@]}"
fi
