#!/usr/bin/env bash
# A generated sweep (issue 9): N random scenarios from SEED at CI size, run,
# then the verdicts by class.
#   scripts/run_generated.sh [SEED (2026)] [COUNT (200)] [FRAMES (20)] [OUT (out/gen)]
# Exit status: 2 if any scenario stopped with an error or crashed, else 0 (the
# verdicts themselves are in the table).
set -uo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh >/dev/null || exit 2
SEED=${1:-2026}; COUNT=${2:-200}; FRAMES=${3:-20}; OUT=${4:-out/gen}
rm -rf "$OUT"
build/bin/avmbench generate --seed "$SEED" --count "$COUNT" --out "$OUT/scenarios" >/dev/null || exit 2
build/bin/avmbench run "$OUT"/scenarios/*.json --out "$OUT/run" --frames "$FRAMES" > "$OUT/table.txt"
rc=$?
tail -2 "$OUT/table.txt" | head -1
scripts/summarise_generated.py "$OUT/scenarios" "$OUT/run"
if [[ $rc -ne 0 && $rc -ne 1 ]]; then echo "run exited $rc: errors or a crash (see above)"; exit 2; fi
exit 0
