#!/usr/bin/env bash
# Installs the Debian packages the build and the tests need; skips what is present,
# so a second run costs a dpkg query and nothing else.
set -euo pipefail
pkgs=(cmake make g++ pkg-config libeigen3-dev nlohmann-json3-dev libgtest-dev libbenchmark-dev gmsh tetgen
      libbullet-dev libfcl-dev libccd-dev libosmesa6-dev libpng-dev python3-matplotlib
      libcgal-demo)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]} == 0)); then exit 0; fi
echo "install-deps: installing ${missing[*]}" >&2
SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
