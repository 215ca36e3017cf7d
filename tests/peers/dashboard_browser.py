#!/usr/bin/env python3
"""Drives Debian's chromium (headless) over the DevTools protocol at a posewatch dashboard,
through a TCP proxy of its own so that the link between browser and dashboard can be cut
as a network would cut it. Prints one JSON document: what the page showed over time, what
it showed at the end (every element with a data-key), the samples it holds, and the delays
it measured between compare's send and its own receipt.

    dashboard_browser.py URL [--cut-after S --cut-for S] [--screenshot PNG --screenshot-at S]

The proxy: the browser talks to 127.0.0.1:P, which forwards to URL's host and port. A cut
closes every forwarded connection and refuses new ones until it ends.
"""

import argparse
import base64
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request

import websocket  # websocket-client


class Proxy:
    def __init__(self, upstream):
        self.upstream = upstream
        self.listener = socket.socket()
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.listener.listen(16)
        self.lock = threading.Lock()
        self.live = []
        self.open = True
        threading.Thread(target=self.accept, daemon=True).start()

    def accept(self):
        while True:
            try:
                client, _ = self.listener.accept()
            except OSError:
                time.sleep(0.05)
                continue
            if not self.open:
                client.close()
                continue
            try:
                server = socket.create_connection(self.upstream, timeout=5)
            except OSError:
                client.close()
                continue
            with self.lock:
                self.live += [client, server]
            for a, b in ((client, server), (server, client)):
                threading.Thread(target=self.pump, args=(a, b), daemon=True).start()

    @staticmethod
    def pump(src, dst):
        try:
            while True:
                data = src.recv(65536)
                if not data:
                    break
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def cut(self):
        """As a network going away: every connection reset, new ones refused."""
        self.open = False
        with self.lock:
            for s in self.live:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                    s.close()
                except OSError:
                    pass
            self.live = []

    def restore(self):
        self.open = True


class Chromium:
    def __init__(self, width=1400, height=1050):
        self.dir = tempfile.mkdtemp(prefix="posewatch-chromium-")
        profile, tmp = os.path.join(self.dir, "profile"), os.path.join(self.dir, "tmp")
        os.mkdir(tmp)
        # Chromium puts its singleton folders (org.chromium.Chromium.*) in TMPDIR and leaves
        # them: given one inside this folder, they go when it does.
        self.proc = subprocess.Popen(
            ["chromium", "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--no-default-browser-check",
             "--remote-debugging-port=0", f"--user-data-dir={profile}", f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ, "TMPDIR": tmp})
        port_file = os.path.join(profile, "DevToolsActivePort")
        deadline = time.time() + 30
        while not (os.path.exists(port_file) and open(port_file).read().count("\n") >= 1):
            if time.time() > deadline or self.proc.poll() is not None:
                raise SystemExit("chromium did not open its DevTools port within 30 s")
            time.sleep(0.1)
        port = int(open(port_file).read().split("\n")[0])
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list"))
        page = next(t for t in targets if t["type"] == "page")
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=30, suppress_origin=True)
        self.next_id = 0
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)

    def call(self, method, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    def eval(self, expression):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def close(self):
        try:
            self.ws.close()
        except Exception:
            pass
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        shutil.rmtree(self.dir, ignore_errors=True)


LOOK = """JSON.stringify({received: posewatch.received, lastId: posewatch.lastId, connects: posewatch.connects,
  state: document.getElementById('state').textContent, ended: posewatch.ended, title: document.title,
  stats_samples: posewatch.stats ? posewatch.stats.samples : null, frame: posewatch.frame ? posewatch.frame.version : 0,
  stages: posewatch.health ? posewatch.health.stages.length : 0})"""

FINAL = """JSON.stringify({
  shown: [...document.querySelectorAll('[data-key]')].map(e => [e.dataset.key, e.dataset.dim === undefined ? null : Number(e.dataset.dim), e.dataset.value, e.textContent]),
  health: [...document.querySelectorAll('#health tbody tr')].map(r => [r.dataset.stage, r.children[1].textContent]),
  ids: posewatch.samples.map(s => s.id), lastId: posewatch.lastId, gaps: posewatch.gaps, latencies: posewatch.latencies,
  samples: posewatch.samples.map(s => ({t: s.t, t_camera: s.t_camera, revision: s.revision, concluded: s.concluded, drone: s.drone, camera: s.camera, deviation: s.deviation, band: s.band})),
  stats: posewatch.stats, frame: posewatch.frame, frame_loaded: document.getElementById('frame').naturalWidth})"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("--cut-after", type=float, default=0.0, help="seconds after the first sample")
    ap.add_argument("--cut-for", type=float, default=4.0)
    ap.add_argument("--screenshot")
    ap.add_argument("--screenshot-at", type=float, default=20.0, help="seconds after the first sample")
    ap.add_argument("--timeout", type=float, default=150.0)
    a = ap.parse_args()
    u = urllib.parse.urlparse(a.url)
    proxy = Proxy((u.hostname, u.port))
    browser = Chromium()
    timeline, cut = [], {}
    try:
        browser.call("Page.enable")
        # The token, where the dashboard needs one, goes in the first request only: the page
        # keeps it as a cookie for its stream and frames.
        browser.call("Page.navigate", url=f"http://127.0.0.1:{proxy.port}/" + (f"?{u.query}" if u.query else ""))
        start, first = time.time(), None
        while time.time() - start < a.timeout:
            try:
                look = json.loads(browser.eval(LOOK))
            except RuntimeError:
                time.sleep(0.2)  # the page is still loading
                continue
            look["t"] = time.time() - start
            timeline.append(look)
            if look["received"] > 0 and first is None:
                first = time.time()
            since = time.time() - first if first else -1
            if a.cut_after > 0 and since >= a.cut_after and not cut:
                proxy.cut()
                # What was already on its way when the link went has arrived by now.
                time.sleep(0.5)
                at = json.loads(browser.eval(LOOK))
                cut = {"at_id": at["lastId"], "connects_before": at["connects"]}
                time.sleep(a.cut_for - 0.5)
                during = json.loads(browser.eval(LOOK))
                cut.update(state_during=during["state"], id_during=during["lastId"])
                proxy.restore()
            if a.screenshot and since >= a.screenshot_at and not os.path.exists(a.screenshot):
                shot = browser.call("Page.captureScreenshot", format="png")
                with open(a.screenshot, "wb") as f:
                    f.write(base64.b64decode(shot["data"]))
            if look["ended"]:
                break
            time.sleep(0.2)
        final = json.loads(browser.eval(FINAL))
    finally:
        browser.close()
    json.dump({"timeline": timeline, "cut": cut, "final": final}, sys.stdout)


if __name__ == "__main__":
    main()
