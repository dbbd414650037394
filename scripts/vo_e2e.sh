#!/usr/bin/env bash
# End-to-end VO with a trained model (docs/results/2026-12-20-vo.md, "With the networks"): DepthNet per
# keyframe, PoseNet per frame (`--mode full`), the mapping and the keyframe prediction on their own
# threads (`vo.threading=split`), 2 torch threads, frames played back at the camera's own rate
# (10 Hz on the road) as a live camera would deliver them. Renders the road drive once (kept under
# OUT/data), runs each network input size with and without waiting for keyframes, evaluates against
# the ground truth and prints one table: each frame's latency from the moment it was due to its
# pose (median, 95th percentile, largest), the stages per frame (tracking, PoseNet; DepthNet per
# keyframe; backend), keyframes, t_rel, ATE and the Sim(3) scale.
#
#   scripts/vo_e2e.sh --model M.d3vo [--frames N] [--seed S] [--out DIR] [--sizes 'WxH ...']
#                     [--mode MODE] [--playback RATE] [--set KEY=VALUE ...]
#
# --sizes: the networks' input sizes ("model" = the model's own; default "model 640x192 512x256").
# --playback: 1 = the camera's rate (default), 0 = as fast as the VO takes frames (then the latency
# is the VO's own time per frame and the table's wall time is the throughput).
set -euo pipefail
cd "$(dirname "$0")/.."

model=""
frames=500
seed=21
out=runs/vo_e2e
sizes="model 640x192 512x256"
mode=full
playback=1
sets=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --model) model="$2"; shift 2 ;;
    --frames) frames="$2"; shift 2 ;;
    --seed) seed="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --sizes) sizes="$2"; shift 2 ;;
    --mode) mode="$2"; shift 2 ;;
    --playback) playback="$2"; shift 2 ;;
    --set) sets+=("--set" "$2"); shift 2 ;;
    -h|--help) sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "vo_e2e.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[[ -n "$model" ]] || { echo "vo_e2e.sh: --model M.d3vo is needed (d3vo train, then d3vo export)" >&2; exit 2; }
[[ -f "$model" ]] || { echo "vo_e2e.sh: no model file '$model'" >&2; exit 2; }
[[ "$frames" =~ ^[0-9]+$ && "$frames" -ge 10 ]] || { echo "vo_e2e.sh: --frames needs a number >= 10" >&2; exit 2; }
for size in $sizes; do
  [[ "$size" == model || "$size" =~ ^[0-9]+x[0-9]+$ ]] ||
    { echo "vo_e2e.sh: --sizes takes 'model' or WxH, not '$size'" >&2; exit 2; }
done

scripts/setup.sh >/dev/null
d3vo=build/tools/d3vo
[[ -x build/tools/d3vo-torch ]] || { echo "vo_e2e.sh: build/tools/d3vo-torch is not built" >&2; exit 1; }
mkdir -p "$out/data"
data="$out/data/road_mild_${seed}_$frames"
if [[ ! -f "$data/manifest.json" ]]; then
  echo "rendering the road drive (seed $seed, $frames frames)" >&2
  "$d3vo" synth --layout kitti-odometry --phenomena mild --seed "$seed" --frames "$frames" --out "$data" --force \
    >"$out/data/road_mild_$seed.synth.log" 2>&1 ||
    { echo "vo_e2e.sh: rendering failed, see $out/data/road_mild_$seed.synth.log" >&2; exit 1; }
fi

runs=()
for size in $sizes; do
  for wait in true false; do
    name="${size}_wait_$wait"
    run="$out/$name"
    args=(--model "$model" --mode "$mode" --threads 2 --set vo.threading=split --set "vo.wait_for_keyframe=$wait"
          --set "playback_rate=$playback")
    if [[ "$size" != model ]]; then args+=(--set "model_input_size=[${size%x*},${size#*x}]"); fi
    echo "vo: network input $size, wait_for_keyframe $wait" >&2
    TIMEFORMAT='%R %U %S'
    { time "$d3vo" vo "$data/sequences/00" "${args[@]}" "${sets[@]}" --out "$run" --force >"$run.log" 2>&1; } \
      2>"$run.time" || { echo "vo_e2e.sh: vo ($name) failed, see $run.log" >&2; exit 1; }
    "$d3vo" eval-odom --est "$run/poses.txt" --gt "$data/sequences/00/ground_truth/poses_left.txt" \
      --out "$run.eval" --force >/dev/null 2>&1 || { echo "vo_e2e.sh: eval-odom ($name) failed" >&2; exit 1; }
    runs+=("$name")
  done
done

python3 - "$out" "$frames" "$playback" "${runs[@]}" <<'EOF'
import json, os, sys
out, frames, playback, runs = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4:]

def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))] if v else float("nan")

print("| network input | wait for keyframes | latency median / 95th pct / max [ms] | wall ms/frame "
      "| tracking + PoseNet ms/frame | DepthNet ms/keyframe | backend ms/frame | keyframes | t_rel | ATE (SE3) "
      "| scale (Sim3) | lost | 10 Hz |")
print("|" + "---|" * 13)
for name in runs:
    base = os.path.join(out, name)
    size, wait = name.split("_wait_")
    lines = [json.loads(l) for l in open(os.path.join(base, "frames.jsonl")) if l.strip()]
    lines = [l for l in lines if l.get("status") != "skipped"]
    n = len(lines)
    key = "ms_latency" if playback > 0 else "ms_total"
    latency = [l[key] for l in lines]
    kf = sum(1 for l in lines if l["keyframe"])
    lost = sum(1 for l in lines if l["status"] in ("lost", "diverged", "degenerate"))
    per = lambda k: sum(l.get(k, 0.0) for l in lines) / max(n, 1)
    depth_per_kf = sum(l.get("ms_predict", 0.0) for l in lines) / max(kf, 1)
    wall = float(open(base + ".time").read().split()[-3])
    m = json.load(open(os.path.join(base + ".eval", "metrics.json")))["sequences"][0]
    t_rel = "%.2f%%" % m["kitti"]["t_rel_percent"] if m.get("kitti") else "-"
    ok = pct(latency, 0.95) <= 100.0 and (playback > 0 or 1000.0 * wall / frames <= 100.0)
    print("| %s | %s | %.1f / %.1f / %.1f | %.1f | %.1f + %.1f | %.1f | %.1f | %d / %d | %s | %.2f m | %.3f | %d | %s |" % (
        size, wait, pct(latency, 0.5), pct(latency, 0.95), max(latency), 1000.0 * wall / frames,
        per("ms_tracking"), per("ms_pose"), depth_per_kf, per("ms_backend"), kf, n, t_rel,
        m["ate_m"]["se3"]["rmse"], m["ate_m"]["sim3"]["scale"], lost, "yes" if ok else "no"))
EOF
