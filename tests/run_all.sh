#!/usr/bin/env bash
# tests/run_all.sh — the one command that runs every test of agent_driver on a fresh
# machine (it does its own set-up: Python venv with the ROS 2 Jazzy wheels and the
# oracles, interface packages, Debian rosidl tooling, the patched RustDDS build).
# Every test that starts a DDS participant runs inside ../shared/tools/netns-run.
#
#   tests/run_all.sh            everything
#   tests/run_all.sh --quick    skip the slow real-LLM peer (llama.cpp build) step
#   tests/run_all.sh --fresh    everything, as on a new machine: the working tree (tracked
#                               and untracked-but-not-ignored files, so no .venv, build/
#                               or target/) copied to a temporary directory, with an empty
#                               pip cache and an empty CARGO_HOME, and run there
#                               (--fresh --quick combines; --keep keeps the directory)
#
# Each step's output goes to the terminal; the last line sums up the steps.
set -uo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
netns_run=$(cd "$repo/../shared/tools" 2>/dev/null && pwd)/netns-run
quick=0
fresh=0
keep=0
for a in "$@"; do
  case "$a" in
    --quick) quick=1 ;;
    --fresh) fresh=1 ;;
    --keep) keep=1 ;;
    *) echo "run_all.sh: unknown option $a (--quick, --fresh, --keep)" >&2; exit 2 ;;
  esac
done

if [ $fresh -eq 1 ]; then
  dir=$(mktemp -d "${TMPDIR:-/tmp}/agent_driver-fresh.XXXXXX")
  echo "run_all: fresh run in $dir (nothing reused: venv, interface builds, cargo registry and target are new)"
  mkdir -p "$dir/main" "$dir/pip-cache" "$dir/cargo-home"
  # what a clone of this working tree holds; tracked files deleted in it are skipped
  git -C "$repo" ls-files -z -co --exclude-standard \
    | tar -C "$repo" --null --ignore-failed-read -T - -cf - 2>/dev/null | tar -C "$dir/main" -xf -
  # shared/ beside the checkout, as on the project's machines (netns-run, reference)
  [ -e "$repo/../shared" ] && ln -s "$(cd "$repo/../shared" && pwd)" "$dir/shared"
  inner=()
  [ $quick -eq 1 ] && inner+=(--quick)
  start=$SECONDS
  PIP_CACHE_DIR="$dir/pip-cache" CARGO_HOME="$dir/cargo-home" "$dir/main/tests/run_all.sh" "${inner[@]}"
  status=$?
  echo "run_all: fresh run took $((SECONDS - start)) s, exit $status"
  if [ $keep -eq 0 ]; then rm -rf "$dir"; else echo "run_all: kept $dir"; fi
  exit $status
fi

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
# One source per parameter: the docs' tables and params/*.yaml against the config structs.
step "params: docs tables and params/*.yaml match the schemas" "$AGENT_DRIVER_BIN_DIR/agent_driver" params-doc --check --root "$repo"
step "cargo test (unit, no DDS)" "$cargo_p" test --workspace -q
step "python test env" "$repo/tests/setup_env.sh"
debian_ws="$repo/build/debian_rosidl_ws"
debian_check() { rm -rf "$debian_ws"; "$repo/tests/check_interfaces_debian.sh" --workspace "$debian_ws"; }
step "interfaces: Debian rosidl + colcon (Humble-era)" debian_check
# the malformed copies are rebuilt in the workspace of the check above
step "interfaces: malformed definitions fail" "$repo/tests/check_interfaces_debian.sh" --self-test --no-install --reuse "$debian_ws"
step "golden CDR + schema vs rosbags" "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider tests/golden
# DDS tests are #[ignore = "starts DDS ..."] so a plain `cargo test` never starts DDS.
# The crates that have them are found, not listed by hand, and an #[ignore] with any
# other reason fails the step unless a step of its own runs it (the llama.cpp peer's),
# so a new ignored test cannot silently never run.
dds_crates() {
  local f dir others
  others=$(grep -rnE --include='*.rs' '^[[:space:]]*#\[ignore' "$repo/nodes" "$repo/msgs" \
    | grep -vE '#\[ignore = "starts DDS' \
    | grep -v "^$repo/nodes/llm/tests/llama_peer.rs:" || true)
  if [ -n "$others" ]; then
    echo "ignored tests that no step runs (reason not \"starts DDS ...\"): $others" >&2
    return 1
  fi
  for f in $(grep -rlE --include='*.rs' '^[[:space:]]*#\[ignore = "starts DDS' "$repo/nodes" "$repo/msgs" | sort); do
    dir=${f#"$repo"/}
    dir=${dir%%/src/*}
    dir=${dir%%/tests/*}
    sed -n 's/^name = "\(.*\)"$/\1/p' "$repo/$dir/Cargo.toml" | head -n 1
  done | sort -u
}
dds_tests() {
  need_netns || return 1
  local crates args=()
  crates=$(dds_crates) || return 1
  for c in $crates; do args+=(-p "$c"); done
  echo "DDS tests of: $crates" | tr '\n' ' '; echo
  "$netns_run" "$cargo_p" test "${args[@]}" -q -- --ignored
}
step "cargo test (DDS, in netns)" dds_tests
interop() {
  need_netns || return 1
  # shellcheck disable=SC1091
  . "$repo/tests/env.sh"
  "$netns_run" "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider tests/interop tests/install "$@"
}
step "interop: rclpy, cyclonedds, ament layout (in netns)" interop
# tests/e2e/test_closed_loop.py runs the rclpy bridge: our interface packages on the paths
e2e() { need_netns && (. "$repo/tests/env.sh" && "$netns_run" "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider tests/e2e); }
step "e2e: replay bags/val, closed loop in highway-env, through the whole graph (in netns)" e2e
# DDS-free, but the recording tests build our messages: the interface packages on the paths
bridge_units() { (. "$repo/tests/env.sh" && "$repo/.venv/bin/python" -m pytest -q -p no:cacheprovider nodes/highway_env_bridge/tests); }
step "closed loop: bridge units in the real highway-env (no DDS)" bridge_units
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
