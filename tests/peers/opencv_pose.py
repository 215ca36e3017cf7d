#!/usr/bin/env python3
"""Independent peer for posewatch's pose pipeline: OpenCV's own Python bindings run
findChessboardCorners + cornerSubPix + solvePnP on the same images, with the same settings
posewatch documents (adaptive threshold, normalise, fast check; 11x11 sub-pixel window;
30 iterations or 0.001 px). Prints source,tx,ty,tz,rx,ry,rz,n for every image with a board.

usage: opencv_pose.py CAMERA.yml COLSxROWS SQUARE_M SOLVER IMAGE...
"""
import sys

import cv2
import numpy as np

SOLVERS = {"iterative": cv2.SOLVEPNP_ITERATIVE, "ippe": cv2.SOLVEPNP_IPPE, "sqpnp": cv2.SOLVEPNP_SQPNP}


def main():
    camera, size, square, solver, images = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4], sys.argv[5:]
    cols, rows = (int(v) for v in size.split("x"))
    fs = cv2.FileStorage(camera, cv2.FILE_STORAGE_READ)
    k = fs.getNode("camera_matrix").mat()
    d = fs.getNode("distortion_coefficients").mat()
    obj = np.array([[i * square, j * square, 0.0] for j in range(rows) for i in range(cols)], np.float32)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)
    print("source,tx,ty,tz,rx,ry,rz,n")
    for path in images:
        gray = cv2.cvtColor(cv2.imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2GRAY)
        found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
        if not found:
            continue
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)
        ok, rvec, tvec = cv2.solvePnP(obj, corners, k, d, flags=SOLVERS[solver])
        if ok:
            name = path.rsplit("/", 1)[-1]
            t, r = tvec.ravel(), rvec.ravel()
            print(f"{name},{t[0]!r},{t[1]!r},{t[2]!r},{r[0]!r},{r[1]!r},{r[2]!r},{len(corners)}")


if __name__ == "__main__":
    main()
