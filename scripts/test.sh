#!/usr/bin/env bash
# Installs, builds and runs every test:  scripts/test.sh [--sanitize]
# --sanitize: the whole suite built with AddressSanitizer + UndefinedBehaviorSanitizer
# in build-sanitize/; any report fails the test that caused it.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh "$@"
BUILD_DIR=$(cat .last_build_dir)
if [[ " $* " == *" --sanitize "* ]]; then
  # Leaks inside the GL driver (llvmpipe's JIT, OSMesa) are not ours.
  export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:strict_string_checks=1
  export LSAN_OPTIONS=suppressions=$PWD/scripts/lsan.supp:print_suppressions=0
  export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
fi
ctest --test-dir "$BUILD_DIR" --output-on-failure -j2 --timeout 1500
