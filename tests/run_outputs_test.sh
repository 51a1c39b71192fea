#!/usr/bin/env bash
# `avmbench run`'s optional outputs: --feature-truth writes every tracked
# feature with its truth and counts the removed ground features by where they
# lie (the ego car's shadow edge, beside an obstacle, open ground);
# --save-overlay writes every frame's drawing.
set -euo pipefail
BIN=$1
SRC=$2
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
# Cones beside the left flank in the sun: the ego car's shadow falls on the right.
"$BIN" run "$SRC/scenes/suite/obstacles_one_side.json" --out "$OUT" --frames 6 --resolution-scale 0.5 \
  --feature-truth --save-overlay > /dev/null
DIR="$OUT/obstacles_one_side"
for f in 0 1 2 3 4 5; do
  [[ -s "$DIR/overlay/00000$f.png" ]] || { echo "missing overlay/00000$f.png"; exit 1; }
done
python3 - "$DIR" <<'PY'
import csv, json, sys
d = sys.argv[1]
rows = list(csv.DictReader(open(d + "/features.csv")))
assert rows, "features.csv has no feature"
assert set(rows[0]) == {"frame", "x_px", "y_px", "truth_height_m", "removed", "rotating", "ego_shadow_edge_px",
                        "obstacle_px"}, rows[0].keys()
frames = {int(r["frame"]) for r in rows}
assert frames == set(range(1, 6)), frames  # every frame with a motion
on = [r for r in rows if float(r["truth_height_m"]) > 0.05]
ground = [r for r in rows if float(r["truth_height_m"]) <= 0.05]
# The distances are the truth's: 0 on an obstacle's surface, more off it; some
# ground features by the shadow's edge, most not.
assert all(float(r["obstacle_px"]) == 0 for r in on), "a feature on an obstacle away from it"
assert all(float(r["obstacle_px"]) > 0 for r in ground), "a ground feature on an obstacle"
near_shadow = sum(float(r["ego_shadow_edge_px"]) <= 7 for r in ground)
assert 0 < near_shadow < len(ground) / 2, (near_shadow, len(ground))
on_cones = len(on)
m = json.load(open(d + "/metrics.json"))["metrics"]
assert m["motion_obstacle_features"]["value"] == on_cones, (m["motion_obstacle_features"], on_cones)
counted = sum(m["motion_ground_features_" + k]["value"] for k in ("ego_shadow_edge", "beside_obstacle", "open"))
assert counted == len(ground), (counted, len(ground))
assert m["motion_ground_features_open"]["value"] > 0
assert m["motion_ground_features_ego_shadow_edge"]["value"] == near_shadow
removed = sum(m["motion_removed_ground_" + k]["value"] for k in ("ego_shadow_edge", "beside_obstacle", "open"))
assert removed == sum(int(r["removed"]) for r in ground)
print("features", len(rows), "on cones", on_cones, "by the shadow edge", near_shadow)
PY
echo "run outputs ok"
