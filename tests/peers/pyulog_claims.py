#!/usr/bin/env python3
"""Independent peer for what a ULog's local position claims of its uncertainty: PX4's own
pyulog (PyPI) reads vehicle_local_position (instance 0) and prints, per sample in log
order, `t_log_us,eph,epv` (floats as repr(), which round-trips).

usage: pyulog_claims.py FILE.ulg
"""
import sys

from pyulog import ULog


def main():
    log = ULog(sys.argv[1], ["vehicle_local_position"])
    print("t_log_us,eph,epv")
    for d in log.data_list:
        if d.name == "vehicle_local_position" and d.multi_id == 0:
            for t, h, v in zip(d.data["timestamp"], d.data["eph"], d.data["epv"]):
                print(f"{int(t)},{float(h)!r},{float(v)!r}")


if __name__ == "__main__":
    main()
