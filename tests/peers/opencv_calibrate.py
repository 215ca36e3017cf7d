#!/usr/bin/env python3
"""Independent peer for `posewatch calibrate`: OpenCV's own calibrateCamera (Python bindings)
on the views a posewatch camera file names, with corners found as opencv_board.py finds them
and the same flags. Prints a JSON object: fx, fy, cx, cy, dist, rms, per_view, and
held_out: the RMS reprojection error of each view under a calibration from the views outside
its block (5 blocks in the file's order), its pose fitted by IPPE and then Levenberg-Marquardt.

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
    print(json.dumps({"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2], "dist": d.ravel().tolist(), "rms": rms, "per_view": per_view.ravel().tolist(),
                      "held_out": held_out(objects, images, shape, flags)}))


def held_out(objects, images, shape, flags, folds=5):
    n = len(images)
    folds = min(folds, n)
    sse, count = 0.0, 0
    for f in range(folds):
        held = range(f * n // folds, (f + 1) * n // folds)
        fitted = [i for i in range(n) if i not in held]
        _, k, d, _, _ = cv2.calibrateCamera([objects[i] for i in fitted], [images[i] for i in fitted], shape, np.eye(3), None, flags=flags)
        for i in held:
            _, r, t = cv2.solvePnP(objects[i], images[i], k, d, flags=cv2.SOLVEPNP_IPPE)
            r, t = cv2.solvePnPRefineLM(objects[i], images[i], k, d, r, t)
            projected, _ = cv2.projectPoints(objects[i], r, t, k, d)
            e = projected.reshape(-1, 2) - images[i].reshape(-1, 2)
            sse += float((e ** 2).sum())
            count += len(e)
    return (sse / count) ** 0.5


if __name__ == "__main__":
    main()
