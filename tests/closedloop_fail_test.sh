#!/usr/bin/env bash
# The bench can say no: a pipeline calibrated with the front camera yawed 2 degrees
# must fail the BEV metrics and make `avmbench run` exit non-zero; bad input gets
# a clear error and leaves no verdict behind.
set -euo pipefail
BIN=$1
SRC=$2
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
SCENE="$SRC/scenes/suite/straight_asphalt.json"
ARGS=(--frames 4 --resolution-scale 0.5)
"$BIN" run "$SCENE" --out "$OUT/good" "${ARGS[@]}" > "$OUT/good.txt"
grep -q "1 of 1 scenarios pass" "$OUT/good.txt"
# The same rig with the front camera yawed by 2 degrees about the vehicle's z axis.
python3 - "$OUT/good/straight_asphalt/rig.yaml" "$OUT/yawed.yaml" <<'PY'
import math, re, sys
text = open(sys.argv[1]).read()
front = text.index("front:")
start = text.index("vehicle_from_camera", front)
lo, hi = text.index("[", start), text.index("]", start)
m = [float(v) for v in text[lo + 1:hi].replace("\n", " ").split(",")]
a = math.radians(2.0)
rz = [[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]
out = list(m)
for r in range(3):
    for c in range(3):
        out[r * 4 + c] = sum(rz[r][k] * m[k * 4 + c] for k in range(3))
open(sys.argv[2], "w").write(text[:lo + 1] + ", ".join(repr(v) for v in out) + text[hi:])
PY
if "$BIN" run "$SCENE" --out "$OUT/bad" "${ARGS[@]}" --pipeline-rig "$OUT/yawed.yaml" > "$OUT/bad.txt"; then
  echo "a 2 degree calibration error passed"; cat "$OUT/bad.txt"; exit 1
fi
grep -q "FAIL" "$OUT/bad.txt"
grep -q '"verdict": "fail"' "$OUT/bad/straight_asphalt/metrics.json"
# Bad input: a missing scenario, an expect key naming no metric, an unwritable output.
if "$BIN" run "$OUT/nowhere.json" --out "$OUT/x" 2> "$OUT/e1"; then exit 1; fi
grep -q "nowhere.json: cannot open file" "$OUT/e1"
python3 - "$SCENE" "$OUT/typo.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
s["expect"]["bev_psnr"] = {"min": 1}
json.dump(s, open(sys.argv[2], "w"))
PY
sed -i 's|"\.\./assets/|"'"$SRC"'/scenes/assets/|g' "$OUT/typo.json"
if "$BIN" run "$OUT/typo.json" --out "$OUT/typo" 2> "$OUT/e2"; then exit 1; fi
grep -q 'typo.json: \$.expect.bev_psnr: names no metric' "$OUT/e2"
[[ ! -e "$OUT/typo/straight_asphalt/metrics.json" ]]
touch "$OUT/file"
if "$BIN" run "$SCENE" --out "$OUT/file/sub" "${ARGS[@]}" 2> "$OUT/e3"; then exit 1; fi
grep -q "cannot create output folder" "$OUT/e3"
echo "closed loop says no: ok"
