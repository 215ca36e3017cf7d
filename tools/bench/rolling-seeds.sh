#!/bin/sh
# The rolling-shutter solve over seeds (issue 34): for each seed, a 10 s hand-held session at
# 1.3–2.3 m through the field look (8 ms exposure, 25 ms readout, gain 4, soft lens, JPEG 75),
# posed through the camera file as it is (a global-shutter solve) and with `readout_ms: 25`
# (the rolling-shutter solve); the errors against the renderer's truth by pose_truth.py, over
# all frames and per tercile of the angular rate. Run from the repository's top folder:
#   tools/bench/rolling-seeds.sh [POSEWATCH] [OUT] [SEED...]   (default seeds 1 to 10)
set -e
pw=${1:-target/release/posewatch}; out=${2:-/tmp/posewatch-bench-rolling}
if [ $# -ge 2 ]; then shift 2; else shift $#; fi
seeds=${*:-1 2 3 4 5 6 7 8 9 10}
here=$(pwd)/tools/bench; cam=$(pwd)/configs/camera_640x480.yml
mkdir -p "$out"
{ cat "$cam"; echo "readout_ms: 25."; } > "$out/camera_rolling.yml"
for s in $seeds; do
  d="$out/s$s"
  [ -f "$d/done" ] || { "$pw" synth --camera "$cam" --board 4x5 --square 0.1 --trajectory handheld --near 1.3 --far 2.3 --seconds 10 --seed "$s" --look field --format mjpeg --out "$d" > /dev/null 2>&1 && touch "$d/done"; }
  for solve in global rolling; do
    c=$cam; [ $solve = rolling ] && c="$out/camera_rolling.yml"
    "$pw" pose --camera "$c" --board 4x5 --square 0.1 --out "$d/poses_$solve.csv" "$d/video.avi" > /dev/null 2>&1
    printf 'seed %s %s: ' "$s" "$solve"; python3 "$here/pose_truth.py" "$d/poses_$solve.csv" "$d/truth.csv"
  done
done
