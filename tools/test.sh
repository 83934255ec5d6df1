#!/usr/bin/env bash
# README command 2: install, build, and run the whole test suite (GoogleTest under ctest). Every
# GPU test runs with the Khronos validation layer and fails on any message, and runs a second
# time with a 128-bit vector width (subgroup size 4 on lavapipe).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
cd build
ctest --output-on-failure -j"$(nproc 2>/dev/null || echo 2)" "$@"
