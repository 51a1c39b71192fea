#!/usr/bin/env bash
# `avmbench run --underbody-state`: a drive saves its under-vehicle view when it
# ends; the next run reuses it only where the car still stands. The cameras
# have sensor noise: a noise-free render of a stopped car is bit-identical from
# frame to frame, which the camera monitor rightly calls frozen.
set -euo pipefail
BIN=$1
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
scenario() {  # name, start x, segments
  cat > "$OUT/$1.json" <<JSON
{"name": "$1", "render": {"resolution_scale": 0.25}, "ground": {"material": "brick"}, "seed": 3,
 "camera_effects": {"noise_sigma": 1.5},
 "trajectory": {"start": {"x_m": $2}, "segments": [$3]}}
JSON
}
scenario drive 0 '{"type": "straight", "length_m": 1.2, "speed_mps": 1.5}, {"type": "stop", "duration_s": 0.2}'
scenario stayed 1.2 '{"type": "stop", "duration_s": 0.2}'
scenario moved 1.5 '{"type": "stop", "duration_s": 0.2}'
"$BIN" run "$OUT/drive.json" --out "$OUT/a" --underbody-state "$OUT/state.yaml" > /dev/null
[[ -s "$OUT/state.yaml" ]] || { echo "no state saved"; exit 1; }
cp "$OUT/state.yaml" "$OUT/state_copy.yaml"
"$BIN" run "$OUT/stayed.json" --out "$OUT/b" --underbody-state "$OUT/state.yaml" > /dev/null
head -1 "$OUT/b/stayed/results.jsonl" | grep -q '"reason":"history restored from the last drive"' ||
  { echo "state not reused where the car stood:"; head -1 "$OUT/b/stayed/results.jsonl" | grep -o '"underbody":{[^}]*}'; exit 1; }
"$BIN" run "$OUT/moved.json" --out "$OUT/c" --underbody-state "$OUT/state_copy.yaml" > /dev/null
head -1 "$OUT/c/moved/results.jsonl" | grep -q 'saved state not used: the car moved since it was saved' ||
  { echo "state reused after the car moved:"; head -1 "$OUT/c/moved/results.jsonl" | grep -o '"underbody":{[^}]*}'; exit 1; }
echo "not a state" > "$OUT/bad.yaml"
if "$BIN" run "$OUT/stayed.json" --out "$OUT/d" --underbody-state "$OUT/bad.yaml" 2> "$OUT/err" > /dev/null; then
  echo "a bad state file was accepted"; exit 1
fi
grep -q "bad.yaml" "$OUT/err" || { echo "the error does not name the file:"; cat "$OUT/err"; exit 1; }
echo "underbody state ok"
