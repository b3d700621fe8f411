#!/usr/bin/env bash
# System packages the test suite needs beyond Python: Debian's chromium (the study kit's browser
# tests drive it through Playwright) and npm (the study pages' jsPsych comes from the npm
# registry). Installs what is missing with apt-get when this user may (root, or sudo without a
# password); otherwise prints one line naming the packages and the command, and fails before
# anything else runs.
set -euo pipefail
need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
command -v npm >/dev/null 2>&1 || need+=(npm)
[ ${#need[@]} -eq 0 ] && exit 0
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then SUDO="sudo"; else SUDO="none"; fi
fi
if ! command -v apt-get >/dev/null 2>&1 || [ "$SUDO" = "none" ]; then
  echo "make test needs the system packages: ${need[*]}; install them first, e.g.  sudo apt-get install -y ${need[*]}" >&2
  exit 1
fi
echo "installing system packages with apt-get: ${need[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
