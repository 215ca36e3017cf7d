#!/usr/bin/env python3
"""Independent peer for posewatch's foxglove stage: a client of the Foxglove WebSocket
protocol (foxglove.websocket.v1), written from its spec on websocket-client (PyPI), that
decodes every message with the schema the server advertised, by mcap-ros2-support's decoder
(Foxglove's own), as tests/peers/mcap_ros2_read.py decodes a file.

It connects, reads serverInfo and the advertisements, subscribes to every channel as it is
advertised (subscription id 100 + the channel's id) and to channel 999999, which does not
exist; after UNSUBSCRIBE_AT seconds it unsubscribes from /posewatch/drone. After SECONDS it
prints one JSON object: the subprotocol the server chose, serverInfo, the channels, the
status messages, when it unsubscribed, and every message (topic, subscription id, receive
time, the time it came, and its numbers as mcap_ros2_read.describe gives them).

usage: foxglove_ws_client.py URL SECONDS UNSUBSCRIBE_AT
"""
import json
import os
import struct
import sys
import time

import websocket
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mcap_ros2_read import describe  # noqa: E402

SUBPROTOCOL = "foxglove.websocket.v1"


def main():
    url, seconds, unsubscribe_at = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    ws = websocket.create_connection(url, subprotocols=[SUBPROTOCOL], timeout=0.2)
    out = {"subprotocol": ws.getsubprotocol(), "server_info": None, "channels": {}, "status": [], "messages": [], "unsubscribed_at": None}
    decoders, factory = {}, DecoderFactory()
    start = time.monotonic()
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": 999999}]}))
    while time.monotonic() - start < seconds:
        now = time.monotonic() - start
        if out["unsubscribed_at"] is None and now >= unsubscribe_at:
            drone = [c for c in out["channels"].values() if c["topic"] == "/posewatch/drone"]
            if drone:
                ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [100 + drone[0]["id"]]}))
                out["unsubscribed_at"] = now
        try:
            opcode, data = ws.recv_data()
        except websocket.WebSocketTimeoutException:
            continue
        except websocket.WebSocketConnectionClosedException:
            out["closed_at"] = time.monotonic() - start
            break
        if opcode == websocket.ABNF.OPCODE_TEXT:
            msg = json.loads(data)
            if msg["op"] == "serverInfo":
                out["server_info"] = msg
            elif msg["op"] == "advertise":
                subs = []
                for c in msg["channels"]:
                    out["channels"][c["id"]] = c
                    schema = Schema(id=c["id"], name=c["schemaName"], encoding=c["schemaEncoding"], data=c["schema"].encode())
                    decoders[c["id"]] = (c["topic"], factory.decoder_for(c["encoding"], schema))
                    subs.append({"id": 100 + c["id"], "channelId": c["id"]})
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg["op"] == "status":
                out["status"].append(msg)
        elif opcode == websocket.ABNF.OPCODE_BINARY:
            op, sub, receive_ns = struct.unpack_from("<BIQ", data)
            topic, decode = decoders[sub - 100]
            m = {"topic": topic, "subscription": sub, "opcode": op, "receive_ns": receive_ns, "at": now}
            m.update(describe(decode(data[13:])))
            out["messages"].append(m)
    out["channels"] = list(out["channels"].values())
    print(json.dumps(out))


if __name__ == "__main__":
    main()
