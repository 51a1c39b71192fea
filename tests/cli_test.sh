#!/usr/bin/env bash
# End-to-end: `avmbench render` writes the documented layout, readable formats, and
# fails with a clear message on a bad scenario.
set -euo pipefail
BIN=$1
SRC=$2
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
cat > "$OUT/tiny.json" <<JSON
{"name": "tiny", "render": {"resolution_scale": 0.25},
 "objects": [{"asset": "$SRC/scenes/assets/cone.gltf", "pose": {"x_m": 5}}],
 "trajectory": {"segments": [{"type": "straight", "length_m": 1, "speed_mps": 1}]}}
JSON
"$BIN" render --help | grep -q -- "--topview"
"$BIN" render "$OUT/tiny.json" --out "$OUT/run" --frames 3 --topview
for f in rig.yaml truth.jsonl trajectory_truth.tum frames/000002/front.png frames/000002/rear_distance.tiff \
         frames/000002/left_id.png frames/000002/topview_ground.png frames/000002/topview_objects_id.png; do
  [[ -s "$OUT/run/$f" ]] || { echo "missing $f"; exit 1; }
done
[[ $(wc -l < "$OUT/run/truth.jsonl") -eq 3 ]]
[[ $(grep -vc '^#' "$OUT/run/trajectory_truth.tum") -eq 3 ]]
grep -q '"class":"cone"' "$OUT/run/truth.jsonl"
echo '{"nmae": 1}' > "$OUT/bad.json"
if "$BIN" render "$OUT/bad.json" --out "$OUT/bad" 2> "$OUT/err"; then echo "bad scenario accepted"; exit 1; fi
grep -q "bad.json: \$.nmae: unknown key" "$OUT/err"
echo "cli ok"
