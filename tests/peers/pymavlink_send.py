#!/usr/bin/env python3
"""A live MAVLink sender for posewatch's link tests, with pymavlink (PyPI) packing the
packets: 200 ATTITUDE packets at about 200 Hz, MAVLink 2, with a few bytes of garbage
before every 10th. Prints `ready LINK` once the link is up, then, when done, the rows a
receiver must decode (message,time_boot_ms,roll,pitch,yaw) after a line `sent`.

  pty              a pseudo-terminal pair; LINK is the path of its far end
  udp HOST:PORT    datagrams to a listener
  tcp PORT         a server on 127.0.0.1:PORT that sends half, drops the connection,
                   accepts the reconnection and sends the rest
  vehicle-udp PORT [request]
                   a vehicle on 127.0.0.1:PORT that sends to the ground station it hears:
                   nothing until a HEARTBEAT from a GCS arrives, then its own HEARTBEAT
                   back, then (with `request`) nothing until REQUEST_DATA_STREAM asks for
                   attitude, then the packets; prints `heard ...` for each of those
  tcp-connect HOST:PORT
                   connects to a listener (trying for 5 s) and sends the packets
  signed HOST:PORT KEYHEX
                   datagrams to a listener, signed by pymavlink with KEYHEX (32 bytes),
                   where of every 5 one is unsigned, one signed with another key and one
                   the last good packet sent again (a replay); `sent` lists the good ones
  replug PATH      a USB serial adapter unplugged and plugged back in: PATH is a symlink
                   to a pseudo-terminal (as udev's /dev/serial/by-id/ names are); half the
                   packets go through it, then that terminal is closed and PATH removed,
                   and 1 s later PATH names a new terminal, which gets the rest

usage: pymavlink_send.py pty | udp HOST:PORT | tcp PORT | vehicle-udp PORT [request] | tcp-connect HOST:PORT | replug PATH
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


def signed(at, key):
    host, port = at.rsplit(":", 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    print("ready", at, flush=True)
    time.sleep(1.5)

    def signer(secret):
        link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        link.signing.secret_key = secret
        link.signing.link_id = 0
        link.signing.timestamp = 1
        link.signing.sign_outgoing = True
        return link

    good, forger, plain = signer(key), signer(bytes(32 - len(b"not the key")) + b"not the key"), mav.MAVLink(None, srcSystem=1, srcComponent=1)
    sent, last = [], None
    for k in range(N):
        msg = mav.MAVLink_attitude_message(5000 + 5 * k, 0.001 * k, -0.002 * k, 0.5, 0.0, 0.0, 0.0)
        kind = k % 5
        if kind == 1:
            raw = bytes(msg.pack(plain))
        elif kind == 2:
            raw = bytes(msg.pack(forger))
        elif kind == 3:
            raw = last
        else:
            raw = bytes(msg.pack(good))
            last = raw
            sent.append(mav.MAVLink(None).decode(bytearray(raw)))
        s.sendto(raw, (host, int(port)))
        time.sleep(0.005)
    return sent


def vehicle_udp(port, needs_request):
    """A vehicle that talks only to a ground station it has heard, as ArduPilot does on a
    UDP port it was told to send to, and (if `needs_request`) streams nothing until asked."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(10)
    print("ready", f"127.0.0.1:{port}", flush=True)
    parser = mav.MAVLink(None)
    vehicle = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = None
    while True:
        data, gcs = s.recvfrom(4096)
        msgs = parser.parse_buffer(data) or []
        beats = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.type == mav.MAV_TYPE_GCS]
        if beats:
            h = beats[0]
            print(f"heard HEARTBEAT type={h.type} sysid={h.get_srcSystem()} compid={h.get_srcComponent()}", flush=True)
            break
    beat = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mav.MAV_STATE_ACTIVE, 3)
    s.sendto(bytes(beat.pack(vehicle)), gcs)
    if needs_request:
        while True:
            data, gcs = s.recvfrom(4096)
            asked = [m for m in (parser.parse_buffer(data) or []) if m.get_type() == "REQUEST_DATA_STREAM"]
            if asked:
                r = asked[0]
                print(f"heard REQUEST_DATA_STREAM target={r.target_system}/{r.target_component} stream={r.req_stream_id} rate={r.req_message_rate} start={r.start_stop}", flush=True)
                break
            s.sendto(bytes(beat.pack(vehicle)), gcs)
    sent = []
    for raw, m in packets():
        s.sendto(raw, gcs)
        sent.append(m)
        time.sleep(0.005)
    return sent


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
    elif mode == "vehicle-udp":
        sent = vehicle_udp(int(sys.argv[2]), len(sys.argv) > 3 and sys.argv[3] == "request")
    elif mode == "signed":
        sent = signed(sys.argv[2], bytes.fromhex(sys.argv[3]))
    elif mode == "tcp-connect":
        host, port = sys.argv[2].rsplit(":", 1)
        print("ready", sys.argv[2], flush=True)
        deadline = time.time() + 5
        while True:
            try:
                conn = socket.create_connection((host, int(port)), timeout=1)
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.1)
        for raw, m in packets():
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
