#!/usr/bin/env bash
# tests/bags/run_tests.sh — bag format oracle tests: builds the agent_driver_bag tools
# (write_sample, dump_bag, bag_info) and runs the pytest suite in tests/bags/ with the
# project venv (created by tests/setup_env.sh). Extra arguments go to pytest.
#
#   tests/bags/run_tests.sh            all bag oracle tests
#   PYTHON=/path/python tests/bags/run_tests.sh -k rosbags
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$repo"
python=${PYTHON:-$repo/.venv/bin/python3}
[ -x "$python" ] || { echo "no Python at $python; run tests/setup_env.sh or set PYTHON" >&2; exit 1; }
target=${CARGO_TARGET_DIR:-$repo/target}
cargo build -q -p agent_driver_bag --example write_sample --example dump_bag --bin bag_info
export BAG_WRITE_SAMPLE="$target/debug/examples/write_sample"
export BAG_DUMP="$target/debug/examples/dump_bag"
export BAG_INFO="$target/debug/bag_info"
exec "$python" -m pytest -q tests/bags "$@"
