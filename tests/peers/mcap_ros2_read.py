#!/usr/bin/env python3
"""Independent peer for posewatch's MCAP files: the `mcap` reader and `mcap-ros2-support`
(PyPI, Foxglove's own) open the file, check its profile, and decode every message with the
schema the file carries. Prints one JSON object per message, in file order: topic, schema
name, log time, the header's stamp and frame id, and the message's numbers (pose position
and orientation x, y, z, w; covariance; vector; image format, size in bytes, and the width,
height and channels OpenCV decodes it to; a TFMessage's transforms, parent, child, stamp,
translation and rotation) and its publish time. The summary line carries each channel's
`offered_qos_profiles` metadata, parsed as YAML.

usage: mcap_ros2_read.py FILE.mcap
"""
import json
import sys

import yaml

import cv2
import numpy as np

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main():
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        qos = {c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"]) if "offered_qos_profiles" in c.metadata else None for c in summary.channels.values()}
        print(json.dumps({"profile": header.profile, "messages": summary.statistics.message_count, "channels": sorted(c.topic for c in summary.channels.values()), "qos": qos}))
        for schema, channel, message, ros in reader.iter_decoded_messages():
            out = {"topic": channel.topic, "schema": schema.name, "encoding": schema.encoding + "/" + channel.message_encoding, "log_time": message.log_time, "publish_time": message.publish_time}
            if hasattr(ros, "transforms"):
                out["transforms"] = [{"parent": t.header.frame_id, "child": t.child_frame_id, "stamp": [t.header.stamp.sec, t.header.stamp.nanosec],
                                      "translation": [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z],
                                      "rotation": [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]} for t in ros.transforms]
                print(json.dumps(out))
                continue
            out["stamp"] = [ros.header.stamp.sec, ros.header.stamp.nanosec]
            out["frame_id"] = ros.header.frame_id
            pose = getattr(ros, "pose", None)
            if pose is not None and hasattr(pose, "covariance"):
                out["covariance"] = list(pose.covariance)
                pose = pose.pose
            if pose is not None:
                out["position"] = [pose.position.x, pose.position.y, pose.position.z]
                out["orientation"] = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
            if hasattr(ros, "vector"):
                out["vector"] = [ros.vector.x, ros.vector.y, ros.vector.z]
            if hasattr(ros, "format"):
                out["format"] = ros.format
                out["bytes"] = len(ros.data)
                image = cv2.imdecode(np.frombuffer(bytes(ros.data), np.uint8), cv2.IMREAD_UNCHANGED)
                if image is not None:
                    out["image"] = [image.shape[1], image.shape[0], 1 if image.ndim == 2 else image.shape[2]]
            print(json.dumps(out))


if __name__ == "__main__":
    main()
