#!/usr/bin/env python3
"""Independent peer for posewatch's pose pipeline: OpenCV's own Python bindings on the same
images, with the settings posewatch documents, written from DESIGN.md rather than from
posewatch's code.

- corners as opencv_board.py finds and orders them (the detect stage's rules);
- solvers: OpenCV's iterative, ippe, sqpnp, or `ippe-lm`: both IPPE poses refined by
  solvePnPRefineLM (30 iterations or 1e-10), the one with the lower reprojection error kept.

Prints source,tx,ty,tz,rx,ry,rz,n for every image with a board.

usage: opencv_pose.py CAMERA.yml COLSxROWS SQUARE_M DETECTOR SOLVER IMAGE...
"""
import sys

import cv2
import numpy as np

from opencv_board import corners as board_corners

SOLVERS = {"iterative": cv2.SOLVEPNP_ITERATIVE, "ippe": cv2.SOLVEPNP_IPPE, "sqpnp": cv2.SOLVEPNP_SQPNP}


def solve(obj, corners, k, d, solver):
    if solver != "ippe-lm":
        ok, rvec, tvec = cv2.solvePnP(obj, corners, k, d, flags=SOLVERS[solver])
        return rvec, tvec
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, corners, k, d, flags=cv2.SOLVEPNP_IPPE)
    best = None
    for rvec, tvec in zip(rvecs, tvecs):
        rvec, tvec = cv2.solvePnPRefineLM(obj, corners, k, d, rvec, tvec, (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-10))
        proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
        err = float(((proj - corners) ** 2).sum())
        if best is None or err < best[0]:
            best = (err, rvec, tvec)
    return best[1], best[2]


def main():
    camera, size, square, detector, solver, images = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4], sys.argv[5], sys.argv[6:]
    cols, rows = (int(v) for v in size.split("x"))
    fs = cv2.FileStorage(camera, cv2.FILE_STORAGE_READ)
    k = fs.getNode("camera_matrix").mat()
    d = fs.getNode("distortion_coefficients").mat()
    obj = np.array([[i * square, j * square, 0.0] for j in range(rows) for i in range(cols)], np.float32)
    print("source,tx,ty,tz,rx,ry,rz,n")
    for path in images:
        gray = cv2.cvtColor(cv2.imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2GRAY)
        corners = board_corners(gray, cols, rows, detector)
        if corners is None:
            continue
        rvec, tvec = solve(obj, corners, k, d, solver)
        name = path.rsplit("/", 1)[-1]
        t, r = tvec.ravel(), rvec.ravel()
        print(f"{name},{t[0]!r},{t[1]!r},{t[2]!r},{r[0]!r},{r[1]!r},{r[2]!r},{len(corners)}")


if __name__ == "__main__":
    main()
