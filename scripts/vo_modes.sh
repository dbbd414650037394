#!/usr/bin/env bash
# D3VO's ablation on rendered drives: renders road and room drives once (kept under OUT/data), runs
# `d3vo vo` in each mode with one depth source, evaluates against the ground truth and prints a
# table per scene (every drive, then the means): t_rel, SE3 and Sim3 ATE, the Sim3 scale, frames
# tracked.
#
#   scripts/vo_modes.sh --depth model:FILE.d3vo|oracle|network-oracle|stereo [--room-model FILE.d3vo]
#                       [--roads 'S ...'] [--rooms 'S ...'] [--modes 'dso dd dd+du full']
#                       [--frames N] [--out DIR] [--jobs J] [--threads T] [--set KEY=VALUE ...]
#
# Roads: `d3vo synth --layout kitti-odometry --phenomena mild --seed S` (640x192); rooms: `--scene
# room --variant difficult --layout euroc --phenomena mild --seed S` (752x480). --depth: a trained
# model (the room drives use --room-model when given), the lighter oracle (docs/trained_model_terms.md; 10% noise,
# 10% smooth bias, 3% scale, 2 cm / 0.2 degree pose noise), the network-like oracle preset, or
# semi-global stereo matching (configs/vo_stereo.json; no right depth, uncertainty or pose: dso
# only). --jobs runs that many drives at once (the networks get one thread each when J > 1, or T
# with --threads: e.g. --jobs 1 --threads 1 beside a training run).
set -euo pipefail
cd "$(dirname "$0")/.."

frames=500
out=runs/vo_modes
depth=""
room_model=""
roads="2"
rooms=""
modes="dso dd dd+du full"
jobs=1
net_threads=""
sets=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --depth) depth="$2"; shift 2 ;;
    --room-model) room_model="$2"; shift 2 ;;
    --roads) roads="$2"; shift 2 ;;
    --rooms) rooms="$2"; shift 2 ;;
    --modes) modes="$2"; shift 2 ;;
    --frames) frames="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --threads) net_threads="$2"; shift 2 ;;
    --set) sets+=("--set" "$2"); shift 2 ;;
    -h|--help) sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "vo_modes.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[[ "$frames" =~ ^[0-9]+$ && "$frames" -ge 10 ]] || { echo "vo_modes.sh: --frames needs a number >= 10" >&2; exit 2; }
[[ "$jobs" =~ ^[1-9][0-9]*$ ]] || { echo "vo_modes.sh: --jobs needs a positive number" >&2; exit 2; }
for s in $roads $rooms; do
  [[ "$s" =~ ^[0-9]+$ ]] || { echo "vo_modes.sh: seeds are numbers, not '$s'" >&2; exit 2; }
done
threads=()
[[ "$jobs" -gt 1 ]] && threads=(--threads 1)
if [[ -n "$net_threads" ]]; then
  [[ "$net_threads" =~ ^[1-9][0-9]*$ ]] || { echo "vo_modes.sh: --threads needs a positive number" >&2; exit 2; }
  threads=(--threads "$net_threads")
fi
case "$depth" in
  model:*)
    model="${depth#model:}"
    [[ -f "$model" ]] || { echo "vo_modes.sh: no model file '$model'" >&2; exit 2; }
    [[ -z "$room_model" || -f "$room_model" ]] || { echo "vo_modes.sh: no model file '$room_model'" >&2; exit 2; }
    depth_args=(--model "$model" "${threads[@]}")
    room_depth_args=(--model "${room_model:-$model}" "${threads[@]}") ;;
  oracle)
    depth_args=(--set depth=oracle --set oracle.noise=0.1 --set oracle.bias=0.1 --set oracle.scale=1.03
                --set oracle.pose_translation_noise=0.02 --set oracle.pose_rotation_noise=0.0035)
    room_depth_args=("${depth_args[@]}") ;;
  network-oracle)
    depth_args=(--set depth=oracle --set oracle.noise=0.1 --set oracle.bias=0.1 --set oracle.scale=1.03
                --set oracle.holes=0.03 --set oracle.flagged_error=0.5 --set oracle.pose_translation_noise=0.02
                --set oracle.pose_rotation_noise=0.0035)
    room_depth_args=("${depth_args[@]}") ;;
  stereo)
    depth_args=(--config configs/vo_stereo.json)
    room_depth_args=("${depth_args[@]}")
    modes="dso" ;;
  *) echo "vo_modes.sh: --depth is model:FILE, oracle, network-oracle or stereo (see --help)" >&2; exit 2 ;;
esac

scripts/setup.sh >/dev/null
d3vo=build/tools/d3vo
mkdir -p "$out/data"

# name | synth arguments | dataset folder below the render | ground truth below the render
drives=()
for s in $roads; do
  drives+=("road_$s|--layout kitti-odometry --phenomena mild --seed $s|sequences/00|sequences/00/ground_truth/poses_left.txt")
done
for s in $rooms; do
  drives+=("room_$s|--scene room --variant difficult --layout euroc --phenomena mild --seed $s|.|mav0/ground_truth/poses_left.txt")
done
[[ ${#drives[@]} -gt 0 ]] || { echo "vo_modes.sh: no drive (--roads / --rooms)" >&2; exit 2; }

for entry in "${drives[@]}"; do
  IFS='|' read -r name synth_args dataset gt <<<"$entry"
  data="$out/data/${name}_$frames"
  if [[ ! -f "$data/manifest.json" ]]; then
    echo "rendering $name ($frames frames)" >&2
    # shellcheck disable=SC2086
    "$d3vo" synth $synth_args --frames "$frames" --out "$data" --force >"$out/data/$name.synth.log" 2>&1 ||
      { echo "vo_modes.sh: rendering $name failed, see $out/data/$name.synth.log" >&2; exit 1; }
  fi
done

# One run: vo, then eval-odom (a failed vo, exit 5 included, is reported in the table as such).
run_one() {
  local name="$1" dataset="$2" gt="$3" mode="$4"
  shift 4
  local run="$out/$mode/$name"
  mkdir -p "$out/$mode"
  "$d3vo" vo "$out/data/${name}_$frames/$dataset" --mode "$mode" "$@" --out "$run" --force >"$run.log" 2>&1 ||
    echo "exit $?" >"$run.failed"
  [[ -f "$run/poses.txt" ]] &&
    "$d3vo" eval-odom --est "$run/poses.txt" --gt "$out/data/${name}_$frames/$gt" --out "$run.eval" --force \
      >/dev/null 2>&1 || true
  echo "done $mode $name" >&2
}

pids=()
for entry in "${drives[@]}"; do
  IFS='|' read -r name synth_args dataset gt <<<"$entry"
  args=("${depth_args[@]}")
  [[ "$name" == room_* ]] && args=("${room_depth_args[@]}")
  for mode in $modes; do
    rm -f "$out/$mode/$name.failed"
    run_one "$name" "$dataset" "$gt" "$mode" "${args[@]}" "${sets[@]}" &
    pids+=($!)
    while [[ $(jobs -rp | wc -l) -ge "$jobs" ]]; do wait -n || true; done
  done
done
wait

NAMES="$(for e in "${drives[@]}"; do echo -n "${e%%|*} "; done)" MODES="$modes" DEPTH="$depth" \
  python3 - "$out" <<'EOF'
import json, os, re, sys
out = sys.argv[1]
names, modes = os.environ["NAMES"].split(), os.environ["MODES"].split()

def result(mode, name):
    base = os.path.join(out, mode, name)
    r = dict(failed=os.path.exists(base + ".failed"), t_rel=None, se3=None, sim3=None, scale=None, tracked="-", terms="")
    try:
        m = json.load(open(os.path.join(base + ".eval", "metrics.json")))["sequences"][0]
        r.update(t_rel=m["kitti"]["t_rel_percent"] if m.get("kitti") else None, se3=m["ate_m"]["se3"]["rmse"],
                 sim3=m["ate_m"]["sim3"]["rmse"], scale=m["ate_m"]["sim3"]["scale"])
    except (OSError, KeyError, IndexError, ValueError):
        pass
    try:
        log = open(base + ".log").read()
        last = [l for l in log.splitlines() if " frames, " in l and "keyframes" in l][-1]
        n, lost = (int(x) for x in re.search(r"vo: (\d+) frames, \d+ keyframes, (\d+) lost", last).groups())
        r["tracked"] = "%d / %d" % (n - lost, n)
    except (OSError, IndexError, AttributeError):
        pass
    return r

def fmt(v, pattern):
    return "-" if v is None else pattern % v

print("depth: %s" % os.environ["DEPTH"])
for scene in ("road", "room"):
    scene_names = [n for n in names if n.startswith(scene + "_")]
    if not scene_names:
        continue
    print("\n| %s | mode | t_rel | ATE SE3 | ATE Sim3 | scale | tracked |" % scene)
    print("|---|---|---|---|---|---|---|")
    rows = {(m, n): result(m, n) for m in modes for n in scene_names}
    for n in scene_names:
        for m in modes:
            r = rows[m, n]
            print("| %s | %s | %s | %s | %s | %s | %s%s |" % (
                n, m, fmt(r["t_rel"], "%.2f%%"), fmt(r["se3"], "%.3f m"), fmt(r["sim3"], "%.3f m"),
                fmt(r["scale"], "%.3f"), r["tracked"], " (vo failed)" if r["failed"] else ""))
    print("\n| %s mean | mode | t_rel | ATE SE3 | ATE Sim3 | largest scale error | drives |" % scene)
    print("|---|---|---|---|---|---|---|")
    for m in modes:
        rs = [rows[m, n] for n in scene_names if rows[m, n]["se3"] is not None]
        if not rs:
            continue
        t = [r["t_rel"] for r in rs if r["t_rel"] is not None]
        print("| %s | %s | %s | %.3f m | %.3f m | %.1f%% | %d of %d |" % (
            scene, m, "%.2f%%" % (sum(t) / len(t)) if t else "-", sum(r["se3"] for r in rs) / len(rs),
            sum(r["sim3"] for r in rs) / len(rs), 100 * max(abs(1 - r["scale"]) for r in rs), len(rs),
            len(scene_names)))
EOF
