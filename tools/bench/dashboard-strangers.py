#!/usr/bin/env python3
"""The dashboard's page load with strangers on it (issue 35): the time to load the page
(GET / whole, on a new connection), 20 times with no one else on the dashboard, then 20
times with 64 clients that never finish their request and 64 that hold an event stream
(or are refused one). Both in one run of the demo, side by side.

    tools/bench/dashboard-strangers.py target/release/posewatch WORKDIR
"""
import os, socket, statistics, subprocess, sys, time


def load(addr, token):
    """Seconds to load the page on a new connection: the whole answer, headers and body."""
    t0 = time.monotonic()
    s = socket.create_connection(addr, timeout=10)
    s.sendall(f"GET /?token={token} HTTP/1.1\r\nHost: {addr[0]}:{addr[1]}\r\nConnection: close\r\n\r\n".encode())
    data = b""
    while chunk := s.recv(65536):
        data += chunk
    s.close()
    assert data.startswith(b"HTTP/1.1 200"), data[:40]
    return time.monotonic() - t0


def loads(addr, token, n=20):
    times = [load(addr, token) for _ in range(n)]
    return {"p50_ms": 1e3 * statistics.median(times), "max_ms": 1e3 * max(times)}


def main():
    exe, work = sys.argv[1], sys.argv[2]
    out = os.path.join(work, "out")
    run = subprocess.Popen([exe, "run", "configs/demo.toml", "--out", out, "--force", "-q", "--set", "dashboard.listen=0.0.0.0:0"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url_file = os.path.join(out, "dashboard.url")
        for _ in range(600):
            if os.path.exists(url_file) and open(url_file).read().strip():
                break
            time.sleep(0.1)
        url = open(url_file).read().strip()
        host_port, token = url.removeprefix("http://").split("/?token=")
        host, port = host_port.rsplit(":", 1)
        addr = (host, int(port))
        time.sleep(2)
        alone = loads(addr, token)
        slow = []
        for _ in range(64):
            s = socket.create_connection(addr)
            s.sendall(b"GET / HTTP/1.1\r\nHo")
            slow.append(s)
        streams, refused = [], 0
        for _ in range(64):
            s = socket.create_connection(addr, timeout=5)
            s.sendall(f"GET /events HTTP/1.1\r\nHost: {host_port}\r\nCookie: posewatch_token={token}\r\n\r\n".encode())
            try:
                head = s.recv(12)
            except TimeoutError:
                sys.exit(f"stream {len(streams) + refused + 1}: no answer within 5 s ({len(streams)} held, {refused} refused)")
            if head[9:12] == b"200":
                streams.append(s)
            else:
                refused += 1
                s.close()
        crowded = loads(addr, token)
        print({"alone": alone, "with_64_slow_and_64_streaming": crowded, "streams_held": len(streams), "streams_refused": refused})
    finally:
        run.terminate()
        run.wait(timeout=30)


main()
