#!/bin/sh
# A USB camera's frame times (issue 34): generated 40 s hovering flights of an exact drone
# (attitude stamped 4 ms and position 7 ms late), the frames' stamps late by |N(0, 3 ms)|,
# 2 % of frames dropped and 2 % repeated; `posewatch compare` on each, the clock offset against
# the truth (4 ms; the stamps' mean lateness, 2.4 ms, is indistinguishable from an offset),
# the stamps' jitter it found (the truth: 3·√(1 − 2/π) = 1.81 ms) and the band's share.
# Run from the repository's top folder:
#   tools/bench/usb-seeds.sh [POSEWATCH] [OUT] [SEED...]   (default seeds 1 2 3)
set -e
pw=${1:-target/release/posewatch}; out=${2:-/tmp/posewatch-bench-usb}
if [ $# -ge 2 ]; then shift 2; else shift $#; fi
seeds=${*:-1 2 3}
cfg=$(pwd)/configs
mkdir -p "$out"
for s in $seeds; do
  d="$out/usb$s"
  [ -f "$d/done" ] || { "$pw" synth --camera "$cfg/camera_640x480.yml" --board 4x5 --square 0.1 --trajectory flight --seconds 40 --format video --frame-jitter-ms 3 --drop 0.02 --repeat 0.02 --drone-noise-m 0,0,0 --drone-noise-deg 0,0,0 --attitude-delay 0.004 --position-delay 0.007 --camera-lag 0 --seed "$s" --out "$d" > /dev/null 2>&1 && touch "$d/done"; }
  "$pw" compare --video "$d/video.avi" --frame-times "$d/FRAMES.csv" --camera "$cfg/camera_640x480.yml" --board 4x5 --square 0.1 --board-mount "-0.15,0.2,0.08,180,0,0" --telemetry "$d/flight.tlog" --model "$cfg/error_model.json" --out "$d/cmp" -q > /dev/null 2>&1
  python3 - "$d/cmp/compare.json" "usb$s" <<'PY'
import json, sys
d = json.load(open(sys.argv[1])); e = d["time_offset_s"] - 0.004; s = d["time_offset_sigma_s"]
print(f'{sys.argv[2]}: offset off by {1e3 * e:+.1f} ms (σ {1e3 * s:.1f} ms); stamp jitter {1e3 * d.get("stamp_jitter_s", float("nan")):.2f} ms; position lag {1e3 * d["position_lag_s"]:+.1f} ms; {d["samples"]} samples; inside the band ' + " ".join(f"{x:.3f}" for x in d["inside_band_fraction"]))
PY
done
