#!/usr/bin/env python3
"""Independent peer for `posewatch telemetry decode`: pymavlink (PyPI) reads the same tlog
(or DataFlash .bin: ATT, AHR2, POS, GPS) and prints the same CSV: one row per ATTITUDE,
ATTITUDE_QUATERNION (its angles as `zyx.rpy` gives them), LOCAL_POSITION_NED or
GLOBAL_POSITION_INT, and one per claim of the drone's own uncertainty (ODOMETRY's pose
covariance diagonal, LOCAL_POSITION_NED_COV's position variances, GPS_RAW_INT's h_acc/√2,
h_acc/√2, v_acc in mm; the square roots, by hand from MAVLink's field definitions):
`t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m,
claimed_n_m,claimed_e_m,claimed_d_m,claimed_roll_rad,claimed_pitch_rad,claimed_yaw_rad`.
The summary (packets, BAD_DATA) goes to stderr.

usage: pymavlink_decode.py FILE.tlog
"""
import math
import sys

from pymavlink import mavutil

from zyx import rpy

# The claim columns of a row that claims nothing.
NONE = ",,,,,,"


def sigma(variances):
    """The claim columns from variances (NaN or negative: nothing claimed)."""
    return "," + ",".join(repr(math.sqrt(v)) if v == v and v >= 0 else "" for v in variances)


def claim(m, kind):
    """The claim columns of a message that claims, or None."""
    if kind == "ODOMETRY":
        c = m.pose_covariance
        if c[0] != c[0]:
            return None
        return sigma([c[i] for i in (0, 6, 11, 15, 18, 20)])
    if kind == "LOCAL_POSITION_NED_COV":
        c = m.covariance
        if c[0] != c[0]:
            return None
        return sigma([c[0], c[9], c[17], math.nan, math.nan, math.nan])
    if kind == "GPS_RAW_INT":
        h, v = getattr(m, "h_acc", 0), getattr(m, "v_acc", 0)
        if h == 0 and v == 0:
            return None
        cell = lambda x: repr(x) if x == x else ""
        hs = h * 1e-3 / math.sqrt(2) if h else math.nan
        vs = v * 1e-3 if v else math.nan
        return "," + ",".join(cell(x) for x in (hs, hs, vs, math.nan, math.nan, math.nan))
    return None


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
        print(f",{kind},{boot},{att},,,,{pos}" + NONE)
    print(f"{records} records", file=sys.stderr)


def main():
    print("t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m,claimed_n_m,claimed_e_m,claimed_d_m,claimed_roll_rad,claimed_pitch_rad,claimed_yaw_rad")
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
            print(f"{t},ATTITUDE,{m.time_boot_ms},{m.roll!r},{m.pitch!r},{m.yaw!r},,,,,," + NONE)
        elif kind == "ATTITUDE_QUATERNION":
            r = rpy(m.q1, m.q2, m.q3, m.q4)
            print(f"{t},ATTITUDE_QUATERNION,{m.time_boot_ms},{r[0]!r},{r[1]!r},{r[2]!r},,,,,," + NONE)
        elif kind == "LOCAL_POSITION_NED":
            print(f"{t},LOCAL_POSITION_NED,{m.time_boot_ms},,,,{m.x!r},{m.y!r},{m.z!r},,," + NONE)
        elif kind == "GLOBAL_POSITION_INT":
            print(f"{t},GLOBAL_POSITION_INT,{m.time_boot_ms},,,,,,,{m.lat * 1e-7!r},{m.lon * 1e-7!r},{m.alt * 1e-3!r}" + NONE)
        elif claim(m, kind) is not None:
            print(f"{t},{kind},{m.time_usec // 1000},,,,,,,,," + claim(m, kind))
    print(f"{packets} packets, {bad} bad bytes", file=sys.stderr)


if __name__ == "__main__":
    main()
