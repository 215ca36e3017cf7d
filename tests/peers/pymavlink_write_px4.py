#!/usr/bin/env python3
"""Writes a tlog as a PX4 vehicle's telemetry would fill it: pymavlink (PyPI) packs, with
the `common` dialect (PX4's message set) and MAVLink 2, 100 ATTITUDE_QUATERNION and 100
LOCAL_POSITION_NED at 50 Hz, a slow turn and climb, each record an 8-byte big-endian µs
timestamp and the packet. Quaternions come from the angles by the Z-Y-X product, so the
angles are known; pymavlink_decode.py reads them back on its own road.

usage: pymavlink_write_px4.py OUT.tlog
"""
import math
import os
import struct
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mav  # noqa: E402


def quaternion(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def main():
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000_000_000
    with open(sys.argv[1], "wb") as out:
        for k in range(100):
            boot = 10_000 + 20 * k
            q = quaternion(0.05 * math.sin(0.1 * k), -0.03, -3.0 + 0.06 * k)
            msgs = [mav.MAVLink_attitude_quaternion_message(boot, *q, 0.0, 0.0, 0.1), mav.MAVLink_local_position_ned_message(boot, 0.1 * k, -0.05 * k, -1.0 - 0.02 * k, 0.0, 0.0, 0.0)]
            for j, m in enumerate(msgs):
                out.write(struct.pack(">Q", t0 + boot * 1000 + j) + bytes(m.pack(link)))


if __name__ == "__main__":
    main()
