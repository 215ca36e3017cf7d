#!/bin/bash
# The live graph idle on one core (one frame, then nothing from camera or drone), for each
# binary given, twice, alternating: CPU ticks and context switches (wake-ups) of the
# supervisor and every stage over W seconds (default 3), 4.5 s after start.
#   W=3 tools/bench/idle-wakeups.sh BINARY...
cd "$(dirname "$0")/../.."
W=${W:-3}
tmp=$(mktemp -d)
python3 -c "import cv2, numpy, sys; cv2.imwrite(sys.argv[1], numpy.full((480, 640), 128, numpy.uint8))" "$tmp/000000.png"
for round in 1 2; do
  for bin in "$@"; do
    taskset -c 0 "$bin" run configs/live-replay.toml --set "capture.source=images:$tmp/*.png" --set capture.fps=0.001 \
      --set capture.frame_times= --set telemetry.source=udp:127.0.0.1:45123 --out "$tmp/out" > "$tmp/log" 2>&1 &
    P=$!
    sleep 4.5
    PIDS="$P $(pgrep -P $P | tr '\n' ' ')"
    snap() { t=0; c=0; for p in $PIDS; do
        t=$((t + $(awk '{print $14+$15}' /proc/$p/stat 2>/dev/null || echo 0)))
        for tid in /proc/$p/task/*; do c=$((c + $(awk '/ctxt_switches/ {s+=$2} END {print s+0}' $tid/status 2>/dev/null || echo 0))); done
      done; echo "$t $c"; }
    read t0 c0 < <(snap); sleep "$W"; read t1 c1 < <(snap)
    alive=$(for p in $PIDS; do [ -e /proc/$p ] && echo x; done | wc -l)
    echo "$bin: $(echo $PIDS | wc -w) processes ($alive alive after), ${W} s: $((t1 - t0)) ticks, $(((c1 - c0) / W)) context switches/s"
    kill -INT $P; wait
  done
done
rm -rf "$tmp"
