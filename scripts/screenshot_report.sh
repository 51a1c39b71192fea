#!/usr/bin/env bash
# Renders a report.html in headless Chromium (Debian's) and writes a PNG beside it.
#   scripts/screenshot_report.sh out/demo/default/report.html [out.png]
set -euo pipefail
REPORT=$(realpath "$1")
PNG=${2:-${REPORT%.html}.png}
if ! command -v chromium >/dev/null; then
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
PROFILE=$(mktemp -d)
trap 'rm -rf "$PROFILE"' EXIT
chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking \
  --disable-component-update --disable-sync --user-data-dir="$PROFILE" --hide-scrollbars \
  --window-size=1100,1600 --screenshot="$PNG" "file://$REPORT" >/dev/null 2>&1
[[ -s "$PNG" ]] || { echo "no screenshot written" >&2; exit 1; }
echo "screenshot: $PNG"
