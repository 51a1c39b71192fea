#!/usr/bin/env bash
# End-to-end: `avmbench generate` writes loadable scenarios, the same for the
# same seed, and `avmbench run` gets through them without an error or a crash
# (their verdicts may be pass or fail: exit 0 or 1, never 2 or a signal).
set -uo pipefail
BIN=$1
SRC=$2
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
cd "$SRC"
"$BIN" generate --seed 99 --count 3 --out "$OUT/a" > /dev/null || { echo "generate failed"; exit 1; }
"$BIN" generate --seed 99 --count 3 --out "$OUT/b" > /dev/null || exit 1
for f in "$OUT"/a/*.json; do cmp -s "$f" "$OUT/b/$(basename "$f")" || { echo "seed 99 not reproducible: $f"; exit 1; }; done
[[ $(ls "$OUT"/a/*.json | wc -l) -eq 3 ]] || { echo "expected 3 files"; exit 1; }
"$BIN" run "$OUT"/a/*.json --out "$OUT/run" --frames 6 > "$OUT/table.txt" 2> "$OUT/err.txt"
rc=$?
if [[ $rc -ne 0 && $rc -ne 1 ]]; then echo "run exited $rc"; cat "$OUT/err.txt"; exit 1; fi
for f in "$OUT"/a/*.json; do
  name=$(basename "$f" .json)
  [[ -s "$OUT/run/$name/metrics.json" ]] || { echo "no metrics for $name"; exit 1; }
done
if "$BIN" generate --seed 1 --count 1 --out "$OUT/c" --assets /nonexistent 2> "$OUT/err2.txt"; then echo "bad --assets accepted"; exit 1; fi
grep -q "no cone.gltf" "$OUT/err2.txt" || { echo "unclear --assets error"; cat "$OUT/err2.txt"; exit 1; }
echo "generate ok"
