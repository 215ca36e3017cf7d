#!/usr/bin/env python3
"""A live MAVLink sender for posewatch's link tests, with pymavlink (PyPI) packing the
packets: 200 ATTITUDE packets at about 200 Hz, MAVLink 2, with a few bytes of garbage
before every 10th. Prints `ready LINK` once the link is up, then, when done, the rows a
receiver must decode (message,time_boot_ms,roll,pitch,yaw) after a line `sent`.

  pty              a pseudo-terminal pair; LINK is the path of its far end
  udp HOST:PORT    datagrams to a listener
  tcp PORT         a server on 127.0.0.1:PORT that sends half, drops the connection,
                   accepts the reconnection and sends the rest
  replug PATH      a USB serial adapter unplugged and plugged back in: PATH is a symlink
                   to a pseudo-terminal (as udev's /dev/serial/by-id/ names are); half the
                   packets go through it, then that terminal is closed and PATH removed,
                   and 1 s later PATH names a new terminal, which gets the rest

usage: pymavlink_send.py pty | udp HOST:PORT | tcp PORT | replug PATH
"""
import os
import socket
import sys
import time
import tty

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

N = 200


def packets():
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    for k in range(N):
        msg = mav.MAVLink_attitude_message(5000 + 5 * k, 0.001 * k, -0.002 * k, 0.5, 0.0, 0.0, 0.0)
        raw = bytes(msg.pack(link))
        yield (b"\xfd\x07garbage" if k % 10 == 0 else b"") + raw, link.decode(bytearray(raw))


def main():
    mode = sys.argv[1]
    sent = []
    if mode == "pty":
        master, slave = os.openpty()
        print("ready", os.ttyname(slave), flush=True)
        time.sleep(1.5)
        for raw, m in packets():
            os.write(master, raw)
            sent.append(m)
            time.sleep(0.005)
        time.sleep(1.0)
    elif mode == "replug":
        path = sys.argv[2]

        def plug():
            master, slave = os.openpty()
            # Raw from the start: bytes written before the receiver opens the terminal (and
            # sets it raw) would otherwise be cooked by the line discipline.
            tty.setraw(slave)
            os.symlink(os.ttyname(slave), path)
            return master, slave

        master, slave = plug()
        print("ready", path, flush=True)
        time.sleep(1.5)
        for k, (raw, m) in enumerate(packets()):
            if k == N // 2:
                time.sleep(0.5)
                os.remove(path)
                os.close(master)
                os.close(slave)
                time.sleep(1.0)
                master, slave = plug()
                # The receiver retries with a backoff of at most 2 s.
                time.sleep(2.5)
            os.write(master, raw)
            sent.append(m)
            time.sleep(0.005)
        time.sleep(1.0)
        os.remove(path)
    elif mode == "udp":
        host, port = sys.argv[2].rsplit(":", 1)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        print("ready", sys.argv[2], flush=True)
        time.sleep(1.5)
        for raw, m in packets():
            s.sendto(raw, (host, int(port)))
            sent.append(m)
            time.sleep(0.005)
    elif mode == "tcp":
        server = socket.create_server(("127.0.0.1", int(sys.argv[2])))
        print("ready", f"127.0.0.1:{sys.argv[2]}", flush=True)
        conn, _ = server.accept()
        for k, (raw, m) in enumerate(packets()):
            if k == N // 2:
                conn.close()
                conn, _ = server.accept()
            conn.sendall(raw)
            sent.append(m)
            time.sleep(0.005)
        time.sleep(0.5)
        conn.close()
    print("sent")
    for m in sent:
        print(f"ATTITUDE,{m.time_boot_ms},{m.roll!r},{m.pitch!r},{m.yaw!r}")


if __name__ == "__main__":
    main()
