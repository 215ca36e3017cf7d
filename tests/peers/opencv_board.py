"""What both OpenCV peers share: corners found and ordered as DESIGN.md says, written from
DESIGN.md rather than from posewatch's code.

- detectors: `sb` (findChessboardCornersSB, normalise) or `classic` (findChessboardCorners
  with adaptive threshold and normalise), both then cornerSubPix with a half
  window of 0.4 of the smallest corner spacing (2 to 6 px), 30 iterations or 0.001 px;
- the board orientation: the corner grid is mirrored if its x axis does not turn clockwise
  onto its y axis in the image, and turned by 180° if the squares whose indices sum to an
  even number are not the dark ones.
"""
import cv2
import numpy as np


def corners(gray, cols, rows, detector):
    """The board's corners in DESIGN.md's order, or None."""
    found, c = find(gray, cols, rows, detector)
    return orient(gray, c, cols, rows) if found else None


def find(gray, cols, rows, detector):
    if detector == "sb":
        found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    else:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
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


