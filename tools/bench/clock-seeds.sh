#!/bin/sh
# The clock over seeds (issue 33): generated 40 s hovering flights, the attitude stamped 4 ms
# and the position 7 ms after the instant they describe, on the camera's clock (so the clock
# offset is 4 ms and the position's lag 3 ms), with an exact drone, with the seed's errors
# (σ 0.15 m; 3.27°, 1.9°, 1.0°) wandering with a 2 s correlation time, with the demo's
# drone (the seed's errors, 3.27°, 1.9°, 2.0°, white at 200 Hz: `white`), or with one near
# the camera (1 mm; 0.2°, 0.2°, 0.02°, white: `near`, not run unless named); `posewatch compare`
# on each, and how far its clock offset is from the truth in its own σ, and its live
# estimates from the final one. Run from the repository's top folder:
#   tools/bench/clock-seeds.sh [POSEWATCH] [OUT] [SEED...]   (default seeds 1 to 10)
# KINDS="white" runs one kind alone.
set -e
pw=${1:-target/release/posewatch}; out=${2:-/tmp/posewatch-bench-clock}
if [ $# -ge 2 ]; then shift 2; else shift $#; fi
seeds=${*:-1 2 3 4 5 6 7 8 9 10}
cfg=$(pwd)/configs
mkdir -p "$out"
for kind in ${KINDS:-exact seedlike white}; do
  for s in $seeds; do
    d="$out/$kind$s"
    case $kind in
      exact) noise="--drone-noise-m 0,0,0 --drone-noise-deg 0,0,0" ;;
      seedlike) noise="--drone-noise-m 0.15,0.15,0.15 --drone-noise-deg 3.27,1.9,1.0 --drone-wander-s 2" ;;
      white) noise="--drone-noise-m 0.15,0.15,0.15 --drone-noise-deg 3.27,1.9,2.0" ;;
      near) noise="--drone-noise-m 0.001,0.001,0.001 --drone-noise-deg 0.2,0.2,0.02" ;;
    esac
    # shellcheck disable=SC2086
    [ -f "$d/done" ] || "$pw" synth --camera "$cfg/camera_640x480.yml" --board 4x5 --square 0.1 --trajectory flight --seconds 40 --format video $noise --attitude-delay 0.004 --position-delay 0.007 --camera-lag 0 --seed "$s" --out "$d" > /dev/null 2>&1 && touch "$d/done"
    "$pw" compare --video "$d/video.avi" --frame-times "$d/FRAMES.csv" --camera "$cfg/camera_640x480.yml" --board 4x5 --square 0.1 --board-mount "-0.15,0.2,0.08,180,0,0" --telemetry "$d/flight.tlog" --model "$cfg/error_model.json" --out "$d/cmp" -q > /dev/null 2>&1
    python3 - "$d/cmp/compare.json" "$kind$s" <<'PY'
import json, sys
truth_s = 0.004  # the attitude's stamp delay (synth --attitude-delay above)
d = json.load(open(sys.argv[1])); c = d["clock_evidence"]; e = d["time_offset_s"] - truth_s; s = d["time_offset_sigma_s"]
print(f'{sys.argv[2]}: offset {d["time_offset_s"]:+.4f} s, off by {1e3 * e:+.1f} ms = {e / s:+.2f} σ (σ {1e3 * s:.1f} ms: local {1e3 * c["local_sigma_s"]:.1f}, profile {1e3 * c["profile_sigma_s"]:.1f}); lag {1e3 * d["position_lag_s"]:+.1f} ms; drone σ ' + " ".join(f"{x:.3f}" for x in d["drone_sigma"]) + "; inside the band " + " ".join(f"{x:.3f}" for x in d["inside_band_fraction"]))
# The live estimates (the last is the final pass's own): the first, at the warm-up's end,
# and the rest, each as far from the final offset as it is, in ms and in its own σ; and
# from the truth, in its own σ.
def far(xs):
    off = [abs(x["time_offset_s"] - d["time_offset_s"]) for x in xs]
    return f'{1e3 * max(off):.1f} ms, {max(o / max(x["time_offset_sigma_s"], 1e-9) for o, x in zip(off, xs)):.2f} σ'
live = d["estimates"][:-1]
if len(live) > 1:
    truth = [abs(x["time_offset_s"] - truth_s) / max(x["time_offset_sigma_s"], 1e-9) for x in live]
    print(f'  live from the final: the first {far(live[:1])}; the {len(live) - 1} after it at most {far(live[1:])}; from the truth at most {max(truth):.2f} σ, {sum(t <= 2 for t in truth)} of {len(live)} within 2σ')
PY
  done
done
