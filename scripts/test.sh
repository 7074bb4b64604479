#!/usr/bin/env bash
# The README's test command: everything CI tests, runnable on a fresh machine.
# 1. cargo test over every target (unit, property, integration tests with real daemon
#    processes on isolated iceoryx2 prefixes; benches and examples are built and smoke-run).
# The last line is the total over all suites, "N passed, M failed".
set -euo pipefail
cd "$(dirname "$0")/.."

log=$(mktemp)
trap 'rm -f "$log"' EXIT

status=0
cargo test --release --all-targets 2>&1 | tee "$log" || status=$?

passed=$(grep -Eo 'test result: [a-zA-Z]+\. [0-9]+ passed' "$log" | grep -Eo '[0-9]+ passed' | awk '{s+=$1} END {print s+0}')
failed=$(grep -Eo '[0-9]+ failed;' "$log" | awk '{s+=$1} END {print s+0}')
echo
echo "rust: ${passed} passed, ${failed} failed"
exit "$status"
