#!/usr/bin/env bash
# Installs the Debian 12 packages vkdba needs (only those missing; quiet when all are there),
# then configures and builds with CMake into ./build. Used by run.sh and test.sh.
set -euo pipefail
cd "$(dirname "$0")/.."

pkgs=(cmake g++ make pkg-config mesa-vulkan-drivers libvulkan-dev glslang-tools spirv-tools
      vulkan-validationlayers libeigen3-dev libopencv-dev libgtest-dev nlohmann-json3-dev
      libcli11-dev libopenmpi-dev openmpi-bin python3-numpy python3-torch python3-torchvision python3-onnx xz-utils)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

jobs=$(nproc 2>/dev/null || echo 2)
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j"$jobs"
