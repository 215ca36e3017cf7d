#!/usr/bin/env python3
"""The two-posts fusion as it was before 7e2df1f, recomputed from compare.csv: the posts'
deviations averaged by the inverse of their variances at each instant both saw, so the
drone's error is averaged over the two posts' reads of it. Prints, per run folder (as
tools/bench/posts-seeds.sh leaves them), that fusion's drone σ and post a's own, both as
the verdict takes it: sqrt(var(deviation) − mean(σ²)).

    python3 tools/bench/posts_averaged.py /tmp/posts-seeds/{1,2,3,4,5}
"""
import bisect
import csv
import json
import math
import sys

DIMS = ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"]


def samples(post):
    """(drone time, deviation, σ) of each sample the statistics used."""
    dt = json.load(open(post + "/compare.json"))["time_offset_s"]
    out = []
    for r in csv.DictReader(open(post + "/compare.csv")):
        if r["in_range"] == "1" or r.get("extrapolated") == "1":
            dev = [float(r["dev_" + d]) for d in DIMS]
            out.append((float(r["t_camera_s"]) + dt, dev, [float(r["sigma_" + d]) for d in DIMS]))
    return out


def drone_sigma(devs, sigmas, d):
    n = len(devs)
    mean = sum(x[d] for x in devs) / n
    var = sum((x[d] - mean) ** 2 for x in devs) / (n - 1)
    return math.sqrt(max(0.0, var - sum(s[d] ** 2 for s in sigmas) / n))


def averaged(a, b, within):
    times = [x[0] for x in b]
    devs, sigmas = [], []
    for t, dev, sig in a:
        k = bisect.bisect_left(times, t - within)
        near = [j for j in range(k, min(k + 3, len(b))) if abs(b[j][0] - t) < within]
        if not near:
            continue
        _, dev2, sig2 = b[min(near, key=lambda j: abs(b[j][0] - t))]
        w, w2 = [1 / s**2 for s in sig], [1 / s**2 for s in sig2]
        devs.append([(w[d] * dev[d] + w2[d] * dev2[d]) / (w[d] + w2[d]) for d in range(6)])
        sigmas.append([1 / math.sqrt(w[d] + w2[d]) for d in range(6)])
    return devs, sigmas


for run in sys.argv[1:]:
    a, b = samples(run + "/post-a"), samples(run + "/post-b")
    devs, sigmas = averaged(a, b, within=0.5 / 15.0)
    name = run.rstrip("/").split("/")[-1]
    print(name, "averaged", " ".join("%.4f" % drone_sigma(devs, sigmas, d) for d in range(6)), "over", len(devs))
    print(name, "post a  ", " ".join("%.4f" % drone_sigma([x[1] for x in a], [x[2] for x in a], d) for d in range(6)))
