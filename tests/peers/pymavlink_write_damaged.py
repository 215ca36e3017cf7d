#!/usr/bin/env python3
"""Writes a damaged tlog with pymavlink (PyPI): 400 ATTITUDE packets, MAVLink 2, each after
its 8-byte big-endian time; random garbage (start bytes 0xFD and 0xFE among it, and cut-off
headers) between some records; the CRC of every 7th packet broken; the last packet cut in
half. Prints, as CSV in `posewatch telemetry decode`'s columns, exactly the packets that
survive intact: what a correct reader must return.

usage: pymavlink_write_damaged.py OUT.tlog SEED
"""
import os
import random
import struct
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402


def main():
    out, seed = sys.argv[1], int(sys.argv[2])
    rng = random.Random(seed)
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000_000_000
    kept = []
    with open(out, "wb") as f:
        for k in range(400):
            msg = mav.MAVLink_attitude_message(1000 + 10 * k, rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3), 0.0, 0.0, 0.0)
            raw = bytearray(msg.pack(link))
            t = t0 + 10_000 * k
            if rng.random() < 0.3:
                f.write(bytes(rng.choice([0xFD, 0xFE, rng.randrange(256)]) for _ in range(rng.randrange(1, 40))))
            if rng.random() < 0.1:
                f.write(bytes(raw[:rng.randrange(1, 10)]))
            broken = k % 7 == 3
            if broken:
                raw[-1] ^= 0x5A
            last = k == 399
            f.write(struct.pack(">Q", t))
            f.write(bytes(raw[: len(raw) // 2]) if last else bytes(raw))
            if not broken and not last:
                m = link.decode(bytearray(raw))
                kept.append(f"{t},ATTITUDE,{m.time_boot_ms},{m.roll!r},{m.pitch!r},{m.yaw!r},,,,,,,,,,,,")
    print("t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m,claimed_n_m,claimed_e_m,claimed_d_m,claimed_roll_rad,claimed_pitch_rad,claimed_yaw_rad")
    print("\n".join(kept))


if __name__ == "__main__":
    main()
