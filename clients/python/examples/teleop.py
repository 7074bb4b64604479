"""Teleoperation: sends a slowly turning twist stream at 100 Hz and prints the rates.

    cargo run --release -- run --iceoryx-prefix try_ &
    cargo run --release -- sim --iceoryx-prefix try_ &
    python clients/python/examples/teleop.py --iceoryx-prefix try_
"""

import argparse
import math
import time

import servoloop_client as sc

ap = argparse.ArgumentParser()
ap.add_argument("--robot", default="irb1400")
ap.add_argument("--iceoryx-prefix")
ap.add_argument("--duration", type=float, default=5.0)
args = ap.parse_args()

client = sc.Client(args.robot, args.iceoryx_prefix, node_name="servoloop-teleop")
start = time.monotonic()
while time.monotonic() - start < args.duration:
    t = time.monotonic() - start
    # 3 cm/s in a slowly turning direction of the base xy plane: a hand on a joystick.
    client.send_twist([0.03 * math.cos(0.5 * t), 0.03 * math.sin(0.5 * t), 0.0], [0.0, 0.0, 0.0])
    rates = client.latest_rates()
    if rates is not None:
        print(f"{t:5.2f} s  {sc.STATUS_NAMES.get(rates.status, '?'):<17} "
              + " ".join(f"{v:+.4f}" for v in rates.velocity[: rates.dof]))
    time.sleep(0.01)
