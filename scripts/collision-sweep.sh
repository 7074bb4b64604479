#!/usr/bin/env bash
# The collision layer's randomized safety sweep at full scale: 100,000 runs per robot (the
# step driving the loopback simulator's robot at random obstacles and into its own body;
# `servoloop collision --sweep`, docs/collision.md). Prints one JSON line per robot: the
# worst distance below the security distance (`worst_margin`, m) and every limit broken.
# About 20 minutes per robot on one core; the robots run in parallel.
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-100000}"
cargo build --release --quiet
for robot in panda ur5e; do
  (target/release/servoloop --config "config/robots/$robot.toml" collision --sweep "$runs" --ticks 1500 --seed 1 \
     | sed "s/^/$robot: /") &
done
wait
