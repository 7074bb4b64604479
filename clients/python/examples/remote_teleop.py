"""Remote teleoperation: twists from another host, over a servoloop bridge.

Sends a constant base-frame twist at --rate Hz with the eclipse-zenoh package to
servoloop/ROBOT/twist_command. The bridge must run with --accept-commands; it re-stamps
each command on arrival and drops ones whose Zenoh timestamp is older than its
--max-command-age, so every put carries a timestamp here.

    # on the robot's host
    servoloop bridge --listen tcp/0.0.0.0:7447 --accept-commands --insecure   # or TLS: docs/realtime.md
    # on the station
    python clients/python/examples/remote_teleop.py --connect tcp/ROBOT_HOST:7447 --twist 0.02,0,0,0,0,0

Stop it (Ctrl-C, or kill it): the daemon's command timeout stops the arm.
"""

import argparse
import json
import time

import zenoh

import servoloop_client as sc

ap = argparse.ArgumentParser()
ap.add_argument("--connect", action="append", required=True)
ap.add_argument("--robot", default="irb1400")
ap.add_argument("--rate", type=float, default=100.0)
ap.add_argument("--duration", type=float, default=float("inf"))
ap.add_argument("--twist", default="0.02,0,0,0,0,0", help="vx,vy,vz,wx,wy,wz (m/s, rad/s, base frame)")
args = ap.parse_args()
v = [float(x) for x in args.twist.split(",")]
assert len(v) == 6, "--twist takes six numbers"

conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps(args.connect))
conf.insert_json5("timestamping/enabled", "true")
session = zenoh.open(conf)
key = sc.service_name(args.robot, sc.TOPIC_TWIST_COMMAND)
encoding = zenoh.Encoding(sc.wire_encoding(sc.TwistCommand))
start, seq = time.monotonic(), 0
try:
    while time.monotonic() - start < args.duration:
        seq += 1
        # The stamp is the bridge's to set (this host's clock means nothing there).
        cmd = sc.TwistCommand(seq=seq, stamp_ns=0, frame=sc.FRAME_BASE)
        cmd.linear[:] = v[:3]
        cmd.angular[:] = v[3:]
        session.put(key, sc.to_wire(cmd), encoding=encoding, attachment=sc.version_attachment(),
                    timestamp=session.new_timestamp())
        time.sleep(1.0 / args.rate)
except KeyboardInterrupt:
    pass
print(f"sent {seq} twists to {key}")
session.close()
