#!/usr/bin/env python3
"""Independent peer for posewatch's pose pipeline: OpenCV's own Python bindings on the same
images, with the settings posewatch documents, written from DESIGN.md rather than from
posewatch's code.

- detectors: `sb` (findChessboardCornersSB, normalise) or `classic` (findChessboardCorners
  with adaptive threshold, normalise and fast check), both then cornerSubPix with a half
  window of 0.4 of the smallest corner spacing (2 to 6 px), 30 iterations or 0.001 px;
- the board orientation of DESIGN.md: the corner grid is mirrored if its x axis does not turn
  clockwise onto its y axis in the image, and turned by 180° if the squares whose indices sum
  to an even number are not the dark ones;
- solvers: OpenCV's iterative, ippe, sqpnp, or `ippe-lm`: both IPPE poses refined by
  solvePnPRefineLM (30 iterations or 1e-10), the one with the lower reprojection error kept.

Prints source,tx,ty,tz,rx,ry,rz,n for every image with a board.

usage: opencv_pose.py CAMERA.yml COLSxROWS SQUARE_M DETECTOR SOLVER IMAGE...
"""
import sys

import cv2
import numpy as np

SOLVERS = {"iterative": cv2.SOLVEPNP_ITERATIVE, "ippe": cv2.SOLVEPNP_IPPE, "sqpnp": cv2.SOLVEPNP_SQPNP}


def find(gray, cols, rows, detector):
    if detector == "sb":
        found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    else:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
    if found:
        g = corners.reshape(rows, cols, 2).astype(np.float64)
        spacing = min(np.linalg.norm(np.diff(g, axis=1), axis=2).min(), np.linalg.norm(np.diff(g, axis=0), axis=2).min())
        half = int(min(6, max(2, np.floor(0.4 * np.float32(spacing) + 0.5))))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)
        corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), criteria)
    return found, corners


def orient(gray, corners, cols, rows):
    g = corners.reshape(rows, cols, 2).copy()
    ex, ey = g[0, -1] - g[0, 0], g[-1, 0] - g[0, 0]
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:
        g = g[:, ::-1]
    centres = (g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:]) / 4
    grey = np.array([[gray[int(round(y)) - 1:int(round(y)) + 2, int(round(x)) - 1:int(round(x)) + 2].mean() for x, y in row] for row in centres])
    parity = np.add.outer(np.arange(rows - 1), np.arange(cols - 1)) % 2
    if grey[parity == 0].mean() > grey[parity == 1].mean():
        g = g[::-1, ::-1]
    return np.ascontiguousarray(g.reshape(-1, 1, 2))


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
        found, corners = find(gray, cols, rows, detector)
        if not found:
            continue
        corners = orient(gray, corners, cols, rows)
        rvec, tvec = solve(obj, corners, k, d, solver)
        name = path.rsplit("/", 1)[-1]
        t, r = tvec.ravel(), rvec.ravel()
        print(f"{name},{t[0]!r},{t[1]!r},{t[2]!r},{r[0]!r},{r[1]!r},{r[2]!r},{len(corners)}")


if __name__ == "__main__":
    main()
