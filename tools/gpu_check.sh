#!/usr/bin/env bash
# The device check: the test suite, the kernel benchmarks, 50 training steps of the paper preset
# with BA (and 20 without, and 20 replayed) and the PyTorch peer's step without BA, on one GPU,
# in about 8 minutes.
#
#   tools/gpu_check.sh --prepare [--quick]   on the build machine: build what the check runs and
#                                            bundle it (stripped programs, the shared libraries
#                                            they need beyond the C/C++ runtime, the Vulkan loader
#                                            included) into gpu-carry/vkdba-gpu.tar.xz
#   tools/gpu_check.sh [--quick] [--out DIR] on the GPU machine, from the repository root, with
#                                            gpu-carry/ beside the sources (or an up-to-date build/)
#
# The bundle leaves out the programs that read or write image files (OpenCV's image codecs pull
# in some 200 MB of libraries): `vkdba` itself and the data and evaluation tests, which run on
# the CPU anyway. The training steps are bench_step's: the whole step of `vkdba train` on random
# frames (forward, backward, gradient norm, Adam), one submit and wait per step.
# The GPU machine needs the GPU vendor's Vulkan driver; the loader comes in the bundle. The
# driver's ICD manifest is looked for in the usual folders (VK_DRIVER_FILES, if set, wins).
# $VKDBA_DEVICE picks the device (default here: NVIDIA; --quick leaves it unset: the default
# device, lavapipe on a CPU machine, small sizes, a few tests, to check the script itself).
# Results: DIR (default $OUT, else gpu-results): summary.txt and gpu-check.tar.gz (every log,
# the per-kernel profiles and the training step's Chrome trace).
set -uo pipefail
cd "$(dirname "$0")/.."
root=$PWD

prepare=0 quick=0 out="${OUT:-gpu-results}"
while [ $# -gt 0 ]; do
  case "$1" in
    --prepare) prepare=1 ;;
    --quick) quick=1 ;;
    --out) out="$2"; shift ;;
    *) echo "gpu_check.sh: unknown argument '$1' (--prepare, --quick, --out DIR)" >&2; exit 2 ;;
  esac
  shift
done

tools="bench_runtime bench_conv bench_ba bench_loss bench_step"
# The tests that open a device (the cpu-only ones add nothing on a GPU). --quick: two of them.
gpu_tests() {
  if [ "$quick" = 1 ]; then echo "test_runtime test_conv2d"; return; fi
  for f in tests/test_*.cpp; do
    grep -q '^// vkdba-test: cpu-only' "$f" || basename "$f" .cpp
  done
}

if [ "$prepare" = 1 ]; then
  set -e
  [ -f build/CMakeCache.txt ] || cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
  # shellcheck disable=SC2046
  cmake --build build -j"$(nproc)" --target $tools $(gpu_tests)
  stage=$(mktemp -d)
  mkdir -p "$stage/bin" "$stage/lib"
  for b in $tools $(gpu_tests); do
    if readelf -d "build/$b" | grep -qE 'libopencv_(imgcodecs|videoio)'; then echo "$b" >> "$stage/left-out.txt"; continue; fi
    strip -o "$stage/bin/$b" "build/$b"
  done
  [ -f "$stage/left-out.txt" ] && echo "left out (image files): $(tr '\n' ' ' < "$stage/left-out.txt")"
  # Shared libraries beyond glibc and the GCC runtime (which any x86-64 Linux has, newer):
  # the Vulkan loader, OpenCV's core and image processing and what they pull in.
  for b in "$stage"/bin/*; do ldd "$b"; done | awk '$3 ~ /^\// {print $3}' | sort -u |
    grep -vE '/(ld-linux[^/]*|libc|libm|libdl|librt|libpthread|libstdc\+\+|libgcc_s)\.so' |
    while read -r l; do cp -L "$l" "$stage/lib/"; done
  [ -e "$stage/lib/libvulkan.so.1" ] || { echo "gpu_check.sh: no libvulkan.so.1 among the programs' libraries" >&2; exit 1; }
  mkdir -p gpu-carry
  tar -C "$stage" -cJf gpu-carry/vkdba-gpu.tar.xz bin lib $([ -f "$stage/left-out.txt" ] && echo left-out.txt)
  rm -rf "$stage"
  echo "gpu-carry/vkdba-gpu.tar.xz: $(du -h gpu-carry/vkdba-gpu.tar.xz | cut -f1) ($(tar -tJf gpu-carry/vkdba-gpu.tar.xz | grep -c '^lib/.') libraries)"
  exit 0
fi

t_start=$(date +%s)
budget=$([ "$quick" = 1 ] && echo 900 || echo 450)  # seconds for everything (8-minute call)
left() { echo $((budget - ($(date +%s) - t_start))); }
work=$(mktemp -d)
mkdir -p "$out" && out=$(cd "$out" && pwd)
summary="$out/summary.txt"
: > "$summary"
say() { echo "$*" | tee -a "$summary"; }
# run NAME SECONDS CMD...: CMD's output into $work/NAME.txt, its time and status into the summary.
run() {
  local name=$1 limit=$2; shift 2
  local l; l=$(left)
  [ "$l" -lt "$limit" ] && limit=$l
  if [ "$limit" -le 5 ]; then say "-- $name: skipped (out of time)"; return 1; fi
  local t0; t0=$(date +%s)
  timeout "$limit" "$@" > "$work/$name.txt" 2>&1
  local rc=$?
  say "-- $name: rc $rc, $(( $(date +%s) - t0 )) s$([ $rc = 124 ] && echo " (stopped at its ${limit} s limit)")"
  return $rc
}

# Programs: the carried bundle, else this checkout's build.
if [ -f gpu-carry/vkdba-gpu.tar.xz ]; then
  tar -C "$work" -xJf gpu-carry/vkdba-gpu.tar.xz
  bin="$work/bin"
  # A library this machine has (by its soname) is taken from here; the carried copies fill the gaps.
  have=$(ldconfig -p 2> /dev/null)
  for l in "$work"/lib/*; do
    if grep -q "^[[:space:]]*$(basename "$l") " <<< "$have"; then rm -f "$l"; fi
  done
  say "carried libraries used: $(cd "$work/lib" && ls | tr '\n' ' ')"
  export LD_LIBRARY_PATH="$work/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
else
  bin="$root/build"
fi
if [ ! -x "$bin/bench_runtime" ]; then
  echo "gpu_check.sh: no programs in $bin: run tools/gpu_check.sh --prepare first (and carry gpu-carry/)" >&2
  exit 1
fi
# The driver: its manifest where the loader would not look by itself, its libraries' folder.
if [ -z "${VK_DRIVER_FILES:-}" ] && [ -z "${VK_ICD_FILENAMES:-}" ] && [ "$quick" = 0 ]; then
  for f in /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json \
           /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /usr/local/share/vulkan/icd.d/nvidia_icd.json; do
    if [ -f "$f" ]; then export VK_DRIVER_FILES="$f" VK_ICD_FILENAMES="$f"; break; fi
  done
fi
for d in /usr/local/nvidia/lib64 /usr/local/nvidia/lib; do
  [ -d "$d" ] && export LD_LIBRARY_PATH="${LD_LIBRARY_PATH:+$LD_LIBRARY_PATH:}$d"
done
[ "$quick" = 0 ] && export VKDBA_DEVICE="${VKDBA_DEVICE:-NVIDIA}"
export VKDBA_PIPELINE_CACHE="$work/pipeline-cache" VKDBA_TEST_DATA="$root/tests/data"

say "== gpu_check.sh $([ "$quick" = 1 ] && echo "--quick ")$(date -u '+%Y-%m-%d %H:%M UTC'), $(git rev-parse --short HEAD 2>/dev/null || echo "no git")"
say "VKDBA_DEVICE=${VKDBA_DEVICE:-} VK_DRIVER_FILES=${VK_DRIVER_FILES:-} programs: $bin"
command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee -a "$summary"
if ! run device 60 "$bin/bench_runtime" --reps 3 --mib 64; then
  say "no Vulkan device: $(grep -m1 -iE 'vkdba|error' "$work/device.txt")"
fi
grep -E '^vkdba: device|dispatch|GB/s' "$work/device.txt" | head -8 | tee -a "$summary"

say "== benchmarks"
if [ "$quick" = 1 ]; then
  run bench_conv 300 "$bin/bench_conv" --size 64x192 --batch 1 --reps 1 --filter layer4 --profile
  VKDBA_KERNELS=cpu run bench_conv_cpu_kernels 300 "$bin/bench_conv" --size 64x192 --batch 1 --reps 1 --filter layer4
  run bench_ba 300 "$bin/bench_ba" --size 64x192 --channels 16 --batch 1 --iterations 1 --levels 1 --repeat 1
  run bench_loss 300 "$bin/bench_loss" --size 64x192 --batch 1 --reps 1 --profile
else
  # Both conv variants on the GPU: the default (shared-memory tiles) and the CPU device's.
  run bench_conv 60 "$bin/bench_conv" --size 192x640 --batch 4 --reps 5 --profile
  VKDBA_KERNELS=cpu run bench_conv_cpu_kernels 45 "$bin/bench_conv" --size 192x640 --batch 4 --reps 3
  run bench_ba 45 "$bin/bench_ba"
  run bench_loss 45 "$bin/bench_loss" --size 192x640 --batch 4 --reps 7 --profile
fi
for b in bench_conv bench_conv_cpu_kernels; do say "$b: $(grep -h 'total fwd+bwd' "$work/$b.txt" 2>/dev/null)"; done
grep -h '^BA layer\|^state kept' "$work/bench_ba.txt" 2>/dev/null | tee -a "$summary"
grep -h '^loss fwd+bwd' "$work/bench_loss.txt" 2>/dev/null | tee -a "$summary"

preset=paper steps=50 steps_noba=20
[ "$quick" = 1 ] && preset=tiny steps=4 steps_noba=3
say "== training step: $preset preset, $steps steps with BA (the default, with the depth prior), $steps_noba without"
export VKDBA_PROFILE_MODE=bracket  # step 10's profile: timestamps without serialising the step
run step_ba 150 "$bin/bench_step" --preset "$preset" --ba prior --steps "$steps" --profile-step $((steps < 10 ? steps : 10)) \
  --trace "$work/step_ba_trace.json"
run step_noba 90 "$bin/bench_step" --preset "$preset" --ba off --steps "$steps_noba" --profile-step $((steps_noba < 10 ? steps_noba : 10))
unset VKDBA_PROFILE_MODE
run step_ba_replay 60 "$bin/bench_step" --preset "$preset" --ba prior --steps "$steps_noba" --replay on
grep -h '^vkdba step\|^peak' "$work/step_ba.txt" "$work/step_noba.txt" "$work/step_ba_replay.txt" | tee -a "$summary"

say "== PyTorch peer (no BA)"
py=python3
python3 -c 'import torch' 2> /dev/null || py=/usr/bin/python3  # Debian's, where python3-torch is
if [ "$quick" = 1 ]; then
  run torch 300 "$py" tools/bench_step_torch.py --preset cpu --batch 1 --steps 1
else
  "$py" -c 'import torch; print("PyTorch", torch.__version__, "CUDA", torch.version.cuda)' 2>&1 | tee -a "$summary"
  run torch 90 "$py" tools/bench_step_torch.py --preset paper --batch 4 --steps 10 --device cuda
fi
tail -n 2 "$work/torch.txt" | tee -a "$summary"

say "== tests (validation layer where installed)"
tests=$(for t in $(gpu_tests); do [ -x "$bin/$t" ] && echo "$t"; done)
[ -f "$work/left-out.txt" ] && say "not in the bundle (they read image files): $(tr '\n' ' ' < "$work/left-out.txt")"
tlimit=$(left)
[ "$quick" = 0 ] && [ "$tlimit" -gt 200 ] && tlimit=200
if [ "$tlimit" -gt 10 ]; then
  # In parallel (16 cores, one GPU): each test binary alone under the time that is left.
  printf '%s\n' $tests | xargs -P 6 -I{} sh -c \
    'timeout '"$tlimit"' "$0/{}" > "$1/test-{}.txt" 2>&1; echo "{} rc $?" >> "$1/tests-rc.txt"' "$bin" "$work"
  sort "$work/tests-rc.txt" > "$work/tests.txt"
  say "$(grep -c ' rc 0$' "$work/tests.txt") of $(echo $tests | wc -w) test programs passed"
  grep -v ' rc 0$' "$work/tests.txt" | tee -a "$summary"
  grep -h -E '^\[  FAILED  \] [A-Za-z]' "$work"/test-*.txt | sort -u | head -20 | tee -a "$summary"
else
  say "-- tests: skipped (out of time)"
fi

say "== $(( $(date +%s) - t_start )) s in all"
# Logs, profiles and traces; not the programs, the dataset or checkpoints.
(cd "$work" && find . -type f -size -8M ! -path './bin/*' ! -path './lib/*' ! -path './pipeline-cache/*' |
  tar -czf "$out/gpu-check.tar.gz" -T -)
rm -rf "$work"
