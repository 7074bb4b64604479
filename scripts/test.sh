#!/usr/bin/env bash
# The README's test command: everything CI tests, runnable on a fresh machine.
# 1. cargo test over every target, with the `zenoh`, `egm` and `rsi` features (unit, property,
#    integration tests with real daemon processes on isolated iceoryx2 prefixes, the Zenoh
#    bridge's and the EGM adapter's on 127.0.0.1; benches and examples are built and
#    smoke-run). .ci/run checks the default build (without them) apart, with clippy.
# 2. The Python client's suite (pytest) against the real daemon, in a virtual environment
#    this script creates and fills from PyPI: the client itself with its `test` extra
#    (clients/python/pyproject.toml, the one list of its dependencies); then mypy --strict
#    on the client.
# 3. scripts/ros2-interop.sh: `bridge --ros2` against a real ROS 2 with rmw_zenoh where one
#    is installed; elsewhere it says it was skipped (not counted as a pass).
# The last line is the total over all suites, "N passed, M failed".
set -euo pipefail
cd "$(dirname "$0")/.."

log=$(mktemp)
trap 'rm -f "$log"' EXIT
status=0

# The Python suite's environment, filled from PyPI while cargo builds the dependencies:
# downloading and unpacking ~250 MB is mostly waiting, the build is CPU (on a cold
# machine this hides the install's minutes behind the build's). It is waited for before
# any test runs, so no test shares the machine with it.
venv=target/pyvenv
piplog=$(mktemp)
trap 'rm -f "$log" "$piplog"' EXIT
mkdir -p target
(
  if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
  fi
  "$venv/bin/pip" install --quiet --disable-pip-version-check "./clients/python[test]"
) >"$piplog" 2>&1 &
pip_pid=$!

# The bridge's tests run examples/remote_teleop as a remote sender process: built first, as
# a plain binary (cargo test builds examples as test harnesses under hashed names).
cargo build --release --quiet --features zenoh,egm,rsi --examples
pip_ok=1
wait "$pip_pid" || pip_ok=0
cargo test --release --all-targets --features zenoh,egm,rsi 2>&1 | tee "$log" || status=$?
passed=$( (grep -Eo 'test result: [a-zA-Z]+\. [0-9]+ passed' "$log" || true) | grep -Eo '[0-9]+ passed' | awk '{s+=$1} END {print s+0}')
failed=$( (grep -Eo '[0-9]+ failed;' "$log" || true) | (grep -Eo '[0-9]+' || true) | awk '{s+=$1} END {print s+0}')

if [ "$pip_ok" -eq 0 ]; then
  cat "$piplog" >&2
  echo "the Python suite's environment could not be installed (above)" >&2
  exit 1
fi
cat "$piplog"
# The binary the Python suite runs: the one `cargo test` built above for the integration
# tests, with the bridge, EGM and RSI (tests/test_bridge.py, test_ros2.py, test_egm.py).
# A `cargo build` here would build it again, and ~100 dependencies (zenoh among them)
# with it: the test build's feature set includes the dev-dependencies' (about 220 s of a
# cold run).
if [ ! -x target/release/servoloop ]; then
  echo "cargo test built no target/release/servoloop for the Python suite" >&2
  exit 1
fi
pylog=$(mktemp)
trap 'rm -f "$log" "$piplog" "$pylog"' EXIT
PYTHONPATH=clients/python SERVOLOOP_BIN="$PWD/target/release/servoloop" \
  "$venv/bin/python" -m pytest -q clients/python/tests 2>&1 | tee "$pylog" || status=$?
py_passed=$( (grep -Eo '[0-9]+ passed' "$pylog" || true) | tail -1 | grep -Eo '[0-9]+' || echo 0)
py_failed=$( (grep -Eo '[0-9]+ (failed|error)' "$pylog" || true) | (grep -Eo '[0-9]+' || true) | awk '{s+=$1} END {print s+0}')
if [ "${py_passed:-0}" -eq 0 ]; then
  echo "python suite ran no test" >&2
  status=1
fi

# The client's type hints (it ships py.typed), checked strictly ([tool.mypy] in its
# pyproject.toml): a hint that lies fails here.
if ! "$venv/bin/python" -m mypy --config-file clients/python/pyproject.toml clients/python/servoloop_client; then
  status=1
  failed=$((failed + 1))
fi

SERVOLOOP_BIN="$PWD/target/release/servoloop" scripts/ros2-interop.sh || { status=1; failed=$((failed + 1)); }

echo
echo "total: $((passed + py_passed)) passed, $((failed + py_failed)) failed"
exit "$status"
