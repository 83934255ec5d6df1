#!/usr/bin/env bash
# README command 1: install, build, and run the main job on its built-in default: generate a
# small street-scene dataset (cached), train the CPU preset for 20 epochs (about 18 minutes on 2
# cores), evaluate depth and pose on the generated test split and write the report. Extra
# arguments go to vkdba (`--minutes 3` for a short look).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
exec build/vkdba "$@"
