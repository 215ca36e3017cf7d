#!/usr/bin/env python3
"""Independent peer for `posewatch telemetry decode FILE.ulg`: PX4's own pyulog (PyPI) reads
the log and prints the same CSV columns, one row per sample of vehicle_attitude,
vehicle_local_position and vehicle_global_position (instance 0), topic by topic, each in
its log order:
`t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m`.
Roll, pitch and yaw come from the quaternion [w, x, y, z] as `zyx.rpy` turns it; floats
print as repr(), which round-trips.

usage: pyulog_decode.py FILE.ulg
"""
import sys

from pyulog import ULog

from zyx import rpy

TOPICS = ("vehicle_attitude", "vehicle_local_position", "vehicle_global_position")


def main():
    log = ULog(sys.argv[1], TOPICS)
    print("t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m")
    for topic in TOPICS:
        sets = [d for d in log.data_list if d.name == topic and d.multi_id == 0]
        if not sets:
            continue
        d = sets[0].data
        for k, t in enumerate(d["timestamp"]):
            t = int(t)
            f = lambda name: float(d[name][k])
            att, pos, fix = ",,", ",,", ",,"
            if topic == "vehicle_attitude":
                att = ",".join(repr(a) for a in rpy(f("q[0]"), f("q[1]"), f("q[2]"), f("q[3]")))
            elif topic == "vehicle_local_position":
                pos = ",".join(repr(f(c)) for c in ("x", "y", "z"))
            else:
                fix = ",".join(repr(f(c)) for c in ("lat", "lon", "alt"))
            print(f"{t},{topic},{t // 1000},{att},{pos},{fix}")
    print(f"{sum(len(d.data['timestamp']) for d in log.data_list)} samples", file=sys.stderr)


if __name__ == "__main__":
    main()
