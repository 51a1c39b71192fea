#!/usr/bin/env bash
# Installs, builds and runs every test:  scripts/test.sh [--sanitize]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh "$@"
BUILD_DIR=$(cat .last_build_dir)
ctest --test-dir "$BUILD_DIR" --output-on-failure -j2 --timeout 600
