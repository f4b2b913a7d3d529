#!/usr/bin/env bash
# tests/bench/run_bench.sh — figures (not tests) for tool_server and memory_service over DDS,
# release build, inside ../shared/tools/netns-run (loopback only):
#   - CallTool round trip (p50 / p99 per function) on a ring of 25 full world frames,
#     and tool_server's resident memory (RSS) holding them;
#   - memory_service start-up (store load) time and RSS with 25k records with texts,
#     and the QueryMemory round trip.
#
#   tests/bench/run_bench.sh [--calls N] [--records N] [--no-build]
#
# Prints the machine (cores, load) first; figures go in docs/tools.md and docs/memory.md.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
calls=300
records=25000
build=1
inner=0
while [ $# -gt 0 ]; do
  case "$1" in
    --calls) calls=$2; shift 2 ;;
    --records) records=$2; shift 2 ;;
    --no-build) build=0; shift ;;
    --inner) inner=1; shift ;;
    *) echo "usage: $0 [--calls N] [--records N] [--no-build]" >&2; exit 2 ;;
  esac
done
rel="$repo/target/rustdds-patched/release"

if [ $inner -eq 0 ]; then
  if [ $build -eq 1 ]; then
    "$repo/launch_scripts/cargo_patched.sh" build --release -q \
      -p agent_driver_tool_server -p agent_driver_memory_service --bins --examples
  fi
  netns_run=$(cd "$repo/../shared/tools" && pwd)/netns-run
  exec "$netns_run" "$0" --inner --calls "$calls" --records "$records"
fi

# ---- inside the network namespace
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-77}
export RMW_IMPLEMENTATION=
# RustDDS warns about every large UDP datagram it sends; keep our own warnings only
export RUST_LOG=warn,rustdds=error
work=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; rm -rf "$work"; }
trap cleanup EXIT

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"

# wait_line FILE TEXT SECONDS: wait until FILE contains TEXT
wait_line() {
  local i
  for ((i = 0; i < $3 * 20; i++)); do
    grep -q "$2" "$1" 2>/dev/null && return 0
    sleep 0.05
  done
  echo "timed out waiting for '$2' in $1:" >&2; cat "$1" >&2; return 1
}
rss_kb() { awk '/^VmRSS/ {print $2}' "/proc/$1/status"; }
hwm_kb() { awk '/^VmHWM/ {print $2}' "/proc/$1/status"; }

echo
echo "== CallTool round trip (release, $calls calls per function, 25 frames of 200x200 grids + 50 objects)"
"$rel/tool_server" --ros-args -p ring_size:=20 >"$work/tool_server.log" 2>&1 &
ts=$!; pids+=("$ts")
wait_line "$work/tool_server.log" "tool_server ready" 30
echo "tool_server RSS before frames: $(rss_kb $ts) kB"
"$rel/examples/calltool_rtt" --calls "$calls" --frames 25
echo "tool_server RSS holding 20 frames: $(rss_kb $ts) kB (peak $(hwm_kb $ts) kB)"
# 60 more frames through the ring of 20: the RSS must not grow with the frames seen
"$rel/examples/calltool_rtt" --calls 20 --frames 60 --first-stamp 2000 >/dev/null
echo "tool_server RSS after 85 frames in all: $(rss_kb $ts) kB (peak $(hwm_kb $ts) kB)"
kill "$ts"; wait "$ts" 2>/dev/null || true

echo
echo "== memory_service with $records records"
"$rel/examples/memory_bench" build "$work/bench.sqlite" "$records"
echo "store file: $(du -k "$work/bench.sqlite" | cut -f1) kB"
start=$(date +%s.%N)
"$rel/memory_service" --ros-args -p "store_path:=$work/bench.sqlite" \
  -p "commonsense.dir:=$repo/params/commonsense" >"$work/memory.log" 2>&1 &
ms=$!; pids+=("$ms")
wait_line "$work/memory.log" "memory_service ready" 60
ready=$(date +%s.%N)
grep -m1 "memory_service ready" "$work/memory.log"
echo "process start -> ready: $(echo "$ready - $start" | bc) s"
echo "memory_service RSS after load: $(rss_kb $ms) kB (peak $(hwm_kb $ms) kB)"
"$rel/examples/memory_bench" query --calls "$calls"
echo "memory_service RSS after queries: $(rss_kb $ms) kB (peak $(hwm_kb $ms) kB)"
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
