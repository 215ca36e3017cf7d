#!/usr/bin/env python3
"""Independent peer for `posewatch telemetry decode`: pymavlink (PyPI) reads the same tlog
(or DataFlash .bin: ATT, AHR2, POS, GPS) and prints the same CSV: one row per ATTITUDE,
ATTITUDE_QUATERNION (its angles as `zyx.rpy` gives them), LOCAL_POSITION_NED or
GLOBAL_POSITION_INT,
`t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m`.
The summary (packets, BAD_DATA) goes to stderr.

usage: pymavlink_decode.py FILE.tlog
"""
import math
import sys

from pymavlink import mavutil

from zyx import rpy


def dataflash(path):
    """ATT, AHR2, POS and GPS records of a DataFlash log, attitude in radians."""
    log = mavutil.mavlink_connection(path)
    records = 0
    while True:
        m = log.recv_msg()
        if m is None:
            break
        records += 1
        kind = m.get_type()
        if kind not in ("ATT", "AHR2", "POS", "GPS"):
            continue
        d = m.to_dict()
        boot = d["TimeMS"] if "TimeMS" in d else d["TimeUS"] // 1000
        att = ",".join(repr(math.radians(d[c])) for c in ("Roll", "Pitch", "Yaw")) if kind in ("ATT", "AHR2") else ",,"
        pos = ",".join(repr(float(d[c])) for c in ("Lat", "Lng", "Alt")) if kind in ("AHR2", "POS", "GPS") else ",,"
        print(f",{kind},{boot},{att},,,,{pos}")
    print(f"{records} records", file=sys.stderr)


def main():
    print("t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m")
    if sys.argv[1].endswith(".bin"):
        return dataflash(sys.argv[1])
    log = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega", robust_parsing=True)
    packets, bad = 0, 0
    while True:
        m = log.recv_msg()
        if m is None:
            break
        kind = m.get_type()
        if kind == "BAD_DATA":
            bad += len(m.get_msgbuf())
            continue
        packets += 1
        t = int(round(m._timestamp * 1e6))
        if kind == "ATTITUDE":
            print(f"{t},ATTITUDE,{m.time_boot_ms},{m.roll!r},{m.pitch!r},{m.yaw!r},,,,,,")
        elif kind == "ATTITUDE_QUATERNION":
            r = rpy(m.q1, m.q2, m.q3, m.q4)
            print(f"{t},ATTITUDE_QUATERNION,{m.time_boot_ms},{r[0]!r},{r[1]!r},{r[2]!r},,,,,,")
        elif kind == "LOCAL_POSITION_NED":
            print(f"{t},LOCAL_POSITION_NED,{m.time_boot_ms},,,,{m.x!r},{m.y!r},{m.z!r},,,")
        elif kind == "GLOBAL_POSITION_INT":
            print(f"{t},GLOBAL_POSITION_INT,{m.time_boot_ms},,,,,,,{m.lat * 1e-7!r},{m.lon * 1e-7!r},{m.alt * 1e-3!r}")
    print(f"{packets} packets, {bad} bad bytes", file=sys.stderr)


if __name__ == "__main__":
    main()
