#!/usr/bin/env bash
# cargo_patched.sh CARGO-ARGS...
#
# Runs cargo with RustDDS's preemptive-ACKNACK fix (patches/rustdds-*.patch) so that a
# fresh Fast DDS / rclpy client's first service call is answered in milliseconds, not
# after Fast DDS's 3 s heartbeat period. No third-party source is committed: the crate
# is copied from the cargo registry into target/, patched there, and used through a
# command-line [patch.crates-io] entry. Builds land in target/rustdds-patched so they
# never mix with stock builds, and Cargo.lock is left exactly as committed.
# A plain `cargo build` (without this script) still works, with stock RustDDS.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
version=0.15.1
patch_file="$root/launch_scripts/patches/rustdds-$version-preemptive-acknack.patch"
dest="$root/target/patched-src/rustdds-$version"
stamp="$dest/.agent_driver_patch.sha256"
want=$(sha256sum "$patch_file" | cut -d' ' -f1)

if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  cargo fetch --locked -q
  src=$(find "${CARGO_HOME:-$HOME/.cargo}/registry/src" -maxdepth 2 -type d -name "rustdds-$version" | head -n 1)
  [ -n "$src" ] || { echo "cargo_patched.sh: rustdds $version not in the cargo registry" >&2; exit 1; }
  rm -rf "$dest"
  mkdir -p "$(dirname "$dest")"
  cp -r "$src" "$dest"
  patch -s -p1 -d "$dest" < "$patch_file"
  echo "$want" > "$stamp"
fi

lock_backup=$(mktemp)
cp Cargo.lock "$lock_backup"
restore() { cp "$lock_backup" Cargo.lock; rm -f "$lock_backup"; }
trap restore EXIT
export CARGO_TARGET_DIR="${AGENT_DRIVER_PATCHED_TARGET_DIR:-$root/target/rustdds-patched}"
cargo --config "patch.crates-io.rustdds.path=\"$dest\"" "$@"
