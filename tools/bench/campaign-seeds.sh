#!/bin/sh
# The six-condition campaign over seeds (issue 37): for each seed, the seed's six conditions
# (hover at 1 and 2 m, yaw held at 0, 22.5 and 45°) flown as six generated flights with the
# seed's drone (150 mm; 3.27°, 1.9°, 1.0°) but for the two differences given on purpose (down
# σ 1.5× at 2 m, yaw σ 2× at 45°), each compared, then `posewatch campaign` over them.
# campaign_tally.py then counts the given differences found (p < 0.01) and the null
# dimensions where none was found (p > 0.05). WANDER=S makes the drone's error wander with a
# correlation time of S seconds; SECONDS_ sets the flights' length (20). Run from the
# repository's top folder:
#   [WANDER=1 SECONDS_=40] tools/bench/campaign-seeds.sh [POSEWATCH] [OUT] [SEED...]   (default seeds 11 to 20)
set -e
pw=${1:-target/release/posewatch}; out=${2:-/tmp/posewatch-bench-campaign}
if [ $# -ge 2 ]; then shift 2; else shift $#; fi
seeds=${*:-11 12 13 14 15 16 17 18 19 20}
cam=$(pwd)/configs/camera_640x480.yml; model=$(pwd)/configs/error_model.json
for s in $seeds; do
  d="$out/seed$s"; mkdir -p "$d"; : > "$d/campaign.toml"; i=0
  for h in 1 2; do for y in 0 22.5 45; do
    i=$((i + 1)); down=0.15; [ $h = 2 ] && down=0.225; ys=1.0; [ $y = 45 ] && ys=2.0
    f="$d/h$h-yaw$y"
    "$pw" synth --camera "$cam" --board 4x5 --square 0.1 --trajectory flight --seconds "${SECONDS_:-20}" \
      --hover-height $h --hover-yaw $y --drone-noise-m 0.15,0.15,$down --drone-noise-deg 3.27,1.9,$ys \
      --drone-wander-s "${WANDER:-0}" --seed $((s * 10 + i)) --format video --out "$f" > /dev/null
    "$pw" compare -q --video "$f/video.avi" --frame-times "$f/FRAMES.csv" --camera "$cam" --board 4x5 \
      --square 0.1 --board-mount=-0.15,0.2,0.08,180,0,0 --telemetry "$f/flight.tlog" --model "$model" \
      --out "$f/compared"
    rm -f "$f/video.avi"
    printf '[[flight]]\nfolder = "h%s-yaw%s/compared"\nheight_m = %s\nyaw_deg = %s\n\n' $h $y $h $y >> "$d/campaign.toml"
  done; done
  "$pw" campaign "$d/campaign.toml" --out "$d/out" 2> /dev/null
done
python3 tools/bench/campaign_tally.py "$out"/seed*/out/report.json
