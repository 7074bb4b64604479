"""Logger: records every joint-rates message and the status to CSV files until Ctrl-C
(or --duration).

    python clients/python/examples/logger.py --iceoryx-prefix try_ --out run1
"""

import argparse
import csv
import time

import servoloop_client as sc

ap = argparse.ArgumentParser()
ap.add_argument("--robot", default="irb1400")
ap.add_argument("--iceoryx-prefix")
ap.add_argument("--out", default="servoloop_log")
ap.add_argument("--duration", type=float, default=float("inf"))
args = ap.parse_args()

client = sc.Client(args.robot, args.iceoryx_prefix, node_name="servoloop-logger")
start = time.monotonic()
with open(f"{args.out}_rates.csv", "w", newline="") as rf, open(f"{args.out}_status.csv", "w", newline="") as sf:
    rates_csv, status_csv = csv.writer(rf), csv.writer(sf)
    rates_csv.writerow(["seq", "stamp_ns", "joint_state_seq", "command_seq", "status", "flags", "sigma_min",
                        "damping", "scale"] + [f"qdot{i + 1}" for i in range(sc.MAX_JOINTS)])
    status_csv.writerow(["seq", "stamp_ns", "status", "ticks", "missed_periods", "rejected_joint_state",
                         "rejected_twist", "rejected_jog", "wake_p99_ns", "tick_p99_ns"])
    try:
        while time.monotonic() - start < args.duration:
            if client.wait_for_rates(0.1):
                r = client.latest_rates()
                if r is not None:
                    rates_csv.writerow([r.seq, r.stamp_ns, r.joint_state_seq, r.command_seq, r.status, r.flags,
                                        r.sigma_min, r.damping, r.scale] + list(r.velocity))
            s = client.latest_status()
            if s is not None:
                status_csv.writerow([s.seq, s.stamp_ns, s.status, s.ticks, s.missed_periods, s.rejected_joint_state,
                                     s.rejected_twist, s.rejected_jog, s.latency[0].p99_ns, s.latency[2].p99_ns])
    except KeyboardInterrupt:
        pass
