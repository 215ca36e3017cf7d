#!/usr/bin/env python3
"""Independent peer for `posewatch rpe`: evo (PyPI) computes what `evo_rpe tum REF EST
--delta D --delta_unit f|m [--all_pairs] --t_max_diff S` prints, for the translation and the
rotation angle in degrees, through its own Python API, and writes the same JSON fields.

usage: evo_rpe.py REF.tum EST.tum DELTA f|m all|consecutive T_MAX_DIFF
"""
import json
import sys

from evo.core import metrics, sync
from evo.tools import file_interface


def main():
    ref_path, est_path = sys.argv[1], sys.argv[2]
    delta, unit, all_pairs, max_diff = float(sys.argv[3]), sys.argv[4], sys.argv[5] == "all", float(sys.argv[6])
    ref = file_interface.read_tum_trajectory_file(ref_path)
    est = file_interface.read_tum_trajectory_file(est_path)
    ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff)
    delta_unit = {"f": metrics.Unit.frames, "m": metrics.Unit.meters}[unit]
    out = {"associated": ref.num_poses}
    for name, relation in [("rpe_translation_m", metrics.PoseRelation.translation_part),
                           ("rpe_rotation_deg", metrics.PoseRelation.rotation_angle_deg)]:
        rpe = metrics.RPE(relation, delta=delta, delta_unit=delta_unit, all_pairs=all_pairs)
        rpe.process_data((ref, est))
        out[name] = {k: float(v) for k, v in rpe.get_all_statistics().items()}
        out["pairs"] = len(rpe.error)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
