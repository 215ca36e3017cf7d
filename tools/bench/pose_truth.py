"""How far a session's camera poses are from the renderer's truth: the share of frames with the
whole board in view that were posed, and the median and 90th percentile of the translation
error (mm) and the rotation angle error (deg), over all posed frames and per tercile of the
board's angular rate. The truth's error by SciPy, not posewatch's frame helpers.
Usage: pose_truth.py POSES.csv TRUTH.csv [CORNERS]   (CORNERS: inner corners of the board, 20)"""
import csv
import sys

import numpy as np
from scipy.spatial.transform import Rotation


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


poses, truth = rows(sys.argv[1]), rows(sys.argv[2])
corners = int(sys.argv[3]) if len(sys.argv) > 3 else 20
truth = {r["source"]: r for r in truth}
whole = {s for s, t in truth.items() if t["board_present"] == "1" and int(t["corners_visible"]) == corners}
rvec = lambda r: Rotation.from_rotvec([float(r[k]) for k in ("rvec_x", "rvec_y", "rvec_z")])
err = []
for p in poses:
    t = truth[p["source"]]
    if not p.get("tx_m") or t["board_present"] != "1":
        continue
    dt = 1e3 * np.linalg.norm([float(p[k]) - float(t[k]) for k in ("tx_m", "ty_m", "tz_m")])
    da = np.degrees((rvec(t).inv() * rvec(p)).magnitude())
    rate = np.linalg.norm([float(t[k]) for k in ("omega_x_dps", "omega_y_dps", "omega_z_dps")])
    err.append((dt, da, rate, p["source"] in whole))
e = np.array(err, dtype=float)
posed_whole = int(e[:, 3].sum()) if len(e) else 0
line = lambda sel: f"translation {np.median(sel[:, 0]):.2f} (p90 {np.percentile(sel[:, 0], 90):.2f}) mm, rotation {np.median(sel[:, 1]):.3f} (p90 {np.percentile(sel[:, 1], 90):.3f})°"
print(f"posed {posed_whole}/{len(whole)} frames with the whole board ({posed_whole / max(1, len(whole)):.3f}); all {len(e)} posed: {line(e)}")
edges = np.percentile(e[:, 2], [0, 100 / 3, 200 / 3, 100])
for k in range(3):
    sel = e[(e[:, 2] >= edges[k]) & (e[:, 2] <= edges[k + 1])]
    print(f"  rate {edges[k]:.0f}–{edges[k + 1]:.0f} °/s ({len(sel)}): {line(sel)}")
