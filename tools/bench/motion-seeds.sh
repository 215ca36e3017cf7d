#!/bin/sh
# The motion-aware error model over seeds (issue 34): for each seed, a 45 s hand-held session
# through the field look (8 ms exposure, 25 ms rolling-shutter readout, gain 4, soft lens,
# MJPEG 75) studied against its motion capture twice, with the motion factor (the default)
# and without it (`training.motion = false`, a model of the pose alone); then an independent
# 20 s field session (seed + 100) posed through the study's refined camera and banded by each
# model; the share of the true errors within ±2σ per dimension and per third of the board's
# image speed, judged against the renderer's truth by bands_truth.py (SciPy's rotations).
# With SOLVE=rolling the camera file says `readout_ms: 25.`, so the study and the independent
# poses are rolling-shutter solves. Run from the repository's top folder:
#   [SOLVE=rolling] tools/bench/motion-seeds.sh [POSEWATCH] [OUT] [SEED...]   (default seeds 1 to 10)
set -e
pw=${1:-target/release/posewatch}; out=${2:-/tmp/posewatch-bench-motion}
if [ $# -ge 2 ]; then shift 2; else shift $#; fi
seeds=${*:-1 2 3 4 5 6 7 8 9 10}
cam=$(pwd)/configs/camera_640x480.yml; here=$(pwd)/tools/bench
mkdir -p "$out"
for s in $seeds; do
  h="$out/h$s"; i="$out/i$s"
  # A session is made once (marked done when whole), so a rerun studies it again quickly.
  [ -f "$h/done" ] || { "$pw" synth --camera "$cam" --board 4x5 --square 0.1 --trajectory handheld --near 1.3 --far 2.3 --seconds 45 --seed "$s" --look field --format mjpeg --mocap --out "$h" > /dev/null 2>&1 && touch "$h/done"; } &
  [ -f "$i/done" ] || { "$pw" synth --camera "$cam" --board 4x5 --square 0.1 --trajectory handheld --near 1.3 --far 2.3 --seconds 20 --seed $((s + 100)) --look field --format mjpeg --out "$i" > /dev/null 2>&1 && touch "$i/done"; } &
  wait
  if [ "${SOLVE:-global}" = rolling ]; then
    { grep -v readout_ms "$h/camera_study.yml"; echo "readout_ms: 25."; } > "$h/camera_rolling.yml"
    sed 's/^camera = .*/camera = "camera_rolling.yml"/' "$h/study.toml" > "$h/study_rolling.toml"
    study="$h/study_rolling.toml"
  else
    study="$h/study.toml"
  fi
  { cat "$study"; printf '\n[training]\nmotion = false\n'; } > "$h/study_pose_only.toml"
  for model in motion pose_only; do
    toml="$study"; [ $model = pose_only ] && toml="$h/study_pose_only.toml"
    if ! "$pw" study accuracy "$toml" --out "$h/$model" > "$h/$model.log" 2>&1; then
      echo "seed $s $model: the study refused: $(tail -1 "$h/$model.log")"; continue
    fi
    [ $model = motion ] && "$pw" pose --camera "$h/motion/camera_refined.yml" --board 4x5 --square 0.1 --out "$i/poses.csv" "$i/video.avi" > /dev/null 2>&1
    "$pw" bands --model "$h/$model/error_model.json" --poses "$i/poses.csv" --camera "$h/motion/camera_refined.yml" --board 4x5 --square 0.1 --out "$i/bands_$model.csv" > /dev/null 2>&1
    printf 'seed %s %s: ' "$s" "$model"; python3 "$here/bands_truth.py" "$i/poses.csv" "$i/truth.csv" "$i/bands_$model.csv" --terciles
  done
  python3 - "$h/motion/study.json" "$h/mocap_truth.json" <<'PY'
import json, sys
d, t = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
m = d["model"]["motion"]
print(f'  study: fx {d["fx_px"]:.2f} (truth {t["fx_px"]:.2f}, {100 * (d["fx_px"] / t["fx_px"] - 1):+.3f} %); knees {m["knee_px_s"]} px/s; unknown speed {m["unknown_px_s"]:.0f} px/s')
PY
done
