#!/usr/bin/env bash
# closed_loop.sh [--debug|--release] [--no-netns] [CLOSED-LOOP-OPTIONS...] — drive the
# graph in highway-env.
#
# Sets up the Python side (tests/setup_env.sh: a venv with rclpy, highway-env and our
# interface packages; reused while its requirements are unchanged), builds the executables
# the graph runs (profile `demo`, as launch_scripts/demo.sh), then runs `agent_driver
# closed-loop` with that venv's python driving nodes/highway_env_bridge. Output in
# target/closed_loop/. DDS stays inside ../shared/tools/netns-run when it is there.
# Options go to `agent_driver closed-loop` (`--help`), e.g.
#   launch_scripts/closed_loop.sh --seeds 5838,2421,7294 --steps 30 --variants planner,idm_mobil
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
profile=demo
use_netns=auto
args=()
for a in "$@"; do
  case "$a" in
    --release) profile=release ;;
    --debug) profile=dev ;;
    --no-netns) use_netns=0 ;;
    *) args+=("$a") ;;
  esac
done
"$root/tests/setup_env.sh" >&2
# shellcheck disable=SC1091
. "$root/tests/env.sh"
packages=(cli detection_adapter_node prediction_adapter_node occupancy_adapter_node
  map_adapter_node tool_server memory_service planner_node)
build_flags=(build -q --bins --profile "$profile")
for p in "${packages[@]}"; do build_flags+=(-p "agent_driver_$p"); done
echo "closed_loop: building the executables (profile $profile)" >&2
"$root/launch_scripts/cargo_patched.sh" "${build_flags[@]}"
dir=$profile
[ "$profile" = dev ] && dir=debug
bin="$root/target/rustdds-patched/$dir"
cmd=("$bin/agent_driver" closed-loop --bin-dir "$bin" --params-dir "$root/params"
  --python "$AGENT_DRIVER_PYTHON" --bridge "$root/nodes/highway_env_bridge/bin/highway_env_bridge")
case " ${args[*]:-} " in
  *" --out "*|*" --out="*) ;;
  *) cmd+=(--out "$root/target/closed_loop") ;;
esac
cmd+=("${args[@]}")
netns_run="$root/../shared/tools/netns-run"
if [ "$use_netns" = auto ]; then
  if [ -x "$netns_run" ]; then use_netns=1; else use_netns=0; fi
fi
cd "$root"
if [ "$use_netns" = 1 ]; then
  exec "$netns_run" "${cmd[@]}"
else
  exec "${cmd[@]}"
fi
