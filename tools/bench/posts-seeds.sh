#!/bin/sh
# The two-posts demo (configs/demo-two-posts.toml) over seeds, then `posewatch report`: each
# post's drone and camera σ and the combined ones, a line each (x y z roll pitch yaw).
# Run from the repository: SEEDS="1 2 3 4 5" tools/bench/posts-seeds.sh
# PW: the binary (target/release/posewatch); OUT: where the runs go (/tmp/posts-seeds).
set -e
PW=${PW:-target/release/posewatch}
OUT=${OUT:-/tmp/posts-seeds}
mkdir -p "$OUT"
for s in ${SEEDS:-1 2 3}; do
  d="$OUT/$s"
  rm -rf "$d"
  "$PW" run configs/demo-two-posts.toml --out "$d" -q --set capture-a.seed=$((10 * s + 1)) \
    --set capture-b.seed=$((10 * s + 2)) --set telemetry.sim_seed="$s" > "$d.log" 2>&1
  "$PW" report "$d" >> "$d.log" 2>&1
  python3 - "$d" "$s" <<'PY'
import json, sys
d, s = sys.argv[1], sys.argv[2]
r = json.load(open(d + "/report.json"))
six = lambda v: " ".join("%.4f" % x for x in v)
for p in r["posts"]:
    print(s, p["post"], "clock %+.1f ms" % (1e3 * p["time_offset_s"]), "drone", six(p["drone_sigma"]), "camera", six(p["camera_sigma"]))
c = r["combined"]
print(s, "combined", "drone", six(c["drone_sigma"]), "camera", six(c["camera_sigma"]))
PY
done
