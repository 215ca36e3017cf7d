#!/usr/bin/env python3
"""A rendered twin of OpenCV's stereo photographs, made by OpenCV alone (no posewatch code).

    opencv_stereo_twin.py PHOTOS_DIR OUT_DIR [--supersample N] [--noise SIGMA]

Every leftNN.jpg / rightNN.jpg pair in PHOTOS_DIR where OpenCV's own pipeline
(findChessboardCornersSB or findChessboardCorners, then cornerSubPix) finds the 9x6 board in both is measured: each camera
calibrated from its own views (25 mm squares, as posewatch assumes), each board pose solved.
The twin keeps those lenses and the left poses, and puts each right camera where ONE rigid
T_left_right (the pairs' mean) says: so in the twin, the spread of T_left_right over the pairs
is the error of whatever measured it, and nothing else. The board is a flat, exact print.

Each photograph's twin is rendered by sending every sub-pixel through the lens backwards
(cv2.undistortPointsIter) onto the board's plane, averaged over the pixel's area, blurred
(σ 0.7 px, which with the pixel's own box matches the photographs' edges), noised and written
at JPEG quality 50, the photographs' own quantisation table. OUT_DIR gets leftNN.jpg /
rightNN.jpg and truth.json (the rigid T_left_right, the lenses, the look).
"""
import json
import os
import sys

import cv2
import numpy as np

COLS, ROWS, SQUARE_M = 9, 6, 0.025
BLACK, WHITE, BACKGROUND = 22.0, 242.0, 90.0
# The print's white border around the outer squares, m.
MARGIN_M = 0.02
BLUR_PX = 0.7
JPEG_QUALITY = 50
SIZE = (640, 480)

BOARD = np.zeros((COLS * ROWS, 3), np.float32)
BOARD[:, :2] = np.mgrid[0:COLS, 0:ROWS].T.reshape(-1, 2) * SQUARE_M


def corners(path):
    grey = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if grey is None:
        sys.exit(f"{path}: not an image")
    # The sector-based detector, searching hard, finds the board in all of OpenCV's 26
    # photographs but left05.jpg; the classic one finds it there.
    ok, c = cv2.findChessboardCornersSB(grey, (COLS, ROWS), flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if not ok:
        ok, c = cv2.findChessboardCorners(grey, (COLS, ROWS))
    if not ok:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)
    return cv2.cornerSubPix(grey, c, (5, 5), (-1, -1), criteria)


def pairs(photos):
    names = sorted(f[4:-4] for f in os.listdir(photos) if f.startswith("left") and f.endswith(".jpg") and f[4:-4].isdigit())
    found = []
    for n in names:
        right = os.path.join(photos, f"right{n}.jpg")
        if not os.path.isfile(right):
            continue
        left_c, right_c = corners(os.path.join(photos, f"left{n}.jpg")), corners(right)
        if left_c is None or right_c is None:
            continue
        # The board is symmetric: make both lattices run the same way across the images.
        if (left_c[-1, 0] - left_c[0, 0]) @ (right_c[-1, 0] - right_c[0, 0]) < 0:
            right_c = right_c[::-1].copy()
        found.append((n, left_c, right_c))
    if len(found) < 3:
        sys.exit(f"{photos}: {len(found)} pairs with the board in both photographs; expected at least 3")
    return found


def calibrate(views):
    _, k, d, _, _ = cv2.calibrateCamera([BOARD] * len(views), views, SIZE, None, None)
    return k, d


def pose(c, k, d):
    _, r, t = cv2.solvePnP(BOARD, c, k, d)
    return cv2.Rodrigues(r)[0], t.ravel()


def chordal_mean(rotations):
    u, _, vt = np.linalg.svd(sum(rotations))
    return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt


class Renderer:
    def __init__(self, supersample, noise, seed):
        n = supersample
        ys, xs = np.mgrid[0 : SIZE[1] * n, 0 : SIZE[0] * n]
        # Sub-pixel centres, in OpenCV's convention (pixel centres at integers).
        self.points = np.stack([(xs + 0.5) / n - 0.5, (ys + 0.5) / n - 0.5], -1).reshape(-1, 1, 2).astype(np.float64)
        self.n, self.noise = n, noise
        self.rng = np.random.default_rng(seed)

    def render(self, k, d, r, t):
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 1e-12)
        ray = cv2.undistortPointsIter(self.points, k, d, None, None, criteria).reshape(-1, 2)
        ray = np.concatenate([ray, np.ones((len(ray), 1))], 1)
        # A camera-frame point λ·ray is R·X_board + t: in the board's frame, λ·Rᵀray − Rᵀt,
        # on the board's plane where its z is 0.
        ray_b, origin_b = ray @ r, r.T @ t
        lam = origin_b[2] / ray_b[:, 2]
        x, y = lam * ray_b[:, 0] - origin_b[0], lam * ray_b[:, 1] - origin_b[1]
        a, b = np.floor(x / SQUARE_M), np.floor(y / SQUARE_M)
        front = lam > 0
        squares = front & (a >= -1) & (a < COLS) & (b >= -1) & (b < ROWS)
        edge = MARGIN_M + SQUARE_M
        paper = front & (x > -edge) & (x < COLS * SQUARE_M - SQUARE_M + edge) & (y > -edge) & (y < ROWS * SQUARE_M - SQUARE_M + edge)
        value = np.where(paper, WHITE, BACKGROUND)
        value = np.where(squares & ((a + b) % 2 == 0), BLACK, value)
        image = value.reshape(SIZE[1], self.n, SIZE[0], self.n).mean((1, 3))
        image = cv2.GaussianBlur(image, (0, 0), BLUR_PX) + self.rng.normal(0.0, self.noise, image.shape)
        return np.clip(np.round(image), 0, 255).astype(np.uint8)


def main(argv):
    args, opts = [], {}
    it = iter(argv)
    for a in it:
        if a.startswith("--"):
            opts[a] = next(it, None)
        else:
            args.append(a)
    if len(args) != 2 or None in opts.values() or not set(opts) <= {"--supersample", "--noise"}:
        sys.exit(__doc__)
    photos, out = args
    supersample = int(opts.get("--supersample", 4))
    noise = float(opts.get("--noise", 3.0))
    found = pairs(photos)
    k_l, d_l = calibrate([p[1] for p in found])
    k_r, d_r = calibrate([p[2] for p in found])
    poses = [(pose(l, k_l, d_l), pose(r, k_r, d_r)) for _, l, r in found]
    # T_left_right = T_left_board · T_board_right, one per pair; the twin's is their mean.
    rotations = [rl @ rr.T for (rl, _), (rr, _) in poses]
    r_lr = chordal_mean(rotations)
    t_lr = np.mean([tl - rot @ tr for ((_, tl), (_, tr)), rot in zip(poses, rotations)], 0)
    os.makedirs(out, exist_ok=True)
    renderer = Renderer(supersample, noise, seed=1)
    quality = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    for (n, _, _), ((rl, tl), _) in zip(found, poses):
        # The right camera's board pose through the rigid transform: T_right_board = T_left_right⁻¹ · T_left_board.
        rr, tr = r_lr.T @ rl, r_lr.T @ (tl - t_lr)
        cv2.imwrite(os.path.join(out, f"left{n}.jpg"), renderer.render(k_l, d_l, rl, tl), quality)
        cv2.imwrite(os.path.join(out, f"right{n}.jpg"), renderer.render(k_r, d_r, rr, tr), quality)
    truth = {
        "pairs": [p[0] for p in found],
        "left_right": {"rotation": r_lr.tolist(), "translation_m": t_lr.tolist()},
        "left": {"camera_matrix": k_l.tolist(), "distortion": d_l.ravel().tolist()},
        "right": {"camera_matrix": k_r.tolist(), "distortion": d_r.ravel().tolist()},
        "look": {"black": BLACK, "white": WHITE, "blur_px": BLUR_PX, "noise": noise, "jpeg_quality": JPEG_QUALITY, "supersample": supersample},
    }
    with open(os.path.join(out, "truth.json"), "w") as f:
        json.dump(truth, f, indent=1)
    print(f"{len(found)} pairs rendered to {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
