#!/bin/bash
# The run folder remembers its options: a BA-off run trained with --preset tiny evaluates with
# only --run (without options.txt, eval would build the default BA-on cpu model and refuse the
# checkpoint); an option given on the command line overrides the saved one. Also: the decoder
# widths travel with the run, eval --post-process runs the flip average, and --ema's average is
# what eval reads unless --eval-weights last.
set -euo pipefail
VKDBA=$1
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
"$VKDBA" train --preset tiny --ba off --decoder-channels 4,4,8,8,16 --steps 1 --data "$T/data" --run "$T/r" --no-progress > "$T/train.log" 2>&1 ||
  { cat "$T/train.log"; exit 1; }
grep -qx -- "--ba off" "$T/r/options.txt" || { echo "options.txt lacks --ba off:"; cat "$T/r/options.txt"; exit 1; }
"$VKDBA" eval --run "$T/r" --max-images 1 --post-process --no-progress > "$T/eval.log" 2>&1 || { cat "$T/eval.log"; exit 1; }
grep -q "the run's options.*--ba off" "$T/eval.log" || { echo "eval did not read the run's options:"; cat "$T/eval.log"; exit 1; }
grep -q "depth abs_rel.*(flip post-processing)" "$T/eval.log" || { cat "$T/eval.log"; exit 1; }
# Beside the flat map, the training set's mean depth map, evaluated the same way.
grep -q "training set's mean depth map: 0\.[0-9]" "$T/eval.log" || { echo "no mean-depth baseline:"; cat "$T/eval.log"; exit 1; }
grep -q '"mean_depth_baseline"' "$T/r/eval.json" || { echo "eval.json lacks the mean-depth baseline"; exit 1; }
grep -qx -- "--decoder-channels 4,4,8,8,16" "$T/r/options.txt" || { cat "$T/r/options.txt"; exit 1; }
grep -q '"model.decoder": "4,4,8,8,16"' "$T/r/eval.json" || { echo "eval built another decoder:"; cat "$T/r/eval.json"; exit 1; }
if "$VKDBA" eval --run "$T/r" --decoder-channels 4,4,8,8 --no-progress > "$T/eval3.log" 2>&1; then
  echo "eval accepted 4 decoder widths"; exit 1
fi
grep -q "5 positive widths" "$T/eval3.log" || { cat "$T/eval3.log"; exit 1; }
# An explicit option wins, and the checkpoint's config check still names the conflict.
if "$VKDBA" eval --run "$T/r" --ba on --max-images 1 --no-progress > "$T/eval2.log" 2>&1; then
  echo "eval --ba on accepted a BA-off checkpoint"; exit 1
fi
grep -q "model.ba = off" "$T/eval2.log" || { cat "$T/eval2.log"; exit 1; }
# A resume saves the merged options once the checkpoint is accepted; a refused one changes nothing.
cp "$T/r/options.txt" "$T/before.txt"
if "$VKDBA" train --resume --ba on --steps 2 --run "$T/r" --no-progress > "$T/resume1.log" 2>&1; then
  echo "train --resume --ba on accepted a BA-off checkpoint"; exit 1
fi
cmp -s "$T/before.txt" "$T/r/options.txt" || { echo "a refused resume rewrote options.txt:"; cat "$T/r/options.txt"; exit 1; }
"$VKDBA" train --resume --lr 1e-3 --steps 2 --run "$T/r" --no-progress > "$T/resume2.log" 2>&1 || { cat "$T/resume2.log"; exit 1; }
grep -qx -- "--lr 1e-3" "$T/r/options.txt" || { echo "resume did not save --lr:"; cat "$T/r/options.txt"; exit 1; }
grep -qx -- "--ba off" "$T/r/options.txt" || { echo "resume lost --ba off:"; cat "$T/r/options.txt"; exit 1; }
# A run trained with --ema evaluates its average by default, the last weights on request; a run
# without one refuses --eval-weights ema.
"$VKDBA" train --preset tiny --ba off --ema 0.9 --steps 2 --data "$T/data" --run "$T/e" --no-progress > "$T/ema.log" 2>&1 ||
  { cat "$T/ema.log"; exit 1; }
grep -qx -- "--ema 0.9" "$T/e/options.txt" || { cat "$T/e/options.txt"; exit 1; }
"$VKDBA" eval --run "$T/e" --max-images 1 --no-progress > "$T/ema-eval.log" 2>&1 || { cat "$T/ema-eval.log"; exit 1; }
grep -q '"weights": "ema"' "$T/e/eval.json" || { echo "eval did not use the average:"; cat "$T/e/eval.json"; exit 1; }
"$VKDBA" eval --run "$T/e" --eval-weights last --max-images 1 --no-progress > "$T/ema-eval2.log" 2>&1 || { cat "$T/ema-eval2.log"; exit 1; }
grep -q '"weights": "last"' "$T/e/eval.json" || { cat "$T/e/eval.json"; exit 1; }
if "$VKDBA" eval --run "$T/r" --eval-weights ema --max-images 1 --no-progress > "$T/ema-eval3.log" 2>&1; then
  echo "eval --eval-weights ema accepted a run without an average"; exit 1
fi
grep -q "trained with --ema" "$T/ema-eval3.log" || { cat "$T/ema-eval3.log"; exit 1; }
echo "ok"
