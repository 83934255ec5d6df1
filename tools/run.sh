#!/usr/bin/env bash
# README command 1: install, build, and run the main job on its built-in default: generate a
# small street-scene dataset (cached), train the CPU preset for a few minutes, evaluate depth and
# pose on the generated test split and write the report. Extra arguments go to vkdba.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
if [ -x build/vkdba ]; then
  exec build/vkdba "$@"
else
  # Until the trainer lands the main job is the runtime self-check and benchmark.
  exec build/bench_runtime "$@"
fi
