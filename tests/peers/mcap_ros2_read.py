#!/usr/bin/env python3
"""Independent peer for posewatch's MCAP files: the `mcap` reader and `mcap-ros2-support`
(PyPI, Foxglove's own) open the file, check its profile, and decode every message with the
schema the file carries. Prints one JSON object per message, in file order: topic, schema
name, log time, the header's stamp and frame id, and the message's numbers (pose position
and orientation x, y, z, w; covariance; vector; image format, size in bytes, and the width,
height and channels OpenCV decodes it to; a TFMessage's transforms, parent, child, stamp,
translation and rotation; an ImageAnnotations' points, their colour and size) and its
publish time; for a frame, OpenCV's own chessboard corners in it (see `chessboard`). The summary line carries each channel's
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
            out.update(describe(ros))
            print(json.dumps(out))


def describe(ros):
    """A decoded message's numbers, by the fields its type has."""
    out = {}
    if hasattr(ros, "transforms"):
        out["transforms"] = [{"parent": t.header.frame_id, "child": t.child_frame_id, "stamp": [t.header.stamp.sec, t.header.stamp.nanosec],
                              "translation": [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z],
                              "rotation": [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]} for t in ros.transforms]
        return out
    if hasattr(ros, "circles"):
        out["annotations"] = [{"stamp": [a.timestamp.sec, a.timestamp.nanosec], "type": a.type, "points": [[p.x, p.y] for p in a.points],
                               "color": [a.outline_color.r, a.outline_color.g, a.outline_color.b, a.outline_color.a], "thickness": a.thickness} for a in ros.points]
        out["circles"], out["texts"] = len(ros.circles), len(ros.texts)
        return out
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
            out["chessboard"] = chessboard(image)
    return out


def chessboard(image):
    """OpenCV's own corners of the README's board (4x5 inner corners) in a frame, refined
    to a tenth of a pixel, in OpenCV's pixels (the centre of the top-left pixel is 0, 0); None
    where it finds none."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    found, corners = cv2.findChessboardCorners(grey, (4, 5), cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 0.01))
    return corners.reshape(-1, 2).tolist()

if __name__ == "__main__":
    main()
