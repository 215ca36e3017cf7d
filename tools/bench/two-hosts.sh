#!/bin/sh
# Pose messages over a host link on localhost (issue 16): a generated 40 s flight's video at
# its real pace through capture, detect and pose on host `post`, its poses recorded on host
# `ground`, the two linked by zenoh over localhost TCP; beside it, the same graph on one host,
# where record reads the poses over iceoryx2; and the two hosts again with their links at
# normal priority (rt_priority = 0) instead of real-time. Then the same two ways, the demo
# split over two hosts (configs/demo-two-hosts.toml: its capture renders, which keeps a core
# busy). Each run twice, alternating. Run
# from the repository's top folder; prints what each summary says of the poses' way to record.
#   tools/bench/two-hosts.sh [POSEWATCH] [OUT]
set -e
pw=${1:-target/release/posewatch}; out=${2:-/tmp/posewatch-bench-two-hosts}
rm -rf "$out"; mkdir -p "$out"
"$pw" synth --camera configs/camera_640x480.yml --board 4x5 --square 0.1 --trajectory flight \
  --seconds 40 --format video --out "$out/flight" > /dev/null 2>&1
cfg=$(pwd)/configs
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
graph() { # $1: "two", "two-normal" or "one"
  if [ "$1" = two ]; then
    printf '[hosts.post]\nlisten = ["tcp/127.0.0.1:%s"]\n[hosts.ground]\nconnect = ["tcp/127.0.0.1:%s"]\n' "$port" "$port"
  elif [ "$1" = two-normal ]; then
    printf '[hosts.post]\nlisten = ["tcp/127.0.0.1:%s"]\nrt_priority = 0\n[hosts.ground]\nconnect = ["tcp/127.0.0.1:%s"]\nrt_priority = 0\n' "$port" "$port"
  fi
  cat <<TOML
[graph]
name = "bench-two-hosts"
[stages.capture]
kind = "capture"
source = "video:$out/flight/video.avi"
frame_times = "$out/flight/FRAMES.csv"
pacing = "realtime"
[stages.detect]
kind = "detect"
inputs.frames = { from = "capture.frames", queue = "latest", depth = 2 }
board = "4x5"
track = true
[stages.pose]
kind = "pose"
inputs.corners = "detect.corners"
camera = "$cfg/camera_640x480.yml"
board = "4x5"
square = 0.1
[stages.record]
kind = "record"
inputs.poses = "pose.poses"
TOML
  if [ "$1" != one ]; then printf 'host = "ground"\n'; fi
}
graph two > "$out/two.toml"; graph two-normal > "$out/two-normal.toml"; graph one > "$out/one.toml"
demo() { # $1: the hosts' rt_priority line, or nothing
  sed -e "s|\"camera_640x480.yml\"|\"$cfg/camera_640x480.yml\"|; s|\"error_model.json\"|\"$cfg/error_model.json\"|" \
      -e "s|listen = \"0.0.0.0:8080\"|listen = \"127.0.0.1:0\"|; s|tcp/127.0.0.1:7447|tcp/127.0.0.1:$port|" \
      -e "s|^\(\[hosts\..*\]\)$|\1\n$1|" configs/demo-two-hosts.toml
}
demo "" > "$out/demo.toml"; demo "rt_priority = 0" > "$out/demo-normal.toml"
for round in 1 2; do
  "$pw" run "$out/one.toml" --out "$out/one-$round" -q > "$out/one-$round.txt" 2>&1
  echo "round $round, one host:  $(grep '^  record' "$out/one-$round.txt")"
  for two in two two-normal demo demo-normal; do
    "$pw" run "$out/$two.toml" --host ground --out "$out/ground-$two-$round" -q > "$out/ground-$two-$round.txt" 2>&1 &
    sleep 1
    "$pw" run "$out/$two.toml" --host post --out "$out/post-$two-$round" -q > "$out/post-$two-$round.txt" 2>&1
    wait
    echo "round $round, $two hosts: $(grep '^  record' "$out/ground-$two-$round.txt")"
    echo "                          $(grep 'link: pose.poses' "$out/ground-$two-$round.txt")"
  done
done
