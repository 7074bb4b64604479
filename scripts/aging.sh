#!/usr/bin/env bash
# Accelerated aging of the daemon (docs/benchmarks.md, "A daemon that runs for months"):
# over 10,000 histogram intervals (--summary-interval 0.002 for 25 s, histograms on, a live
# simulator). Prints RSS after warm-up, the telemetry thread's CPU per interval over the
# first and the last 1,000 intervals, and checks the interval log reads back whole.
set -euo pipefail
cd "$(dirname "$0")/.."
SERVOLOOP_AGING_SECONDS="${1:-25}" cargo test --release --test integration aging -- --nocapture 2>&1 |
  grep -E "^aging:|test result|panicked"
