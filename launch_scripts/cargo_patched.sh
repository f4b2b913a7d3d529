#!/usr/bin/env bash
# cargo_patched.sh CARGO-ARGS...
#
# Runs cargo with our RustDDS fixes (every launch_scripts/patches/rustdds-<version>-*.patch,
# applied in name order), e.g. the preemptive-ACKNACK fix that gets a fresh Fast DDS /
# rclpy client's first service call answered in milliseconds, not after Fast DDS's 3 s
# heartbeat period. No third-party source is committed: the crate is copied from the
# cargo registry into target/, patched there, and used through a command-line
# [patch.crates-io] entry. Builds land in target/rustdds-patched so they never mix with
# stock builds, and Cargo.lock is left exactly as committed.
# A plain `cargo build` (without this script) still works, with stock RustDDS.
#
# Overlapping runs are safe:
# - the patched copy lives in a folder named after the patches' hash
#   (target/patched-src/<hash>/rustdds-<version>), made under a lock in a scratch folder
#   and renamed into place only when complete; so a run never sees a half-patched copy,
#   and a run that brings new patches never deletes the copy another run is compiling;
# - Cargo.lock is restored from a copy of its stock form (saved only while it is stock,
#   under the same lock), so one run can never save another run's patched lock and
#   "restore" that; each run restores on exit, so the last one out leaves it stock.
set -euo pipefail
# The body is one { ... } block, read whole before it runs, and the script is replaced by
# renaming a new file over it: an edit never changes what a running copy executes.
{
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
version=0.15.1
mapfile -t patch_files < <(find "$root/launch_scripts/patches" -maxdepth 1 -name "rustdds-$version-*.patch" | LC_ALL=C sort)
[ ${#patch_files[@]} -gt 0 ] || { echo "cargo_patched.sh: no launch_scripts/patches/rustdds-$version-*.patch" >&2; exit 1; }
want=$(for p in "${patch_files[@]}"; do basename "$p"; cat "$p"; done | sha256sum | cut -d' ' -f1)
dest="$root/target/patched-src/${want:0:16}/rustdds-$version"
mkdir -p "$root/target"
lockfile="$root/target/.cargo_patched.lock"
stock_lock="$root/target/Cargo.lock.stock"

# true when LOCKFILE takes rustdds from the registry (the committed, stock form)
is_stock() { grep -A2 '^name = "rustdds"$' "$1" | grep -q '^source = "registry+'; }

(
  flock 9
  if [ ! -d "$dest" ]; then
    registry_src() { find "${CARGO_HOME:-$HOME/.cargo}/registry/src" -maxdepth 2 -type d -name "rustdds-$version" 2>/dev/null | head -n 1; }
    src=$(registry_src)
    if [ -z "$src" ]; then
      # (a fetch --locked needs the stock Cargo.lock: another run may have it patched
      # right now, so fetch only when the crate is missing, as on a fresh machine)
      cargo fetch --locked -q
      src=$(registry_src)
    fi
    [ -n "$src" ] || { echo "cargo_patched.sh: rustdds $version not in the cargo registry" >&2; exit 1; }
    scratch="$(dirname "$dest").tmp.$$"
    rm -rf "$scratch"
    mkdir -p "$scratch"
    cp -r "$src" "$scratch/rustdds-$version"
    for p in "${patch_files[@]}"; do
      patch -s -p1 -d "$scratch/rustdds-$version" < "$p" || { echo "cargo_patched.sh: $(basename "$p") does not apply" >&2; rm -rf "$scratch"; exit 1; }
    done
    mv -T "$scratch" "$(dirname "$dest")"
    # copies for other patch sets, untouched for a day: no run of ours still compiles them
    find "$root/target/patched-src" -mindepth 1 -maxdepth 1 -mtime +0 ! -path "$(dirname "$dest")" -exec rm -rf {} +
  fi
  if is_stock Cargo.lock; then
    cp Cargo.lock "$stock_lock.tmp.$$" && mv "$stock_lock.tmp.$$" "$stock_lock"
  elif [ ! -f "$stock_lock" ]; then
    echo "cargo_patched.sh: Cargo.lock is not in its stock form and no stock copy is saved; 'git checkout Cargo.lock' restores it" >&2
    exit 1
  fi
) 9>"$lockfile"

restore() {
  (
    flock 9
    if ! is_stock Cargo.lock; then
      cp "$stock_lock" "Cargo.lock.tmp.$$" && mv "Cargo.lock.tmp.$$" Cargo.lock
    fi
  ) 9>"$lockfile"
}
trap restore EXIT
export CARGO_TARGET_DIR="${AGENT_DRIVER_PATCHED_TARGET_DIR:-$root/target/rustdds-patched}"
cargo --config "patch.crates-io.rustdds.path=\"$dest\"" "$@"
exit
}
