#!/usr/bin/env python3
"""Writes a small ULog as a PX4 vehicle with GPS and no local position would log it, with
Python's struct alone (the ULog spec: header, flag bits, formats, subscriptions, samples):
200 vehicle_attitude (q float[4]) and 50 vehicle_global_position (lat, lon double; alt
float; padding after it, which PX4 leaves out of each sample, as here), a second vehicle_attitude instance that must be ignored, and a
parameter and a logged string between samples. pyulog_decode.py reads it as the peer.

usage: ulog_write_gps.py OUT.ulg
"""
import math
import struct
import sys


def message(kind, body):
    return struct.pack("<HB", len(body), ord(kind)) + body


def main():
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 1000))
    out += message("B", bytes(8) + bytes(8) + bytes(24))
    out += message("F", b"vehicle_attitude:uint64_t timestamp;float[4] q;uint8_t[4] _padding0;")
    out += message("F", b"vehicle_global_position:uint64_t timestamp;double lat;double lon;float alt;uint8_t[4] _padding0;")
    out += message("I", bytes([len(b"char[5] sys_name")]) + b"char[5] sys_name" + b"PX4  ")
    out += message("A", struct.pack("<BH", 0, 3) + b"vehicle_attitude")
    out += message("A", struct.pack("<BH", 1, 4) + b"vehicle_attitude")
    out += message("A", struct.pack("<BH", 0, 5) + b"vehicle_global_position")
    for k in range(200):
        t = 5_000_000 + 10_000 * k
        roll, pitch, yaw = 0.1 * math.sin(0.05 * k), 0.02, 1.0 + 0.01 * k
        cr, sr, cp, sp, cy, sy = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2), math.cos(yaw / 2), math.sin(yaw / 2)
        q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
        out += message("D", struct.pack("<HQ4f", 3, t, *q))
        out += message("D", struct.pack("<HQ4f", 4, t, 1.0, 0.0, 0.0, 0.0))
        if k % 4 == 0:
            out += message("D", struct.pack("<HQddf", 5, t + 1, 47.397742 + 1e-6 * k, 8.545594 - 2e-6 * k, 488.0 + 0.1 * k))
        if k == 100:
            out += message("L", struct.pack("<BQ", ord("6"), t) + b"halfway")
    with open(sys.argv[1], "wb") as f:
        f.write(out)


if __name__ == "__main__":
    main()
