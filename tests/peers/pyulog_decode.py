#!/usr/bin/env python3
"""Independent peer for `posewatch telemetry decode FILE.ulg`: PX4's own pyulog (PyPI) reads
the log and prints the same CSV columns, one row per sample of vehicle_attitude,
vehicle_local_position and vehicle_global_position (instance 0), topic by topic, each in
its log order, and vehicle_odometry's claims:
`t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m,
claimed_n_m,claimed_e_m,claimed_d_m,claimed_roll_rad,claimed_pitch_rad,claimed_yaw_rad`:
a local position claims north and east eph/√2 and down epv (PX4's eph is √(σ_n² + σ_e²)),
an odometry the square roots of its position and orientation variances.
Roll, pitch and yaw come from the quaternion [w, x, y, z] as `zyx.rpy` turns it; floats
print as repr(), which round-trips.

usage: pyulog_decode.py FILE.ulg
"""
import math
import sys

from pyulog import ULog

from zyx import rpy

TOPICS = ("vehicle_attitude", "vehicle_local_position", "vehicle_global_position", "vehicle_odometry")


def cells(values):
    return ",".join(repr(v) if v == v else "" for v in values)


def main():
    log = ULog(sys.argv[1], TOPICS)
    print("t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m,claimed_n_m,claimed_e_m,claimed_d_m,claimed_roll_rad,claimed_pitch_rad,claimed_yaw_rad")
    for topic in TOPICS:
        sets = [d for d in log.data_list if d.name == topic and d.multi_id == 0]
        if not sets:
            continue
        d = sets[0].data
        for k, t in enumerate(d["timestamp"]):
            t = int(t)
            f = lambda name: float(d[name][k])
            att, pos, fix, claim = ",,", ",,", ",,", ",,,,,"
            if topic == "vehicle_attitude":
                att = ",".join(repr(a) for a in rpy(f("q[0]"), f("q[1]"), f("q[2]"), f("q[3]")))
            elif topic == "vehicle_local_position":
                pos = ",".join(repr(f(c)) for c in ("x", "y", "z"))
                h = f("eph") / math.sqrt(2)
                claim = cells([h, h, f("epv"), math.nan, math.nan, math.nan])
            elif topic == "vehicle_odometry":
                if "position_variance[0]" in d:
                    names = [f"position_variance[{k}]" for k in range(3)] + [f"orientation_variance[{k}]" for k in range(3)]
                else:
                    names = [f"pose_covariance[{i}]" for i in (0, 6, 11, 15, 18, 20)]
                claim = cells([math.sqrt(f(n)) if f(n) >= 0 else math.nan for n in names])
            else:
                fix = ",".join(repr(f(c)) for c in ("lat", "lon", "alt"))
            print(f"{t},{topic},{t // 1000},{att},{pos},{fix},{claim}")
    print(f"{sum(len(d.data['timestamp']) for d in log.data_list)} samples", file=sys.stderr)


if __name__ == "__main__":
    main()
