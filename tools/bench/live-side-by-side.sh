#!/bin/sh
# Two posewatch binaries side by side, alternating, twice each: `bench live` on one core and
# the demo pinned to one core. Run from the repository's top folder; results in OUT.
#   tools/bench/live-side-by-side.sh BEFORE_BINARY AFTER_BINARY OUT
set -e
before=$1; after=$2; out=$3
mkdir -p "$out"
for round in 1 2; do
  for v in before after; do
    eval bin=\$$v
    "$bin" bench live --cores 1 --seconds 60 --json "$out/$v-$round.json" > "$out/$v-$round.txt" 2>&1
    taskset -c 0 "$bin" run configs/demo.toml --out "$out/demo-$v-$round" -q > "$out/demo-$v-$round.txt" 2>&1
  done
done
