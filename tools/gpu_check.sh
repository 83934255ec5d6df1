#!/usr/bin/env bash
# Runs the test suite and the benchmarks on a real GPU, with an already-built ./build.
#   tools/gpu_check.sh [device-name-substring] [output-dir]
# The machine needs the Vulkan loader (libvulkan1) and the GPU vendor's Vulkan driver. If the
# driver's ICD manifest is not in a standard place, point VK_DRIVER_FILES at it first.
# Outputs: <out>/tests.log, <out>/bench_*.txt, <out>/trace.json. See docs/benchmarks.md.
set -uo pipefail
cd "$(dirname "$0")/.."
dev="${1:-NVIDIA}"
out="${2:-gpu-results}"
mkdir -p "$out"
export VKDBA_DEVICE="$dev"
echo "== device" | tee "$out/summary.txt"
build/bench_runtime --reps 3 --mib 8 2>&1 | head -4 | tee -a "$out/summary.txt"
echo "== tests (validation layer on where installed)" | tee -a "$out/summary.txt"
(cd build && ctest --output-on-failure -j4 -E '_sg4$' 2>&1) > "$out/tests.log"
tail -n 5 "$out/tests.log" | tee -a "$out/summary.txt"
echo "== benchmarks" | tee -a "$out/summary.txt"
build/bench_runtime --trace "$out/trace.json" > "$out/bench_runtime.txt" 2>&1
for b in bench_conv bench_loss bench_ba bench_step; do
  [ -x "build/$b" ] && timeout 300 "build/$b" > "$out/$b.txt" 2>&1
done
grep -hE "per dispatch|GB/s|GFLOP|total|ms" "$out"/bench_*.txt | head -60 | tee -a "$out/summary.txt"
