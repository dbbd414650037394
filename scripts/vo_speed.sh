#!/usr/bin/env bash
# VO speed and accuracy on the sequences of the VO speed table (docs/results/2026-12-20-vo.md, "VO speed"): renders them
# once (kept under OUT/data), runs `d3vo vo` single-threaded with the exact depth on each, evaluates
# against the ground truth and prints one table: CPU ms per frame of the whole process (user + sys),
# the engine's own stage times per frame (tracking, epipolar trace, keyframe prediction, backend),
# keyframes, ATE (SE3) and t_rel.
#
#   scripts/vo_speed.sh [--frames N] [--out DIR] [--depth exact|stereo] [--set KEY=VALUE ...]
#                       [--compare 'KEY=VALUE ...'] [--baseline D3VO_BINARY] [--seeds 'S ...']
#
# --depth stereo: the depth of semi-global stereo matching (configs/vo_stereo.json) instead of the
# renderer's exact depth (configs/vo_exact_depth.json); the matching is the prediction stage.
# --set changes the configuration measured; --compare runs a second configuration (its --set
# overrides on top of the first's) on the same frames in the same run; --baseline runs another
# build of d3vo (e.g. an earlier revision built in a git worktree) on them, without the --set
# overrides. The table gives the ratio of each one's CPU time to the first's (absolute times on a
# shared machine vary by tens of percent between runs). --seeds adds a road and a room sequence with
# mild phenomena for each seed given (seeds nothing was tuned on, to check that accuracy holds), with
# the mean t_rel and ATE over those rows.
set -euo pipefail
cd "$(dirname "$0")/.."

frames=500
out=runs/vo_speed
sets=()
compare=""
baseline=""
depth=exact
seeds=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --frames) frames="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --set) sets+=("--set" "$2"); shift 2 ;;
    --compare) compare="$2"; shift 2 ;;
    --baseline) baseline="$2"; shift 2 ;;
    --depth) depth="$2"; shift 2 ;;
    --seeds) seeds="$2"; shift 2 ;;
    -h|--help) sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "vo_speed.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[[ "$frames" =~ ^[0-9]+$ && "$frames" -ge 10 ]] || { echo "vo_speed.sh: --frames needs a number >= 10" >&2; exit 2; }
case "$depth" in
  exact) depth_args=(--set depth=ground-truth --config configs/vo_exact_depth.json) ;;
  stereo) depth_args=(--config configs/vo_stereo.json) ;;
  *) echo "vo_speed.sh: --depth is exact or stereo, not '$depth'" >&2; exit 2 ;;
esac

scripts/setup.sh >/dev/null
d3vo=build/tools/d3vo
mkdir -p "$out/data"

# name | synth arguments | dataset folder below the render | ground truth below the render
sequences=(
  "road_none_2|--layout kitti-odometry --phenomena none --seed 2|sequences/00|sequences/00/ground_truth/poses_left.txt"
  "road_mild_2|--layout kitti-odometry --phenomena mild --seed 2|sequences/00|sequences/00/ground_truth/poses_left.txt"
  "road_mild_7|--layout kitti-odometry --phenomena mild --seed 7|sequences/00|sequences/00/ground_truth/poses_left.txt"
  "room_none_2|--scene room --layout euroc --phenomena none --seed 2|.|mav0/ground_truth/poses_left.txt"
  "room_mild_2|--scene room --layout euroc --phenomena mild --seed 2|.|mav0/ground_truth/poses_left.txt"
  "room_mild_7|--scene room --layout euroc --phenomena mild --seed 7|.|mav0/ground_truth/poses_left.txt"
)
# --seeds: the mild road and room of each seed, after the rows above (roads first).
extra=()
for scene in road room; do
  for seed in $seeds; do
    [[ "$seed" =~ ^[0-9]+$ ]] || { echo "vo_speed.sh: --seeds takes numbers, not '$seed'" >&2; exit 2; }
    for entry in "${sequences[@]:0:6}"; do
      # The seed-2 mild row of the scene, with this seed.
      [[ "$entry" == "${scene}_mild_2|"* ]] || continue
      entry="${entry//--seed 2/--seed $seed}"
      sequences+=("${scene}_mild_$seed|${entry#*|}")
      extra+=("${scene}_mild_$seed")
    done
  done
done
names=()
for entry in "${sequences[@]}"; do names+=("${entry%%|*}"); done

configs=("base")
[[ -n "$compare" ]] && configs+=("compare")
if [[ -n "$baseline" ]]; then
  [[ -x "$baseline" ]] || { echo "vo_speed.sh: --baseline '$baseline' is not an executable d3vo" >&2; exit 2; }
  configs+=("baseline")
fi

for entry in "${sequences[@]}"; do
  IFS='|' read -r name synth_args dataset gt <<<"$entry"
  data="$out/data/${name}_$frames"
  if [[ ! -f "$data/manifest.json" ]]; then
    echo "rendering $name ($frames frames)" >&2
    # shellcheck disable=SC2086
    "$d3vo" synth $synth_args --frames "$frames" --out "$data" --force >"$out/data/$name.synth.log" 2>&1 ||
      { echo "vo_speed.sh: rendering $name failed, see $out/data/$name.synth.log" >&2; exit 1; }
  fi
  for config in "${configs[@]}"; do
    run="$out/$config/$name"
    mkdir -p "$out/$config"
    args=("${sets[@]}")
    bin="$d3vo"
    if [[ "$config" == baseline ]]; then
      bin="$baseline"
      args=()
    fi
    if [[ "$config" == compare ]]; then
      for kv in $compare; do args+=("--set" "$kv"); done
    fi
    echo "vo $name ($config)" >&2
    TIMEFORMAT='%U %S'
    { time "$bin" vo "$data/$dataset" "${depth_args[@]}" \
        "${args[@]}" --out "$run" --force >"$run.log" 2>&1; } 2>"$run.cpu" ||
      { echo "vo_speed.sh: vo on $name ($config) failed, see $run.log" >&2; exit 1; }
    "$d3vo" eval-odom --est "$run/poses.txt" --gt "$data/$gt" --out "$run.eval" --force >/dev/null 2>&1 ||
      { echo "vo_speed.sh: eval-odom on $name ($config) failed" >&2; exit 1; }
  done
done

NAMES="${names[*]}" EXTRA="${extra[*]}" python3 - "$out" "$frames" "${configs[@]}" <<'EOF'
import json, os, re, sys
out, frames, configs = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
names, extra = os.environ["NAMES"].split(), os.environ["EXTRA"].split()

def row(config, name):
    base = os.path.join(out, config, name)
    user, system = (float(x) for x in open(base + ".cpu").read().split()[-2:])
    last = [l for l in open(base + ".log").read().splitlines() if " frames, " in l and "keyframes" in l][-1]
    keyframes = int(re.search(r"(\d+) keyframes", last).group(1))
    stages = re.search(r"([\d.]+) ms/frame tracking, (?:[\d.]+ pose prediction, )?([\d.]+) epipolar search, "
                       r"(?:([\d.]+) keyframe prediction \(depth\), )?([\d.]+) ms/frame backend", last)
    lost = int(re.search(r"(\d+) lost", last).group(1))
    m = json.load(open(os.path.join(base + ".eval", "metrics.json")))["sequences"][0]
    t_rel = m["kitti"]["t_rel_percent"] if m.get("kitti") else None
    # (Builds before the prediction stage counted it in the backend's time.)
    return dict(cpu=1000.0 * (user + system) / frames, tracking=float(stages.group(1)), trace=float(stages.group(2)),
                predict=float(stages.group(3) or 0), backend=float(stages.group(4)), keyframes=keyframes, lost=lost, ate=m["ate_m"]["se3"]["rmse"],
                t_rel=t_rel)

def t_rel(r):
    return "%.3f%%" % r["t_rel"] if r["t_rel"] is not None else "-"

def ate(r):
    return "%.2f m" % r["ate"] if r["ate"] >= 0.1 else "%.1f mm" % (1000 * r["ate"])

header = ("| sequence | CPU ms/frame | tracking + trace + prediction + backend ms/frame | keyframes | ATE (SE3) | t_rel "
          "| lost |")
for other in configs[1:]:
    header += " %s: CPU ms/frame (ratio to this one's) | keyframes | ATE | t_rel |" % other
print(header)
print("|" + "---|" * (header.count("|") - 1))
rows = {(config, name): row(config, name) for config in configs for name in names}
for name in names:
    r = rows[configs[0], name]
    line = "| %s | %.1f | %.1f + %.1f + %.1f + %.1f | %d / %d | %s | %s | %d |" % (
        name, r["cpu"], r["tracking"], r["trace"], r["predict"], r["backend"], r["keyframes"], frames, ate(r),
        t_rel(r), r["lost"])
    for other in configs[1:]:
        c = rows[other, name]
        line += " %.1f (%.2fx) | %d | %s | %s |" % (c["cpu"], c["cpu"] / r["cpu"], c["keyframes"], ate(c), t_rel(c))
    print(line)

# The seeds of --seeds: mean accuracy per scene and configuration.
for scene in ("road", "room"):
    scene_names = [n for n in extra if n.startswith(scene)]
    if not scene_names:
        continue
    parts = []
    for config in configs:
        rs = [rows[config, n] for n in scene_names]
        text = "%s: ATE %s" % (config, ate(dict(ate=sum(r["ate"] for r in rs) / len(rs))))
        t_rels = [r["t_rel"] for r in rs if r["t_rel"] is not None]  # (None on paths under 100 m.)
        if t_rels:
            text += ", t_rel %.3f%%" % (sum(t_rels) / len(t_rels))
        text += ", %.0f keyframes" % (sum(r["keyframes"] for r in rs) / len(rs))
        parts.append(text)
    print("\nmean over %s (%s): %s" % (", ".join(scene_names), scene, "; ".join(parts)))
EOF
