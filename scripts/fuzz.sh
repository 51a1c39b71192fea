#!/usr/bin/env bash
# libFuzzer over the scenario loader, both rig loaders and the image inputs,
# with AddressSanitizer + UndefinedBehaviorSanitizer.
#   scripts/fuzz.sh [SECONDS_PER_TARGET (default 60)] [TARGET...]
# Seeds: the shipped scenarios, rig files, the real sample's yaml and frames.
# A crash leaves its input in out/fuzz/TARGET/ and fails the script; make it a
# regression test (tests/fuzz_regressions/).
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER=${1:-60}
shift || true
TARGETS=("$@")
((${#TARGETS[@]})) || TARGETS=(fuzz_scenario fuzz_rig fuzz_image)
scripts/setup.sh >/dev/null   # the project's packages (OpenCV, Eigen, ...)
missing=()
for p in clang libclang-rt-14-dev; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DAVM_FUZZ=ON -DAVM_BUILD_TESTS=OFF -DAVM_BUILD_BENCHMARKS=OFF \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
cmake --build build-fuzz --target "${TARGETS[@]}"
SHARED=../shared/real/surround-view-sample
status=0
for t in "${TARGETS[@]}"; do
  corpus=out/fuzz/$t/corpus
  mkdir -p "$corpus" "out/fuzz/$t/crashes"
  case $t in
    fuzz_scenario) cp scenes/*.json scenes/suite/*.json scenes/nod/*.json scenes/nod_stress/*.json scenes/motion_stress/*.json scenes/from_sweeps/*.json scenes/faults/*.json "$corpus"/ ;;
    fuzz_rig) cp "$SHARED"/*.yaml "$corpus"/; build/bin/avmbench render scenes/faults/fault_none.json --out out/fuzz/rig_seed --frames 1 >/dev/null 2>&1 || true
              [[ -f out/fuzz/rig_seed/rig.yaml ]] && cp out/fuzz/rig_seed/rig.yaml "$corpus"/ ;;
    fuzz_image) for f in "$SHARED"/*.png; do ffmpeg -loglevel error -y -i "$f" -vf scale=320:200 "$corpus/$(basename "$f")"; done ;;
  esac
  echo "fuzz: $t for ${SECONDS_PER} s"
  if ! ASAN_OPTIONS=detect_leaks=0 build-fuzz/bin/$t "$corpus" -max_total_time="$SECONDS_PER" -max_len=65536 -rss_limit_mb=4096 \
      -artifact_prefix="out/fuzz/$t/crashes/" -print_final_stats=1 2> "out/fuzz/$t/log.txt"; then
    echo "fuzz: $t FOUND A CRASH: see out/fuzz/$t/log.txt and out/fuzz/$t/crashes/"; status=1
  fi
  grep -E "stat::number_of_executed_units|cov:" "out/fuzz/$t/log.txt" | tail -2
done
exit $status
