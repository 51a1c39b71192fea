#!/usr/bin/env bash
# `avmbench process`: the whole pipeline on recorded frames. On frames that
# `avmbench render` wrote it must say what `avmbench run` says on the same
# scenario, frame by frame (the same images, times and calibration; only the
# stage times differ); bad or missing capture times are clear errors; and the
# real rig's sample runs through every stage.
set -euo pipefail
BIN=$1
SRC=$2
SHARED=${3:-}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
SCENE="$SRC/scenes/suite/straight_asphalt.json"
"$BIN" render "$SCENE" --out "$OUT/r" --frames 8 --resolution-scale 0.5 > /dev/null
[[ $(grep -vc '^#' "$OUT/r/frames/timestamps.txt") -eq 8 ]] || { echo "timestamps.txt: not 8 frames"; exit 1; }
"$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/r/frames" --out "$OUT/p" --bev 500x500@0.02 > /dev/null
"$BIN" run "$SCENE" --frames 8 --resolution-scale 0.5 --out "$OUT/q" > /dev/null || true  # its verdict is not the point
no_times() { sed -E 's/"ms":[-+0-9.eE]+,?//g' "$1"; }
for f in bev/000007.png results.jsonl trajectory_estimate.tum; do
  [[ -s "$OUT/p/$f" ]] || { echo "process wrote no $f"; exit 1; }
done
[[ $(wc -l < "$OUT/p/results.jsonl") -eq 8 ]] || { echo "results.jsonl: not 8 lines"; exit 1; }
if ! diff <(no_times "$OUT/p/results.jsonl") <(no_times "$OUT/q/straight_asphalt/results.jsonl") > "$OUT/diff"; then
  echo "process and run disagree on the same frames:"; head -c 2000 "$OUT/diff"; exit 1
fi
# (The motion's keys are sorted and it holds an object, attitude_change:
# its status is the one followed by "tracked".)
ok=$(grep -c '"motion":{.*"status":"ok","tracked"' "$OUT/p/results.jsonl" || true)
[[ $ok -ge 6 ]] || { echo "the motion answered ok in $ok of 7 frames"; exit 1; }
# The same times from --fps when there is no timestamps.txt.
mv "$OUT/r/frames/timestamps.txt" "$OUT/timestamps.txt"
"$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/r/frames" --out "$OUT/f" --bev 500x500@0.02 --fps 10 > /dev/null
diff <(no_times "$OUT/p/results.jsonl") <(no_times "$OUT/f/results.jsonl") > /dev/null || { echo "--fps 10 differs"; exit 1; }
expect_error() {  # what the error must name, then the arguments
  local want=$1; shift
  if "$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/r/frames" --out "$OUT/e" "$@" 2> "$OUT/err" > /dev/null; then
    echo "accepted: $*"; exit 1
  fi
  grep -qF -- "$want" "$OUT/err" || { echo "the error does not say \"$want\":"; cat "$OUT/err"; exit 1; }
}
expect_error "8 frames and no timestamps.txt: give --fps"
# Folders in the order of their numbers (9 before 10), not of their names.
mkdir "$OUT/n"
for i in 0 1 2 3 4 5 6 7; do cp -r "$OUT/r/frames/00000$i" "$OUT/n/$((i + 3))"; done
"$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/n" --out "$OUT/pn" --bev 500x500@0.02 --fps 10 > /dev/null
diff <(no_times "$OUT/p/results.jsonl") <(no_times "$OUT/pn/results.jsonl") > /dev/null ||
  { echo "folders 3..10 were not taken in the order of their numbers"; exit 1; }
# The stitch alone needs no times.
"$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/r/frames" --out "$OUT/so" --stitch-only > /dev/null
[[ -s "$OUT/so/bev/000007.png" && ! -e "$OUT/so/results.jsonl" ]] || { echo "--stitch-only wrote the wrong files"; exit 1; }
sed 's/^000003 .*/000003 soon/' "$OUT/timestamps.txt" > "$OUT/r/frames/timestamps.txt"
expect_error "timestamps.txt line 5: time \"soon\" is not a number"
sed 's/^000003 .*/000003 0.05/' "$OUT/timestamps.txt" > "$OUT/r/frames/timestamps.txt"
expect_error "frame folder 000003 at 0.050000 s does not follow"
grep -v '^000005' "$OUT/timestamps.txt" > "$OUT/r/frames/timestamps.txt"
expect_error "no line for frame folder 000005"
cp "$OUT/timestamps.txt" "$OUT/r/frames/timestamps.txt"
expect_error "--fps too is one source too many" --fps 10
expect_error "--stitch-only runs none of them" --stitch-only --overlay
# A real rig records video: four lossless videos of the same frames (the rear
# one named as the surround-view project names it) give the same answers, at
# the videos' own times; the shortest video ends the run, and says so.
mkdir "$OUT/v"
for cam in front rear left right; do
  ffmpeg -loglevel error -framerate 10 -i "$OUT/r/frames/%06d/$cam.png" -c:v ffv1 -pix_fmt bgr0 "$OUT/v/$cam.mkv"
done
mv "$OUT/v/rear.mkv" "$OUT/v/back.mkv"
"$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/v" --out "$OUT/pv" --bev 500x500@0.02 > /dev/null
diff <(no_times "$OUT/p/results.jsonl") <(no_times "$OUT/pv/results.jsonl") > /dev/null || { echo "the videos' results differ"; exit 1; }
ffmpeg -loglevel error -y -framerate 10 -i "$OUT/r/frames/%06d/left.png" -frames:v 5 -c:v ffv1 -pix_fmt bgr0 "$OUT/v/left.mkv"
"$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/v" --out "$OUT/pv5" --bev 500x500@0.02 2> "$OUT/err" > /dev/null
[[ $(wc -l < "$OUT/pv5/results.jsonl") -eq 5 ]] || { echo "a short video did not end the run at 5 frames"; exit 1; }
grep -q "left.mkv ends after 5 frames" "$OUT/err" || { echo "the short video is not named:"; cat "$OUT/err"; exit 1; }
# A video at another rate is not in step with the others.
ffmpeg -loglevel error -y -framerate 5 -i "$OUT/r/frames/%06d/left.png" -c:v ffv1 -pix_fmt bgr0 "$OUT/v/left.mkv"
if "$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/v" --out "$OUT/pv6" --bev 500x500@0.02 2> "$OUT/err" > /dev/null; then
  echo "videos at 10 and 5 Hz accepted"; exit 1
fi
grep -q "left.mkv: frame 1 at 0.200000 s, the front.mkv frame at 0.100000 s: the videos are not in step" "$OUT/err" ||
  { echo "the video out of step is not named:"; cat "$OUT/err"; exit 1; }
rm "$OUT/v/left.mkv"
if "$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/v" --out "$OUT/pv3" 2> "$OUT/err" > /dev/null; then
  echo "three videos accepted"; exit 1
fi
grep -q "none of the left camera" "$OUT/err" || { echo "the missing video is not named:"; cat "$OUT/err"; exit 1; }
# The four images of one frame; a folder with nothing to process.
"$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/r/frames/000002" --out "$OUT/s" --stitch-only > /dev/null
[[ -s "$OUT/s/bev/000000.png" && ! -e "$OUT/s/results.jsonl" ]] || { echo "--stitch-only wrote the wrong files"; exit 1; }
mkdir "$OUT/empty"
if "$BIN" process --rig "$OUT/r/rig.yaml" --frames "$OUT/empty" --out "$OUT/pe" 2> "$OUT/err" > /dev/null; then
  echo "an empty folder accepted"; exit 1
fi
grep -q "no numbered frame folders, no camera videos" "$OUT/err" || { echo "the empty folder's error:"; cat "$OUT/err"; exit 1; }
# The real rig's sample (four images, the open surround-view project's
# calibration) through every stage, where the sample is present.
REAL="$SHARED/real/surround-view-sample"
if [[ -n "$SHARED" && -d "$REAL" ]]; then
  "$BIN" process --rig "$REAL" --frames "$REAL" --out "$OUT/real" --overlay > /dev/null 2> "$OUT/real.err"
  # Where the homographies put the cameras: every one of them, none ground-only.
  grep -q 'camera centres from the homographies.*front (.*rear (.*left (.*right (' "$OUT/real.err" ||
    { echo "real sample: no camera centres"; cat "$OUT/real.err"; exit 1; }
  ! grep -q 'ground only' "$OUT/real.err" || { echo "real sample: a camera left ground-only"; cat "$OUT/real.err"; exit 1; }
  [[ -s "$OUT/real/overlay/000000.png" ]] || { echo "real sample: no overlay"; exit 1; }
  [[ $(wc -l < "$OUT/real/results.jsonl") -eq 1 ]] || { echo "real sample: not one result"; exit 1; }
  grep -q '"bev":{[^}]*"status":"ok"' "$OUT/real/results.jsonl" || { echo "real sample: BEV not ok"; exit 1; }
  grep -q '"reason":"first frame"' "$OUT/real/results.jsonl" || { echo "real sample: no first-frame motion status"; exit 1; }
else
  echo "real sample not found: skipped"
fi
echo "process ok"
