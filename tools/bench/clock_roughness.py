#!/usr/bin/env python3
"""Why compare's clock fit is confidently wrong on a drone with white errors (issue 33).

A model of `flight::offsets`'s profile in six independent dimensions, with numpy only: the
demo's 30 s hover (yaw turning at 11.25 °/s for 2 s at 10 and 22 s; roll and pitch swaying
2° at 0.2 and 0.17 Hz; three dimensions with no motion), the drone's estimate at 200 Hz with
white errors (2.0°, 3.27°, 1.9°, and 1 unit in the still dimensions), smoothed over one frame
period as `QuadTrack::smoothed` does, the camera exact at 30 fps. Each dimension's cost over
the clock offsets is summed in units of its residual variance (the deviance that
`read_profile` reads), and its minimum is the estimate.

Three ways to form the cost, side by side over seeds:
- today's: the drone read at each camera time + dt. Which noisy drone samples a camera pose
  meets then depends on dt, so Σ noise² changes with dt by about √(2N) residual variances
  per dimension (tens of deviance units, where the motion's signal adds ~22 over a frame
  period): the profile is rough, its minimum lands where the noise happens to be small, and
  its spread is a few ms;
- the same deviance averaged over 65 ms of offsets;
- the camera resampled instead: the drone's samples fixed, the camera pose interpolated at
  each drone time − dt. The camera is the less noisy of the two, so nothing noisy moves with
  dt, and the profile is as smooth as the motion.

Run: python3 tools/bench/clock_roughness.py [--seeds 30]
"""
import argparse

import numpy as np

FPS, HZ, SECONDS = 30.0, 200.0, 30.0


def yaw(t):
    ph = t % 36
    return np.select(
        [ph < 10, ph < 12, ph < 22, ph < 24],
        [0 * ph, 11.25 * (ph - 10), 22.5 + 0 * ph, 22.5 + 11.25 * (ph - 22)],
        45.0 + 0 * ph,
    )


# (the truth at t, the drone's white error σ), per dimension.
DIMENSIONS = [
    (yaw, 2.0),
    (lambda t: 2 * np.sin(2 * np.pi * t / 5 + 0.3), 3.27),
    (lambda t: 2 * np.sin(2 * np.pi * t / 6 + 1.1), 1.9),
] + [(lambda t: 0 * t, 1.0)] * 3
GRID = np.arange(-0.2, 0.2001, 0.005)
CAMERA = np.arange(0.5, SECONDS - 0.5, 1 / FPS)


def deviance(residuals):
    """Each offset's rise over the lowest, in units of the residual variance there; the
    constant part of each dimension (the camera's pose in the launch frame) fitted out."""
    r = residuals - residuals.mean(axis=1, keepdims=True)
    cost = (r * r).sum(axis=1)
    return (cost - cost.min()) / (cost.min() / r.shape[1])


def estimates(seed, box_points=13):
    rng = np.random.default_rng(seed)
    t_drone = np.arange(0, SECONDS + 1, 1 / HZ)
    half = int(round(0.5 / FPS * HZ))
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    read_drone, resample_camera = 0.0, 0.0
    for truth, sigma in DIMENSIONS:
        drone = np.convolve(truth(t_drone) + sigma * rng.standard_normal(t_drone.size), kernel, "same")
        camera = truth(CAMERA)
        read_drone = read_drone + deviance(
            np.array([np.interp(CAMERA + dt, t_drone, drone) - camera for dt in GRID])
        )
        resample_camera = resample_camera + deviance(
            np.array([np.interp(CAMERA, t_drone, drone) - np.interp(CAMERA - dt, CAMERA, camera) for dt in GRID])
        )
    boxed = np.convolve(read_drone, np.ones(box_points) / box_points, "same")
    out = []
    for d in (read_drone, boxed, resample_camera):
        inner = slice(box_points, -box_points)
        k = inner.start + int(np.argmin(d[inner]))
        w = np.exp(-(d - d[k]) / 2)
        mean = (w * GRID).sum() / w.sum()
        spread = max(np.sqrt((w * (GRID - mean) ** 2).sum() / w.sum()), 0.002)
        out.append((GRID[k], spread))
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=30)
    a = p.parse_args()
    runs = np.array([estimates(s) for s in range(a.seeds)])
    print(f"truth 0 ms; {a.seeds} seeds; the σ each claims is the profile's spread (floor 2 ms)")
    for j, name in enumerate(["drone read at t + dt (today)", "  its deviance over 65 ms", "camera resampled"]):
        e, s = runs[:, j, 0], runs[:, j, 1]
        inside = int((np.abs(e) < 2 * s).sum())
        print(f"{name:30s} scatter {1e3 * e.std():5.1f} ms, claims {1e3 * np.median(s):4.1f} ms, truth within 2σ {inside}/{a.seeds}")


if __name__ == "__main__":
    main()
