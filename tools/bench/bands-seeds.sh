#!/bin/sh
# The error model over seeds (issue 33): for each seed, a 45 s hand-held session (a hand that
# lingers and rushes, not uniform) studied against its motion capture, then an independent
# 20 s hand-held session (seed + 100) posed through the study's refined camera and banded by
# its model; the share of the true errors within ±2σ per dimension, for the in-range and the
# extrapolated poses apart, judged against the renderer's truth by bands_truth.py (SciPy's
# rotations, not posewatch's). Run from the repository's top folder:
#   tools/bench/bands-seeds.sh [POSEWATCH] [OUT] [SEED...]   (default seeds 2 3 4 7 8 9 10 11 12 13)
set -e
pw=${1:-target/release/posewatch}; out=${2:-/tmp/posewatch-bench-bands}
if [ $# -ge 2 ]; then shift 2; else shift $#; fi
seeds=${*:-2 3 4 7 8 9 10 11 12 13}
cam=$(pwd)/configs/camera_640x480.yml; here=$(pwd)/tools/bench
mkdir -p "$out"
for s in $seeds; do
  h="$out/h$s"; i="$out/i$s"
  # A session is made once (marked done when whole), so a rerun studies it again quickly.
  [ -f "$h/done" ] || { "$pw" synth --camera "$cam" --board 4x5 --square 0.1 --trajectory handheld --near 1.3 --far 2.3 --seconds 45 --seed "$s" --format video --mocap --out "$h" > /dev/null 2>&1 && touch "$h/done"; } &
  [ -f "$i/done" ] || { "$pw" synth --camera "$cam" --board 4x5 --square 0.1 --trajectory handheld --near 1.3 --far 2.3 --seconds 20 --seed $((s + 100)) --format video --out "$i" > /dev/null 2>&1 && touch "$i/done"; } &
  wait
  if ! "$pw" study accuracy "$h/study.toml" --out "$h/study" > "$h/study.log" 2>&1; then
    echo "seed $s: the study refused: $(tail -1 "$h/study.log")"; continue
  fi
  "$pw" pose --camera "$h/study/camera_refined.yml" --board 4x5 --square 0.1 --out "$i/poses.csv" "$i/video.avi" > /dev/null 2>&1
  "$pw" bands --model "$h/study/error_model.json" --poses "$i/poses.csv" --camera "$h/study/camera_refined.yml" --board 4x5 --square 0.1 --out "$i/bands.csv" > /dev/null 2>&1
  python3 - "$h/study/study.json" "$cam" <<'PY'
import json, re, sys
d = json.load(open(sys.argv[1])); t = d["training_set"]; b = t["box"]
# The renderer's focal length: the camera file's first number.
fx = float(re.search(r"camera_matrix:.*?data:\s*\[\s*([-0-9.e+]+)", open(sys.argv[2]).read(), re.S).group(1))
cut = ", ".join(f'{c["dimension"]} {c["kept"][0]:.3f}…{c["kept"][1]:.3f}' for c in b["cut"]) or "none"
print(f'study: fx {d["fx_px"]:.3f} (σ {d["sigma"]["fx_px"]:.3f}, off {(d["fx_px"] - fx) / d["sigma"]["fx_px"]:+.2f} σ) px; {t["samples"]} training samples; cut: {cut}; {b["poses_outside"]} of {b["poses"]} outside; rule {d["model"]["extrapolation"]["method"]}')
PY
  printf 'seed %s: ' "$s"; python3 "$here/bands_truth.py" "$i/poses.csv" "$i/truth.csv" "$i/bands.csv"
done
