#!/usr/bin/env python3
"""Independent peer for `posewatch calibrate`: OpenCV's own calibrateCamera (Python bindings)
on the views a posewatch camera file names, with corners found as opencv_board.py finds them
and the same flags. Prints a JSON object: fx, fy, cx, cy, dist, rms, per_view.

usage: opencv_calibrate.py CAMERA.yml COLSxROWS SQUARE_M DETECTOR [fix-aspect-ratio] [zero-tangent-dist] [lens rational|prism]
"""
import json
import sys

import cv2
import numpy as np

from opencv_board import corners


def main():
    camera, size, square, detector, options = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4], sys.argv[5:]
    cols, rows = (int(v) for v in size.split("x"))
    fs = cv2.FileStorage(camera, cv2.FILE_STORAGE_READ)
    node = fs.getNode("view_names")
    names = [node.at(i).string() for i in range(node.size())]
    obj = np.array([[i * square, j * square, 0.0] for j in range(rows) for i in range(cols)], np.float32)
    objects, images, shape = [], [], None
    for name in names:
        gray = cv2.cvtColor(cv2.imread(name, cv2.IMREAD_COLOR), cv2.COLOR_BGR2GRAY)
        c = corners(gray, cols, rows, detector)
        if c is None:
            sys.exit(f"{name}: no board, where posewatch found one")
        objects.append(obj)
        images.append(c)
        shape = gray.shape[::-1]
    flags = 0
    if "fix-aspect-ratio" in options:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if "zero-tangent-dist" in options:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    if "rational" in options:
        flags |= cv2.CALIB_RATIONAL_MODEL
    if "prism" in options:
        flags |= cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL
    rms, k, d, _, _, _, _, per_view = cv2.calibrateCameraExtended(objects, images, shape, np.eye(3), None, flags=flags)
    print(json.dumps({"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2], "dist": d.ravel().tolist(), "rms": rms, "per_view": per_view.ravel().tolist()}))


if __name__ == "__main__":
    main()
