#!/usr/bin/env python3
"""Independent peer for `posewatch align`: evo (PyPI) computes what `evo_ape tum REF EST
[-a] --t_max_diff S` prints, through its own Python API, and writes the same JSON fields.

usage: evo_ape.py REF.tum EST.tum se3|none T_MAX_DIFF
"""
import json
import sys

from evo.core import metrics, sync
from evo.tools import file_interface


def main():
    ref_path, est_path, align, max_diff = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    ref = file_interface.read_tum_trajectory_file(ref_path)
    est = file_interface.read_tum_trajectory_file(est_path)
    ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff)
    rotation, translation, scale = [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [0, 0, 0], 1.0
    if align == "se3":
        r, t, s = est.align(ref, correct_scale=False)
        rotation, translation, scale = r.tolist(), t.tolist(), float(s)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    stats = {k: float(v) for k, v in ape.get_all_statistics().items()}
    print(json.dumps({"pairs": ref.num_poses, "ape_translation_m": stats, "alignment": {"rotation": rotation, "translation_m": translation, "scale": scale}}))


if __name__ == "__main__":
    main()
