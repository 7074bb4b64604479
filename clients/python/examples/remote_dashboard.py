"""Remote dashboard: a fleet's status from another host, over a servoloop bridge.

Subscribes to servoloop/*/status (every robot the bridge serves) with the eclipse-zenoh
package and decodes each sample with the client's own ServoStatus type, as a dashboard
on another machine would. No iceoryx2 here: only Zenoh and the contract's bytes.

    # on the robots' host
    servoloop bridge --listen tcp/0.0.0.0:7447
    # on the dashboard's host
    python clients/python/examples/remote_dashboard.py --connect tcp/ROBOT_HOST:7447

Prints one line per robot per --every seconds; --json prints each decoded status as a
JSON line instead (what the test reads), --count N stops after N samples.
"""

import argparse
import json
import sys
import threading
import time

import zenoh

import servoloop_client as sc

ap = argparse.ArgumentParser()
ap.add_argument("--connect", action="append", required=True, help="a bridge's Zenoh endpoint")
ap.add_argument("--duration", type=float, default=float("inf"))
ap.add_argument("--count", type=int, default=0, help="stop after this many status samples")
ap.add_argument("--every", type=float, default=1.0)
ap.add_argument("--json", action="store_true")
args = ap.parse_args()

conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps(args.connect))
session = zenoh.open(conf)

lock = threading.Lock()
latest = {}
seen = 0
done = threading.Event()


def on_status(sample):
    global seen
    robot = str(sample.key_expr).split("/")[1]
    attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
    try:
        s = sc.from_wire(sc.ServoStatus, sample.payload.to_bytes(), str(sample.encoding), attachment)
    except ValueError as e:
        print(f"{robot}: {e}", file=sys.stderr)
        return
    with lock:
        latest[robot] = s
        seen += 1
        if args.json:
            print(json.dumps({"robot": robot, "seq": s.seq, "contract_version": s.contract_version,
                              "status": sc.STATUS_NAMES.get(s.status, str(s.status)), "ticks": s.ticks,
                              "missed_periods": s.missed_periods, "rate_hz": s.rate_hz,
                              "sigma_min": s.sigma_min, "tick_p99_ns": s.latency[2].p99_ns,
                              "wall_clock": sample.timestamp.get_time().isoformat() if sample.timestamp else None}),
                  flush=True)
        if args.count and seen >= args.count:
            done.set()


sub = session.declare_subscriber("servoloop/*/status", on_status)
start = time.monotonic()
try:
    while time.monotonic() - start < args.duration and not done.is_set():
        done.wait(args.every)
        if not args.json:
            with lock:
                for robot, s in sorted(latest.items()):
                    print(f"{robot:12} {sc.STATUS_NAMES.get(s.status, s.status):16} ticks {s.ticks:>10} "
                          f"missed {s.missed_periods:>6} sigma_min {s.sigma_min:8.4f} "
                          f"tick p99 {s.latency[2].p99_ns / 1e3:7.1f} us", flush=True)
except KeyboardInterrupt:
    pass
sub.undeclare()
session.close()
