#!/usr/bin/env python3
"""A vehicle on a signed UDP link, replayed from a tlog (pymavlink, PyPI, packs and signs):
every packet of the tlog is decoded and sent again signed with KEYHEX, at SPEED times the
pace it was logged at, to a listener at HOST:PORT. It starts once something is bound to
that port (it tries to bind it itself, and waits while it can).

With `hostile`, packets an attacker on the network or a second vehicle would send are
mixed in, each just after one of the vehicle's ATTITUDE packets (k counts those):
- k % 50 == 0:  ATTITUDE_QUATERNION with q = 0, signed with the key (not finite);
- k % 50 == 10: ATTITUDE with a NaN roll, signed (not finite);
- k % 50 == 20: ATTITUDE with time_boot_ms 4e9, signed (a time that jumped);
- k % 20 == 5:  ATTITUDE as system 1 with a roll of 0.5 rad, unsigned;
- k % 20 == 7:  the same signed with another key (forged);
- k % 20 == 9:  the last good packet sent again (a replay);
- k % 25 == 3:  a second vehicle (system 2), signed with the key: its ATTITUDE and
                LOCAL_POSITION_NED 50 m away.
Prints, when done, one JSON line of what it sent by kind.

usage: pymavlink_replay_udp.py TLOG HOST:PORT KEYHEX SPEED [hostile]
"""
import errno
import json
import math
import os
import socket
import struct
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from pymavlink_insert_hostile import ATTITUDE, records  # noqa: E402


def wait_for_listener(host, port, seconds=60):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind((host, port))
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                return
            raise
        finally:
            probe.close()
        time.sleep(0.05)
    raise SystemExit(f"nothing listened on {host}:{port} within {seconds} s")


def signer(system, secret):
    link = mav.MAVLink(None, srcSystem=system, srcComponent=1)
    if secret is not None:
        link.signing.secret_key = secret
        link.signing.link_id = 0
        link.signing.timestamp = 1
        link.signing.sign_outgoing = True
    return link


def hostile_after(k, t_boot, vehicle, other, forger, plain, last, counts):
    """The attacker's packets after the vehicle's k-th ATTITUDE."""
    out = []

    def add(kind, raw):
        out.append(raw)
        counts[kind] += 1

    if k % 50 == 0:
        add("not_finite", mav.MAVLink_attitude_quaternion_message(t_boot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(vehicle))
    if k % 50 == 10:
        add("not_finite", mav.MAVLink_attitude_message(t_boot, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0).pack(vehicle))
    if k % 50 == 20:
        add("time_jump", mav.MAVLink_attitude_message(4_000_000_000, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(vehicle))
    if k % 20 == 5:
        add("unsigned", mav.MAVLink_attitude_message(t_boot, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0).pack(plain))
    if k % 20 == 7:
        add("bad_signature", mav.MAVLink_attitude_message(t_boot, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0).pack(forger))
    if k % 20 == 9:
        add("replayed", last)
    if k % 25 == 3:
        add("other_vehicle", mav.MAVLink_attitude_message(t_boot, 0.5, -0.3, 2.0, 0.0, 0.0, 0.0).pack(other))
        add("other_vehicle", mav.MAVLink_local_position_ned_message(t_boot, 50.0, -40.0, -10.0, 0.0, 0.0, 0.0).pack(other))
    return [bytes(p) for p in out]


def main():
    tlog, at, key, speed = sys.argv[1], sys.argv[2], bytes.fromhex(sys.argv[3]), float(sys.argv[4])
    hostile = len(sys.argv) > 5 and sys.argv[5] == "hostile"
    host, port = at.rsplit(":", 1)
    to = (host, int(port))
    wait_for_listener(*to)
    parser = mav.MAVLink(None)
    vehicle, other = signer(1, key), signer(2, key)
    forger, plain = signer(1, bytes(32 - len(b"not the key")) + b"not the key"), signer(1, None)
    counts = {"vehicle": 0, "not_finite": 0, "time_jump": 0, "unsigned": 0, "bad_signature": 0, "replayed": 0, "other_vehicle": 0}
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    start, t0, k = time.monotonic(), None, 0
    for stamp, packet, msgid, sysid in records(open(tlog, "rb").read()):
        t_log = struct.unpack(">Q", stamp)[0] / 1e6
        t0 = t_log if t0 is None else t0
        wait = start + (t_log - t0) / speed - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        msg = parser.decode(bytearray(packet))
        raw = bytes(msg.pack(vehicle))
        s.sendto(raw, to)
        counts["vehicle"] += 1
        if hostile and msgid == ATTITUDE and sysid == 1:
            for p in hostile_after(k, msg.time_boot_ms, vehicle, other, forger, plain, raw, counts):
                s.sendto(p, to)
            k += 1
    print(json.dumps(counts), flush=True)


if __name__ == "__main__":
    main()
