#!/usr/bin/env python3
"""Independent peer for `posewatch telemetry decode`: pymavlink (PyPI) reads the same tlog
and prints the same CSV: one row per ATTITUDE, LOCAL_POSITION_NED or GLOBAL_POSITION_INT,
`t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m`.
The summary (packets, BAD_DATA) goes to stderr.

usage: pymavlink_decode.py FILE.tlog
"""
import sys

from pymavlink import mavutil


def main():
    log = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega", robust_parsing=True)
    print("t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m")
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
        elif kind == "LOCAL_POSITION_NED":
            print(f"{t},LOCAL_POSITION_NED,{m.time_boot_ms},,,,{m.x!r},{m.y!r},{m.z!r},,,")
        elif kind == "GLOBAL_POSITION_INT":
            print(f"{t},GLOBAL_POSITION_INT,{m.time_boot_ms},,,,,,,{m.lat * 1e-7!r},{m.lon * 1e-7!r},{m.alt * 1e-3!r}")
    print(f"{packets} packets, {bad} bad bytes", file=sys.stderr)


if __name__ == "__main__":
    main()
