"""The share of an independent session's true errors inside ±2σ of its bands, per dimension,
for the in-range and the extrapolated poses apart, and the mean σ over the true RMS error.
The truth's error by SciPy: translation difference, then the Euler angles (R = Rz·Ry·Rx) of
R_true⁻¹·R_cam. With --terciles, the in-range and extrapolated poses together again per third
of the board's image speed (bands.csv's speed_px_s; poses without one left out).
Usage: bands_truth.py POSES.csv TRUTH.csv BANDS.csv [--terciles]"""
import csv
import sys

import numpy as np
from scipy.spatial.transform import Rotation


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


poses, truth, bands = (rows(p) for p in sys.argv[1:4])
truth = {r["source"]: r for r in truth}
kinds = {"in range": [], "extrapolated": []}
moving = []
for p, b in zip(poses, bands):
    t = truth[p["source"]]
    rot = lambda r: Rotation.from_rotvec([float(r[k]) for k in ("rvec_x", "rvec_y", "rvec_z")])
    angles = (rot(t).inv() * rot(p)).as_euler("ZYX", degrees=True)[::-1]
    err = [float(p[k]) - float(t[k]) for k in ("tx_m", "ty_m", "tz_m")] + list(angles)
    sigma = [float(b[k]) for k in ("sigma_tx_m", "sigma_ty_m", "sigma_tz_m", "sigma_roll_deg", "sigma_pitch_deg", "sigma_yaw_deg")]
    kinds["in range" if b["in_range"] == "1" else "extrapolated"].append((err, sigma))
    if b.get("speed_px_s"):
        moving.append((float(b["speed_px_s"]), err, sigma))
out = []
for name, v in kinds.items():
    if not v:
        out.append(f"{name}: none")
        continue
    e, s = np.array([a for a, _ in v]), np.array([b for _, b in v])
    inside = (np.abs(e) <= 2 * s).mean(0)
    ratio = s.mean(0) / np.sqrt((e ** 2).mean(0))
    out.append(f"{name} {len(v)}: inside ±2σ " + " ".join(f"{x:.3f}" for x in inside) + "; σ/RMS " + " ".join(f"{x:.2f}" for x in ratio))
print(" | ".join(out))
if "--terciles" in sys.argv[4:] and moving:
    v = np.array([m[0] for m in moving])
    e, s = np.array([m[1] for m in moving]), np.array([m[2] for m in moving])
    edges = np.quantile(v, [1 / 3, 2 / 3])
    third = (v >= edges[0]).astype(int) + (v >= edges[1]).astype(int)
    parts = []
    for k in range(3):
        m = third == k
        inside = (np.abs(e[m]) <= 2 * s[m]).mean(0)
        ratio = s[m].mean(0) / np.sqrt((e[m] ** 2).mean(0))
        parts.append(f"third {k + 1} ({v[m].min():.0f}–{v[m].max():.0f} px/s, {m.sum()}): inside " + " ".join(f"{x:.3f}" for x in inside) + "; σ/RMS " + " ".join(f"{x:.2f}" for x in ratio))
    print("  " + "\n  ".join(parts))
