#!/usr/bin/env bash
# demo.sh [--debug|--release] [--no-netns] [DEMO-OPTIONS...] — the main job.
#
# Builds the executables the demo runs (with the RustDDS fix, launch_scripts/cargo_patched.sh),
# then runs `agent_driver demo`: the seven nodes as separate processes, the bundled
# validation bag (bags/val) replayed in lockstep, the planner's results recorded and
# scored with the paper's metrics next to the baselines. Output in target/demo/.
#
# The build profile is `demo` (Cargo.toml: release optimisation without debug info, only
# the ten executables the demo starts), so the replay runs at release speed; `--release`
# uses the release profile (with debug info), `--debug` the tests' fast-to-build one.
#
# DDS stays inside a private network namespace when this checkout sits beside the
# workplace's ../shared/tools/netns-run (as on the project's machines); on a machine of
# your own it runs plain (or force that with --no-netns). Any further options go to
# `agent_driver demo` (see `agent_driver demo --help`), e.g. `--workers 2`, `--plot`,
# `--reasoner openai --llm-base-url http://127.0.0.1:8080/v1 --llm-model NAME`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
profile=demo
use_netns=auto
demo_args=()
for a in "$@"; do
  case "$a" in
    --release) profile=release ;;
    --debug) profile=dev ;;
    --no-netns) use_netns=0 ;;
    *) demo_args+=("$a") ;;
  esac
done
# the executables `agent_driver demo` starts (the cli, the seven nodes' packages, the
# player and the recorder), nothing else of the workspace
packages=(cli bag_player bag_recorder detection_adapter_node prediction_adapter_node
  occupancy_adapter_node map_adapter_node tool_server memory_service planner_node)
build_flags=(build -q --bins --profile "$profile")
for p in "${packages[@]}"; do build_flags+=(-p "agent_driver_$p"); done
echo "demo: building the executables (profile $profile; the first build takes several minutes)" >&2
start=$SECONDS
"$root/launch_scripts/cargo_patched.sh" "${build_flags[@]}"
echo "demo: built in $((SECONDS - start)) s" >&2
# cargo names the dev profile's directory "debug"
dir=$profile
[ "$profile" = dev ] && dir=debug
bin="$root/target/rustdds-patched/$dir"
cmd=("$bin/agent_driver" demo --bin-dir "$bin" --params-dir "$root/params"
  --bag "$root/bags/val" --out "$root/target/demo" "${demo_args[@]}")
netns_run="$root/../shared/tools/netns-run"
if [ "$use_netns" = auto ]; then
  if [ -x "$netns_run" ]; then use_netns=1; else use_netns=0; fi
fi
if [ "$use_netns" = 1 ]; then
  exec "$netns_run" "${cmd[@]}"
else
  exec "${cmd[@]}"
fi
