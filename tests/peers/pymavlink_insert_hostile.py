#!/usr/bin/env python3
"""Copies a tlog, inserting packets as a MAVLink router or a bad link would deliver them
(made with pymavlink, PyPI), each just after one of the vehicle's own ATTITUDE packets and
stamped with its log time:
- every 50th: ATTITUDE_QUATERNION with q = 0 (normalised, NaN);
- every 50th + 10: ATTITUDE with a NaN roll;
- every 50th + 20: ATTITUDE with time_boot_ms 4e9 (a jump no clock makes);
- every 5th: a second vehicle (system 2), its ATTITUDE and LOCAL_POSITION_NED 50 m away.
The copy's records are otherwise byte for byte the input's. Prints the counts as JSON.

usage: pymavlink_insert_hostile.py IN.tlog OUT.tlog
"""
import json
import math
import os
import struct
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

ATTITUDE = 30


def records(data):
    """(log time bytes, packet bytes) per record: 8-byte big-endian µs, then one packet."""
    at = 0
    while at + 8 < len(data):
        stamp, p = data[at:at + 8], at + 8
        if data[p] == 0xFD:
            signed = data[p + 2] & 1
            n = 10 + data[p + 1] + 2 + (13 if signed else 0)
            msgid = data[p + 7] | data[p + 8] << 8 | data[p + 9] << 16
            sysid = data[p + 5]
        elif data[p] == 0xFE:
            n = 6 + data[p + 1] + 2
            msgid, sysid = data[p + 5], data[p + 3]
        else:
            raise SystemExit(f"byte {p}: not a packet's start (0x{data[p]:02x})")
        yield stamp, data[p:p + n], msgid, sysid
        at = p + n


def main():
    data = open(sys.argv[1], "rb").read()
    vehicle = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mav.MAVLink(None, srcSystem=2, srcComponent=1)
    counts = {"zero_quaternion": 0, "nan_roll": 0, "time_jump": 0, "other_vehicle": 0}
    k = 0
    with open(sys.argv[2], "wb") as out:
        for stamp, packet, msgid, sysid in records(data):
            out.write(stamp + packet)
            if msgid != ATTITUDE or sysid != 1:
                continue
            t_boot = struct.unpack_from("<I", packet, 10 if packet[0] == 0xFD else 6)[0]
            extra = []
            if k % 50 == 0:
                extra.append(mav.MAVLink_attitude_quaternion_message(t_boot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(vehicle))
                counts["zero_quaternion"] += 1
            if k % 50 == 10:
                extra.append(mav.MAVLink_attitude_message(t_boot, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0).pack(vehicle))
                counts["nan_roll"] += 1
            if k % 50 == 20:
                extra.append(mav.MAVLink_attitude_message(4_000_000_000, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(vehicle))
                counts["time_jump"] += 1
            if k % 5 == 0:
                extra.append(mav.MAVLink_attitude_message(t_boot, 0.5, -0.3, 2.0, 0.0, 0.0, 0.0).pack(other))
                extra.append(mav.MAVLink_local_position_ned_message(t_boot, 50.0, -40.0, -10.0, 0.0, 0.0, 0.0).pack(other))
                counts["other_vehicle"] += 2
            for p in extra:
                out.write(stamp + bytes(p))
            k += 1
    print(json.dumps(counts))


if __name__ == "__main__":
    main()
