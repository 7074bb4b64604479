#!/usr/bin/env bash
# servoloop's `bridge --ros2` against a real ROS 2: Jazzy (or later) with rmw_zenoh_cpp.
# Needs `ros2` on PATH (source /opt/ros/jazzy/setup.bash) and ros-jazzy-rmw-zenoh-cpp;
# without them it says so and exits 0 (the Python suite's wire test stands in for ROS:
# clients/python/tests/test_ros2.py). Run from the repository root after a build with
# `--features zenoh`.
#
# Expected output (docs/ros2.md, "Checking against ROS 2"):
#   ros2 node list: /servoloop
#   ros2 topic list: /joint_states /servoloop/delta_joint_cmds /servoloop/delta_twist_cmds
#     /servoloop/joint_rates /servoloop/pose_target_cmds /servoloop/status (and ROS's own)
#   ~/status: data: 0 (or 1, 5: see docs/ipc-contract.md, status codes)
#   joint rates while twisting: a nonzero data: [...] of 6 values
#   PASS
set -euo pipefail
if ! command -v ros2 >/dev/null 2>&1; then
    echo "ros2-interop: skipped: ROS 2 is not installed here (needs Jazzy and rmw_zenoh_cpp)"
    exit 0
fi
export RMW_IMPLEMENTATION=rmw_zenoh_cpp
bin=${SERVOLOOP_BIN:-target/release/servoloop}
prefix="slros2interop$$_"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT
fail() { echo "FAIL: $*"; exit 1; }

# The router on loopback only, as docs/ros2.md asks; the bridge cannot see that, so it
# takes commands through it with --insecure.
ZENOH_CONFIG_OVERRIDE='listen/endpoints=["tcp/127.0.0.1:7447"]' \
    ros2 run rmw_zenoh_cpp rmw_zenohd >/dev/null 2>&1 & pids+=($!)
"$bin" run --iceoryx-prefix "$prefix" --summary-interval 0 >/dev/null 2>&1 & pids+=($!)
"$bin" sim --iceoryx-prefix "$prefix" >/dev/null 2>&1 & pids+=($!)
"$bin" bridge --ros2 --iceoryx-prefix "$prefix" --connect tcp/127.0.0.1:7447 --accept-commands --insecure \
    >/dev/null 2>&1 & pids+=($!)
sleep 3

nodes=$(ros2 node list)
echo "ros2 node list: $nodes"
grep -qx /servoloop <<<"$nodes" || fail "servoloop's node is not in the graph"
topics=$(ros2 topic list | tr '\n' ' ')
echo "ros2 topic list: $topics"
for t in /joint_states /servoloop/delta_twist_cmds /servoloop/delta_joint_cmds \
         /servoloop/pose_target_cmds /servoloop/status /servoloop/joint_rates; do
    grep -qw -- "$t" <<<"$topics" || fail "$t is not listed"
done
status=$(timeout 10 ros2 topic echo --once /servoloop/status std_msgs/msg/Int8 | head -1)
echo "~/status: $status"
[[ $status == data:* ]] || fail "no status"

timeout 8 ros2 topic pub -r 100 /servoloop/delta_twist_cmds geometry_msgs/msg/TwistStamped \
    "{header: {frame_id: base_link}, twist: {linear: {x: 0.02}}}" >/dev/null & pids+=($!)
sleep 2
rates=$(timeout 10 ros2 topic echo --once --flow-style /servoloop/joint_rates std_msgs/msg/Float64MultiArray |
        grep -o 'data: \[.*\]')
echo "joint rates while twisting: $rates"
python3 - "$rates" <<'PY' || fail "the twist did not move the arm"
import sys
values = [float(x) for x in sys.argv[1].split("[", 1)[1].rstrip("]").split(",")]
assert len(values) == 6 and any(abs(v) > 1e-6 for v in values), values
PY
echo PASS
