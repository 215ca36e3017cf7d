#!/usr/bin/env bash
# The ARM build runs: the demo graph (configs/demo.toml) under qemu-aarch64 for a few seconds,
# one process per stage over iceoryx2 shared memory as on the board, and its poses set
# against the x86 build's on the same frames. Needs the cross build first:
#
#   tools/setup --target aarch64 && tools/cross-build
#   tools/bench/qemu-aarch64.sh [SECONDS]          # default 60
#
# The stage processes are ARM binaries started by an ARM supervisor, so the kernel must hand
# them to qemu: where binfmt_misc can be written (root, and not refused by a container) the
# script registers qemu-aarch64 for the run and removes what it registered after. Where it
# cannot, the graph runs in one process (--inproc) and says so. qemu emulates ARM on this
# machine's x86 cores, about 20x slower: the figures say that the build works, not how fast
# a Raspberry Pi is.
set -euo pipefail
cd "$(dirname "$0")/../.."
seconds="${1:-60}"
arm=target/aarch64-unknown-linux-gnu/release/posewatch
x86=target/release/posewatch
sysroot="${POSEWATCH_SYSROOT:-/opt/posewatch/sysroot-aarch64}"
[ -x "$arm" ] || { echo "qemu-aarch64.sh: no $arm: run tools/cross-build first" >&2; exit 2; }
[ -x "$x86" ] || { echo "qemu-aarch64.sh: no $x86: run cargo build --release first" >&2; exit 2; }

# The ARM side finds its loader and libraries in the sysroot.
lib="$sysroot/usr/lib/aarch64-linux-gnu"
export QEMU_LD_PREFIX="$sysroot"
export QEMU_SET_ENV="LD_LIBRARY_PATH=$lib:$sysroot/lib/aarch64-linux-gnu:$sysroot/usr/lib:$lib/blas:$lib/lapack"

out=$(mktemp -d /tmp/posewatch-qemu-XXXXXX)
binfmt=/proc/sys/fs/binfmt_misc
registered=""
cleanup() {
    [ -n "$registered" ] && echo -1 > "$binfmt/qemu-aarch64" || true
    rm -rf "$out"
}
trap cleanup EXIT

mode="one process per stage"
inproc=()
[ -e "$binfmt/register" ] || mount -t binfmt_misc binfmt_misc "$binfmt" 2>/dev/null || true
if [ ! -e "$binfmt/qemu-aarch64" ]; then
    # The ELF header of an aarch64 executable (e_machine 0xb7), as Debian's qemu-user-binfmt
    # registers it.
    magic='\x7fELF\x02\x01\x01\x00\x00\x00\x00\x00\x00\x00\x00\x00\x02\x00\xb7\x00'
    mask='\xff\xff\xff\xff\xff\xff\xff\x00\xff\xff\xff\xff\xff\xff\xff\xff\xfe\xff\xff\xff'
    if echo ":qemu-aarch64:M::$magic:$mask:$(command -v qemu-aarch64):" > "$binfmt/register" 2>/dev/null; then
        registered=yes
    else
        mode="one process (--inproc): binfmt_misc cannot be written here"
        inproc=(--inproc)
    fi
fi

echo "qemu-aarch64.sh: the ARM demo for $seconds s under qemu-aarch64, $mode"
# Ctrl-C's signal: the supervisor stops the graph and writes what it has (run.json, poses).
timeout -s INT "$seconds" qemu-aarch64 "$arm" run configs/demo.toml "${inproc[@]}" --quiet --out "$out/arm" >/dev/null 2>"$out/arm.err" || true
[ -f "$out/arm/run.json" ] || { echo "qemu-aarch64.sh: the ARM run wrote no run.json:" >&2; cat "$out/arm.err" >&2; exit 1; }
echo "qemu-aarch64.sh: the x86 demo, whole"
"$x86" run configs/demo.toml --quiet --out "$out/x86" >/dev/null 2>"$out/x86.err"

python3 - "$out" "$seconds" "$mode" <<'EOF'
import csv, json, math, sys
out, seconds, mode = sys.argv[1], float(sys.argv[2]), sys.argv[3]
def poses(run):
    with open(f"{out}/{run}/poses.csv") as f:
        return {int(r["frame"]): r for r in csv.DictReader(f)}
arm, x86 = poses("arm"), poses("x86")
common = sorted(set(arm) & set(x86))
if not common:
    sys.exit("qemu-aarch64.sh: no frame posed by both builds")
def rotation(r):
    return [float(r[k]) for k in ("rvec_x", "rvec_y", "rvec_z")]
def rot_diff_deg(a, b):
    # The angle of R(a)ᵀR(b) for small differences is |a − b| to first order; rvecs this
    # close (well under a degree) need nothing more.
    return math.degrees(math.dist(a, b))
dt = max(math.dist([float(arm[f][k]) for k in ("tx_m", "ty_m", "tz_m")], [float(x86[f][k]) for k in ("tx_m", "ty_m", "tz_m")]) for f in common)
dr = max(rot_diff_deg(rotation(arm[f]), rotation(x86[f])) for f in common)
run = json.load(open(f"{out}/arm/run.json"))
stages = {s["stage"]: s for s in run["stages"]}
cap = stages.get("capture", {}).get("processed", 0)
print(f"qemu-aarch64.sh: ARM ({mode}): {cap} frames captured, {len(arm)} poses in {seconds:.0f} s ({len(arm) / seconds:.2f} poses/s under emulation)")
print(f"qemu-aarch64.sh: {len(common)} frames posed by both builds: position differs by at most {1e3 * dt:.4f} mm, rotation by at most {dr:.5f}° (poses.csv keeps 1 µm and 1 µrad)")
EOF
