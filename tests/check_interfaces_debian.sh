#!/usr/bin/env bash
# Build the ROS 2 interface package agent_driver_msgs with a Humble-era toolchain from Debian
# bookworm: rosidl 3.3 (its .msg/.srv adapter, IDL parser, C and C++ generators and C/C++
# introspection typesupports), ament_cmake 1.5 and colcon 0.12. Needs Debian bookworm (or a
# `debian:bookworm` container) and root or sudo for the apt step.
#
# Stages: install Debian packages -> validate package.xml files -> `rosidl translate` every
# .msg/.srv (ours and all vendored ones) -> assemble a temporary colcon workspace (two shims,
# the vendored standard packages we need with generated build files, the vendored Autoware
# packages and agent_driver_msgs, all copied unmodified) -> generate a C++ smoke test ->
# `colcon build` -> run the smoke test. Any failure exits non-zero.
#
# usage: tests/check_interfaces_debian.sh [--pkg DIR] [--all-vendor] [--keep] [--no-install]
#        tests/check_interfaces_debian.sh --self-test [--no-install]
#   --pkg DIR     the interface package to check (default msgs/agent_driver_msgs)
#   --all-vendor  also build the vendored packages nothing here depends on
#   --keep        keep the temporary workspace and print its path
#   --no-install  skip the apt step (the packages must already be there)
#   --workspace D use D (must not exist) as the workspace; implies --keep
#   --self-test   check that the unmodified package passes, then that copies of it with one
#                 malformed definition each fail, at the expected stage, for the expected reason
#   --reuse D     D is a workspace an earlier run built (--keep / --workspace): rebuild only
#                 the package under test and the smoke test there. With --self-test: run the
#                 baseline and the cases there instead of in a fresh full build (D ends up
#                 holding the last malformed copy)
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
HERE="$ROOT/tests/debian_rosidl"
PKG_DIR="$ROOT/msgs/agent_driver_msgs"
ALL_VENDOR=() KEEP=0 INSTALL=1 WS="" REUSE="" SELF_TEST=0

usage() { sed -n '/^# usage:/,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --pkg) PKG_DIR=$(cd "${2:?--pkg needs a folder}" && pwd); shift 2 ;;
    --all-vendor) ALL_VENDOR=(--all-vendor); shift ;;
    --keep) KEEP=1; shift ;;
    --no-install) INSTALL=0; shift ;;
    --workspace) WS=${2:?--workspace needs a path}; KEEP=1; shift 2 ;;
    --reuse) REUSE=$(cd "${2:?--reuse needs a workspace}" && pwd); shift 2 ;;
    --self-test) SELF_TEST=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "error: unknown argument $1" >&2; usage >&2; exit 2 ;;
  esac
done

if [ "$INSTALL" = 1 ]; then
  "$HERE/install_tools.sh"
fi

# Debian's ROS Python modules live in /usr/bin/python3's dist-packages: a pyenv or venv
# python3 earlier on PATH makes ament_cmake fail with "No module named 'ament_package'".
# A sourced ROS installation would put its own packages ahead of the workspace's.
export PATH="/usr/bin:/bin:$PATH"
unset PYTHONPATH PYTHONHOME VIRTUAL_ENV AMENT_PREFIX_PATH CMAKE_PREFIX_PATH COLCON_PREFIX_PATH \
  ROS_DISTRO ROS_VERSION ROS_PYTHON_VERSION LD_LIBRARY_PATH
export PYTHONDONTWRITEBYTECODE=1
PY=/usr/bin/python3
if ! "$PY" -c 'import ament_package, catkin_pkg, em, rosidl_adapter, rosidl_parser' 2>/dev/null; then
  echo "error: /usr/bin/python3 cannot import Debian's rosidl/ament modules; run without --no-install" >&2
  exit 1
fi

now() { echo "${EPOCHREALTIME/,/.}"; }
# Fingerprint of everything a run's result depends on: the package under test, the vendored
# definitions and this check's own files. A passing run stores it in WS/PASSED.
fingerprint() {
  local d
  {
    for d in "$1" "$ROOT/msgs/vendor" "$HERE"; do
      (cd "$d" && find . -type f ! -name '*.pyc' -print0 | LC_ALL=C sort -z | xargs -0 sha256sum)
    done
    sha256sum < "$ROOT/tests/check_interfaces_debian.sh"
    echo "options: ${ALL_VENDOR[*]:-}"
  } | sha256sum | cut -d' ' -f1
}
secs() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

# ---------------------------------------------------------------------------------------------
# --self-test: the check must pass on an unmodified copy and fail on each malformed copy.
# ---------------------------------------------------------------------------------------------
if [ "$SELF_TEST" = 1 ]; then
  T0=$(now)
  SCRATCH=$(mktemp -d "${TMPDIR:-/tmp}/interfaces-selftest.XXXXXX")
  trap 'rm -rf "$SCRATCH"' EXIT
  NAME=$(basename "$PKG_DIR")
  echo "== self-test of tests/check_interfaces_debian.sh on copies of $NAME"
  cp -r "$PKG_DIR" "$SCRATCH/$NAME"
  if [ -n "$REUSE" ]; then
    CASE_WS=$REUSE
    BASELINE=(--reuse "$REUSE")
  else
    CASE_WS="$SCRATCH/ws"
    echo "-- baseline: the unmodified copy must pass (full build)"
    BASELINE=(--workspace "$CASE_WS")
  fi
  if [ -n "$REUSE" ] && [ "$(cat "$REUSE/PASSED" 2>/dev/null)" = "$(fingerprint "$PKG_DIR")" ]; then
    echo "-- baseline: $REUSE holds a passing run for these exact files; not rebuilt"
  else
    [ -n "$REUSE" ] && echo "-- baseline: the unmodified copy must pass (rebuilt in $REUSE)"
    if ! "$0" --no-install --pkg "$SCRATCH/$NAME" "${BASELINE[@]}" "${ALL_VENDOR[@]}" > "$SCRATCH/baseline.log" 2>&1; then
      cat "$SCRATCH/baseline.log"
      echo "SELF-TEST FAILED: the unmodified package does not pass, so the negative cases prove nothing"
      exit 1
    fi
    grep -E '^RESULT' "$SCRATCH/baseline.log" | sed 's/^/   /'
  fi

  # case: label | file to change (relative to the package) | change | stage | reason (ERE)
  # The change is a line to append (a new file is created), or "sed:EXPR" to edit the file.
  # The build-stage case goes last: it is the only one that needs a (partial) rebuild.
  CASES=(
    "misspelled type|msg/StageLatency.msg|flaot64 bad_type|rosidl translate|'flaot64' is an invalid message name"
    "field name not snake_case|msg/StageLatency.msg|int32 BadName|rosidl translate|'BadName' is an invalid field name"
    "duplicate field|msg/StageLatency.msg|float64 seconds|rosidl translate|duplicate names: seconds"
    "constant out of range|msg/MissionGoal.msg|uint8 TOO_BIG=300|rosidl translate|can not be converted to type 'uint8'"
    "string bound not a number|msg/StageLatency.msg|string<=abc> label|rosidl translate|upper bound of the string type"
    "service without ---|srv/NoSeparator.srv|string only_request|rosidl translate|separator '---'"
    "unknown message type|msg/StageLatency.msg|geometry_msgs/Pointt where|workspace|not a message of geometry_msgs"
    "undeclared dependency|msg/StageLatency.msg|diagnostic_msgs/KeyValue note|workspace|does not depend on diagnostic_msgs"
    "default value of wrong type|msg/StageLatency.msg|int32 retries abc|rosidl translate|'abc' can not be converted to type 'int32'"
    "package.xml without group|package.xml|sed:/member_of_group/d|package.xml|missing <member_of_group>rosidl_interface_packages"
    "package.xml schema violation|package.xml|sed:s/license>/licence>/g|package.xml|fails to validate"
    "C++ keyword as field name|msg/StageLatency.msg|int32 class|colcon build|expected unqualified-id before .class."
  )
  failures=0
  for spec in "${CASES[@]}"; do
    IFS='|' read -r label file line stage reason <<<"$spec"
    copy="$SCRATCH/case/$NAME"
    rm -rf "$SCRATCH/case"
    mkdir -p "$SCRATCH/case"
    cp -r "$PKG_DIR" "$copy"
    if [[ $line == sed:* ]]; then
      sed -i -e "${line#sed:}" "$copy/$file"
      ! cmp -s "$PKG_DIR/$file" "$copy/$file" || { echo "self-test bug: '${line#sed:}' changes nothing"; exit 1; }
    else
      mkdir -p "$(dirname "$copy/$file")"
      printf '%s\n' "$line" >> "$copy/$file"
    fi
    t=$(now)
    rc=0
    "$0" --no-install --pkg "$copy" --reuse "$CASE_WS" "${ALL_VENDOR[@]}" > "$SCRATCH/case.log" 2>&1 || rc=$?
    got_stage=$(sed -n 's/^RESULT: FAIL at stage "\(.*\)".*/\1/p' "$SCRATCH/case.log")
    if [ "$rc" -ne 0 ] && [ "$got_stage" = "$stage" ] && grep -qE -- "$reason" "$SCRATCH/case.log"; then
      evidence=$(grep -m1 -oE -- "$reason.{0,60}" "$SCRATCH/case.log" | head -1)
      printf 'ok    %-28s fails at %-18s (%5ss): %s\n' "$label" "\"$stage\"" "$(secs "$t")" "$evidence"
    else
      failures=$((failures + 1))
      printf 'FAIL  %-28s exit %s, stage "%s" (want "%s", matching /%s/)\n' "$label" "$rc" "$got_stage" "$stage" "$reason"
      sed 's/^/      | /' "$SCRATCH/case.log" | tail -40
    fi
  done
  echo "SELF-TEST RESULT: $(( ${#CASES[@]} - failures ))/${#CASES[@]} malformed copies rejected as expected; the unmodified package passes ($(secs "$T0") s)"
  [ "$failures" -eq 0 ]
  exit
fi

# ---------------------------------------------------------------------------------------------
# The check.
# ---------------------------------------------------------------------------------------------
T0=$(now)
if [ -n "$REUSE" ]; then
  WS=$REUSE
  KEEP=1
  if [ ! -f "$WS/install/setup.sh" ] || [ ! -f "$WS/packages.json" ]; then
    echo "error: --reuse $WS: not a workspace an earlier run of this check has built" >&2
    exit 2
  fi
elif [ -n "$WS" ]; then
  [ ! -e "$WS" ] || { echo "error: --workspace $WS already exists" >&2; exit 2; }
  mkdir -p "$WS"
  WS=$(cd "$WS" && pwd)
else
  WS=$(mktemp -d "${TMPDIR:-/tmp}/interfaces-debian.XXXXXX")
fi
if [ "$KEEP" = 0 ]; then
  trap 'rm -rf "$WS"' EXIT
fi
LOGS="$WS/logs"
mkdir -p "$LOGS"
rm -f "$WS/PASSED"
NAME=$("$PY" -c 'import sys; from catkin_pkg.package import parse_package; print(parse_package(sys.argv[1]).name)' \
  "$PKG_DIR/package.xml" 2>/dev/null) || NAME=$(basename "$PKG_DIR")
VERSIONS="rosidl $(dpkg-query -W -f='${Version}' python3-rosidl), ament_cmake $(dpkg-query -W -f='${Version}' ament-cmake), colcon $(dpkg-query -W -f='${Version}' python3-colcon-core)"
echo "== interface check of $NAME with Debian's $VERSIONS"
echo "   workspace: $WS"

STAGE_N=0
fail() {  # fail STAGE MESSAGE
  echo "RESULT: FAIL at stage \"$1\": $2 ($(secs "$T0") s)"
  exit 1
}
begin() { STAGE_N=$((STAGE_N + 1)); STAGE=$1; STAGE_T=$(now); echo "[$STAGE_N] $STAGE"; }
done_stage() { echo "    ok ($(secs "$STAGE_T") s)${1:+: $1}"; }

# Vendored interface packages (folders under msgs/vendor with .msg/.srv files).
VENDOR=()
for d in "$ROOT"/msgs/vendor/*/; do
  d=${d%/}
  if compgen -G "$d/msg/*.msg" >/dev/null || compgen -G "$d/srv/*.srv" >/dev/null; then
    VENDOR+=("$d")
  fi
done
WITH_XML=("$PKG_DIR")
for d in "${VENDOR[@]}"; do [ -f "$d/package.xml" ] && WITH_XML+=("$d"); done

# 1. package.xml: XSD (ament_xmllint) + catkin_pkg + what an interface package needs.
begin "package.xml"
ok=1
if ! ament_xmllint "${WITH_XML[@]/%//package.xml}" > "$LOGS/xmllint.log" 2>&1; then
  sed 's/^/    /' "$LOGS/xmllint.log"
  ok=0
fi
"$PY" "$HERE/check_package_xml.py" "${WITH_XML[@]}" | sed 's/^/  /' || ok=0
[ "$ok" = 1 ] || fail "$STAGE" "invalid package.xml (see above)"
done_stage "${#WITH_XML[@]} packages"

# 2. rosidl translate: rosidl's own .msg/.srv parser on every file, ours and vendored.
begin "rosidl translate"
rm -rf "$WS/idl"
SPECS=("$NAME=$PKG_DIR")
for d in "${VENDOR[@]}"; do SPECS+=("$(basename "$d")=$d"); done
"$PY" "$HERE/translate_all.py" "$WS/idl" "${SPECS[@]}" 2>&1 >"$LOGS/translate.log" | sed 's/^/  /' \
  || fail "$STAGE" "rosidl rejects interface files (see above)"
done_stage "$(find "$WS/idl" -name '*.idl' | wc -l) .idl files from ${#SPECS[@]} packages"

# 3. workspace: copies + generated build files; checks that referenced types exist.
begin "workspace"
if [ -n "$REUSE" ]; then
  rm -rf "$WS/build/$NAME" "$WS/install/$NAME" "$WS/build/interfaces_smoke" "$WS/install/interfaces_smoke"
  "$PY" "$HERE/assemble_workspace.py" --repo "$ROOT" --pkg "$PKG_DIR" --src "$WS/src" --only "$NAME" "${ALL_VENDOR[@]}" \
    || fail "$STAGE" "cannot assemble the workspace (see above)"
else
  "$PY" "$HERE/assemble_workspace.py" --repo "$ROOT" --pkg "$PKG_DIR" --src "$WS/src" "${ALL_VENDOR[@]}" \
    || fail "$STAGE" "cannot assemble the workspace (see above)"
fi
done_stage

# 4. smoke test source, generated from the .msg/.srv text and cross-checked with rosidl's IDL.
begin "smoke generation"
"$PY" "$HERE/gen_smoke.py" "$WS" "$WS/idl" || fail "$STAGE" "cannot generate the smoke test (see above)"
done_stage

# 5. colcon build: rosidl's generators + compiling everything they wrote + the smoke test.
begin "colcon build"
SELECT=()
[ -n "$REUSE" ] && SELECT=(--packages-select "$NAME" interfaces_smoke)
if ! colcon --log-base "$WS/log" build --base-paths "$WS/src" --build-base "$WS/build" \
    --install-base "$WS/install" "${SELECT[@]}" --event-handlers console_direct- console_stderr- \
    --cmake-args -DPython3_EXECUTABLE=/usr/bin/python3 -DBUILD_TESTING=OFF > "$LOGS/colcon-build.log" 2>&1; then
  grep -E '^(Finished|Failed|Aborted)' "$LOGS/colcon-build.log" | sed 's/^/    /' || true
  for err in "$WS"/log/latest_build/*/stderr.log; do
    [ -s "$err" ] || continue
    pkg=$(basename "$(dirname "$err")")
    grep -q . "$err" || continue
    if grep -qE 'error|Error' "$err"; then
      echo "    --- $pkg: first errors (full log: $err)"
      grep -m 12 -E 'error|Error' "$err" | cut -c1-240 | sed 's/^/      /'
    fi
  done
  fail "$STAGE" "colcon build failed (log: $LOGS/colcon-build.log)"
fi
grep -E '^(Finished|Summary)' "$LOGS/colcon-build.log" | sed 's/^/    /'
done_stage

# 6. run the smoke test.
begin "smoke test"
SMOKE="$WS/install/interfaces_smoke/lib/interfaces_smoke/interfaces_smoke"
[ -x "$SMOKE" ] || fail "$STAGE" "smoke test binary missing: $SMOKE"
# colcon's setup.sh reads unset variables, hence set +u
# shellcheck disable=SC1091
if ! (set +u && . "$WS/install/setup.sh" && exec "$SMOKE") > "$LOGS/smoke.log" 2>&1; then
  { grep -E '^(FAIL|smoke:)' "$LOGS/smoke.log" || tail -5 "$LOGS/smoke.log"; } | head -40 | sed 's/^/    /'
  fail "$STAGE" "the generated code does not match the definitions (log: $LOGS/smoke.log)"
fi
SUMMARY=$(grep '^smoke:' "$LOGS/smoke.log" || true)
[ -n "$SUMMARY" ] || fail "$STAGE" "the smoke test printed no summary (log: $LOGS/smoke.log)"
echo "    $SUMMARY"
done_stage

fingerprint "$PKG_DIR" > "$WS/PASSED"
echo "RESULT: PASS: $NAME and the vendored packages it needs build with Debian's rosidl; $SUMMARY ($(secs "$T0") s)"
