#!/usr/bin/env python3
"""Independent peer for `posewatch rbf train`: Matlab's newrb (designrb) transcribed to
numpy line by line from its published algorithm, not from posewatch's code:

    P = radbas(dist(p', p) * b),  b = sqrt(-log(.5)) / spread
    e = ((P' * d)' .^ 2) ./ (dd * PP')        pick the column with the largest sum(e .^ 2)
    after each pick: W(:,k) = P(:,pick); P = P - W(:,k) * (W(:,k)' * P) / (W(:,k)' * W(:,k))
    the output layer [w2 b2] = t / [a1; ones]  (least squares), MSE = mean((t - a2) .^ 2)

Reads inputs and targets (CSV with a header), prints JSON: the sample indices picked as
centres, in order, and the MSE after 0, 1, 2, ... neurons.

usage: newrb.py X.csv T.csv SPREAD MAX_NEURONS GOAL
"""
import json
import sys

import numpy as np


def radbas(n):
    return np.exp(-(n ** 2))


def dist(w, p):
    # w: S x R, p: R x Q -> S x Q Euclidean distances
    return np.sqrt(((w[:, :, None] - p[None, :, :]) ** 2).sum(axis=1))


def solvelin2(a1, t):
    q = t.shape[1]
    x = np.vstack([a1, np.ones((1, q))])
    wb, *_ = np.linalg.lstsq(x.T, t.T, rcond=None)
    wb = wb.T
    return wb[:, :-1], wb[:, -1:]


def main():
    p = np.loadtxt(sys.argv[1], delimiter=",", skiprows=1, ndmin=2).T
    t = np.loadtxt(sys.argv[2], delimiter=",", skiprows=1, ndmin=2).T
    spread, mn, eg = float(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
    q = p.shape[1]
    b = np.sqrt(-np.log(0.5)) / spread
    P = radbas(dist(p.T, p) * b)
    PP = (P * P).sum(axis=0)
    d = t.T
    dd = (d * d).sum(axis=0)
    w2, b2 = solvelin2(np.zeros((0, q)), t)
    history = [float(((t - (w2 @ np.zeros((0, q)) + b2)) ** 2).mean())]
    left = list(range(q))
    used = []
    W = []
    for k in range(min(mn, q)):
        if history[-1] < eg:
            break
        if W:
            wj = W[-1]
            a = (wj @ P) / (wj @ wj)
            P = P - np.outer(wj, a)
            PP = (P * P).sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            e = ((P.T @ d).T ** 2) / np.outer(dd, PP)
        e[~np.isfinite(e)] = 0
        pick = int(np.argmax((e ** 2).sum(axis=0)))
        W.append(P[:, pick].copy())
        P = np.delete(P, pick, axis=1)
        PP = np.delete(PP, pick)
        used.append(left.pop(pick))
        w1 = p[:, used].T
        a1 = radbas(dist(w1, p) * b)
        w2, b2 = solvelin2(a1, t)
        history.append(float(((t - (w2 @ a1 + b2)) ** 2).mean()))
    print(json.dumps({"centres": used, "mse_history": history}))


if __name__ == "__main__":
    main()
