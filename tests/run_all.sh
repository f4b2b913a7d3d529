#!/usr/bin/env bash
# tests/run_all.sh — the one command that runs every test of agent_driver on a fresh
# machine (it does its own set-up: Python venv with the ROS 2 Jazzy wheels and the
# oracles, interface packages, Debian rosidl tooling, the patched RustDDS build).
# Every test that starts a DDS participant runs inside ../shared/tools/netns-run.
#
#   tests/run_all.sh            everything
#   tests/run_all.sh --quick    skip the slow real-LLM peer (llama.cpp build) step
#
# Each step's output goes to the terminal; the last line sums up the steps.
set -uo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
netns_run=$(cd "$repo/../shared/tools" 2>/dev/null && pwd)/netns-run
quick=0
[ "${1:-}" = "--quick" ] && quick=1

passed=0
failed=0
failed_steps=()
step() {
  local name=$1; shift
  local start=$SECONDS
  printf '\n=== %s\n' "$name"
  if "$@"; then
    passed=$((passed + 1))
    printf '=== %s: ok (%ss)\n' "$name" $((SECONDS - start))
  else
    failed=$((failed + 1))
    failed_steps+=("$name")
    printf '=== %s: FAILED (%ss)\n' "$name" $((SECONDS - start))
  fi
}
need_netns() {
  [ -x "$netns_run" ] || { echo "missing $netns_run (shared/tools beside the repo)"; return 1; }
}

cargo_p="$repo/launch_scripts/cargo_patched.sh"
export AGENT_DRIVER_BIN_DIR="$repo/target/rustdds-patched/debug"
export CARGO_TERM_COLOR=never

step "cargo fmt --check" cargo fmt --all --check
# Stock RustDDS: proves a plain build works without the set-up, and (--locked) that
# Cargo.lock is up to date. The patched builds below cannot take --locked: the
# [patch] rewrites the lock, which cargo_patched.sh restores afterwards.
step "cargo clippy (stock RustDDS)" cargo clippy --workspace --all-targets --locked -q -- -D warnings
step "build (patched RustDDS)" "$cargo_p" build --workspace --bins --examples -q
step "cargo test (unit, no DDS)" "$cargo_p" test --workspace -q
step "python test env" "$repo/tests/setup_env.sh"
debian_ws="$repo/build/debian_rosidl_ws"
debian_check() { rm -rf "$debian_ws"; "$repo/tests/check_interfaces_debian.sh" --workspace "$debian_ws"; }
step "interfaces: Debian rosidl + colcon (Humble-era)" debian_check
# the malformed copies are rebuilt in the workspace of the check above
step "interfaces: malformed definitions fail" "$repo/tests/check_interfaces_debian.sh" --self-test --no-install --reuse "$debian_ws"
step "golden CDR + schema vs rosbags" "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider tests/golden
# DDS tests (runtime; memory_service SIGKILL durability) are #[ignore]d so a plain
# `cargo test` never starts DDS
dds_tests() { need_netns && "$netns_run" "$cargo_p" test -p agent_driver_runtime -p agent_driver_memory_service -p agent_driver_launcher -p agent_driver_bag_player -p agent_driver_bag_recorder -p agent_driver_planner -q -- --ignored; }
step "cargo test (DDS, in netns)" dds_tests
interop() {
  need_netns || return 1
  # shellcheck disable=SC1091
  . "$repo/tests/env.sh"
  "$netns_run" "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider tests/interop tests/install "$@"
}
step "interop: rclpy, cyclonedds, ament layout (in netns)" interop
e2e() { need_netns && "$netns_run" "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider tests/e2e; }
step "e2e: replay bags/val through the whole graph (in netns)" e2e
bag_oracles() { CARGO_TARGET_DIR="$repo/target/rustdds-patched" "$repo/tests/bags/run_tests.sh" -p no:cacheprovider; }
step "bags: rosbags + mcap-ros2-support oracles" bag_oracles
step "converter: reference pickles -> bags (rosbags + our reader)" "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider tests/converter
step "export: fine-tuning JSONL read back with Python json" "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider tests/export
if [ $quick -eq 0 ]; then
  # the llm crate does not use RustDDS, so the patched target dir's artifacts serve it
  llama_peer() { CARGO_TARGET_DIR="$repo/target/rustdds-patched" "$repo/tests/llm/run_llama_test.sh"; }
  step "LLM: real llama.cpp peer" llama_peer
fi

printf '\n'
[ ${#failed_steps[@]} -gt 0 ] && printf 'failed steps: %s\n' "${failed_steps[*]}"
echo "steps: $passed passed, $failed failed"
[ "$failed" -eq 0 ]
