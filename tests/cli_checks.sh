#!/bin/bash
# The commands check before they act: a bad value is refused naming the flag and the value, a
# bad run or data folder fails at once, and a refused training leaves the run folder as it was.
#   cli_checks.sh VKDBA VKDBA_BA VKDBA_OVERFIT
set -euo pipefail
VKDBA=$1 BA=$2 OVERFIT=$3
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT

# refused TOOL "ARGS" "EXPECTED TEXT": the tool must fail quickly with the expected message.
refused() {
  local tool=$1 args=$2 want=$3
  # shellcheck disable=SC2086
  if timeout 60 "$tool" $args > "$T/out.log" 2>&1; then
    echo "accepted: $(basename "$tool") $args"; cat "$T/out.log"; exit 1
  fi
  grep -qF -- "$want" "$T/out.log" || { echo "$(basename "$tool") $args: expected '$want', got:"; cat "$T/out.log"; exit 1; }
}

# Each value is refused before anything is generated or trained.
refused "$VKDBA" "train --steps -5 --run $T/n" "--steps takes an integer from 1 to"
refused "$VKDBA" "train --epochs 0 --run $T/n" "--epochs takes an integer from 1 to 100000, not '0'"
refused "$VKDBA" "train --batch 2x --run $T/n" "--batch takes an integer, not '2x'"
refused "$VKDBA" "train --batch 99999999999 --run $T/n" "--batch takes an integer from 1 to 1024, not '99999999999'"
refused "$VKDBA" "train --batch 0 --run $T/n" "--batch takes an integer from 1 to 1024, not '0'"
refused "$VKDBA" "train --lr inf --run $T/n" "--lr takes a finite number, not 'inf'"
refused "$VKDBA" "train --lr nan --run $T/n" "--lr takes a finite number, not 'nan'"
refused "$VKDBA" "train --lr -1e-3 --run $T/n" "--lr takes a number > 0, not '-1e-3'"
refused "$VKDBA" "train --ba of --run $T/n" "--ba takes off, on or prior, not 'of'"
refused "$VKDBA" "train --bogus 1 --run $T/n" "--bogus"
refused "$VKDBA" "train --pretrained $T/none.safetensors --run $T/n" "--pretrained $T/none.safetensors: no such file"
refused "$VKDBA" "train --input-norm imagenett --run $T/n" "--input-norm takes monodepth2 or imagenet, not 'imagenett'"
refused "$VKDBA" "train --train-drives 0 --run $T/n" "--train-drives takes an integer from 1 to 1000, not '0'"
refused "$VKDBA" "train --dataset kitti --data $T --train-drives 4 --run $T/n" "--train-drives sets the generated dataset; --dataset kitti reads one on disk"
[ ! -e "$T/n" ] || { echo "a refused command made its run folder"; exit 1; }
refused "$OVERFIT" "--steps -5" "--steps takes an integer from 1 to"
refused "$OVERFIT" "--disp-heads resid" "--disp-heads takes independent or residual, not 'resid'"

# A run folder that is a file, and data that is not a generated dataset.
touch "$T/a_file"
refused "$VKDBA" "eval --run $T/a_file" "--run $T/a_file is not a folder"
refused "$VKDBA" "train --data /proc --run $T/n --steps 1" "--data /proc is not empty and holds no dataset vkdba generated"
grep -q -- "--force" "$T/out.log" && { echo "advises an option vkdba does not take:"; cat "$T/out.log"; exit 1; }
refused "$VKDBA" "train --resume --run $T/n --steps 1" "has no checkpoint ($T/n/checkpoint.safetensors) to resume from"

# A run of 2 steps; then refused trainings must leave its log and options byte for byte.
"$VKDBA" train --preset tiny --ba off --steps 2 --data "$T/data" --run "$T/r" --no-progress > "$T/train.log" 2>&1 ||
  { cat "$T/train.log"; exit 1; }
cp "$T/r/log.jsonl" "$T/log.before"
cp "$T/r/options.txt" "$T/options.before"
unchanged() {
  cmp -s "$T/log.before" "$T/r/log.jsonl" || { echo "$1 changed log.jsonl"; exit 1; }
  cmp -s "$T/options.before" "$T/r/options.txt" || { echo "$1 changed options.txt:"; cat "$T/r/options.txt"; exit 1; }
}
mkdir -p "$T/bad" && echo x > "$T/bad/notes.txt"
refused "$VKDBA" "train --preset tiny --data $T/bad --run $T/r --steps 1" "--data $T/bad is not empty"
unchanged "a training refused for its --data"
# The generator's dataset with an empty training split: refused by the trainer's loader.
cp -r "$T/data" "$T/empty"
: > "$T/empty/splits/train_files.txt"
refused "$VKDBA" "train --preset tiny --ba off --data $T/empty --run $T/r --steps 1" "train_files.txt"
unchanged "a training refused for its empty split"

# eval of a run without log.jsonl fails before it computes anything (and writes no eval.json).
mkdir -p "$T/nolog"
cp "$T/r/checkpoint.safetensors" "$T/r/options.txt" "$T/nolog/"
refused "$VKDBA" "eval --run $T/nolog" "has no log.jsonl"
[ ! -e "$T/nolog/eval.json" ] || { echo "eval wrote eval.json before failing"; exit 1; }

# export checks its arguments and the run before it runs a writer, and names a missing package.
refused "$VKDBA" "export --run $T/none --format onnx $T/x.onnx" "--run $T/none is not a folder"
refused "$VKDBA" "export --run $T/bad --format onnx $T/x.onnx" "--run $T/bad has no checkpoint"
refused "$VKDBA" "export --run $T/r $T/x.onnx" "export needs --format monodepth2 or --format onnx"
refused "$VKDBA" "export --run $T/r --format tflite $T/x" "--format takes monodepth2 or onnx, not 'tflite'"
refused "$VKDBA" "export --run $T/r --format onnx" "export needs an output"
refused "$VKDBA" "export --run $T/r --format monodepth2 $T/md2 --all-scales" "--all-scales is for --format onnx"
refused "$VKDBA" "export --run $T/r --format onnx $T/x.onnx --opset 11" "--opset takes 13 or later, not 11"
refused "$VKDBA" "export --run $T/r --format onnx $T/r" "$T/r is a folder; --format onnx writes a file"
refused "$VKDBA" "export --run $T/r --format onnx $T/no/such/x.onnx" "the folder of $T/no/such/x.onnx"
VKDBA_PYTHON=$T/no-python refused "$VKDBA" "export --run $T/r --format onnx $T/x.onnx" "$T/no-python, which is not there"
VKDBA_PYTHON=/bin/false refused "$VKDBA" "export --run $T/r --format onnx $T/x.onnx" \
  "needs python3-torch and python3-onnx for /bin/false: apt-get install -y python3-torch python3-onnx"
[ ! -e "$T/x.onnx" ] || { echo "a refused export wrote its output"; exit 1; }

# The default schedule (epochs, no --steps) shows its progress: step of the epochs' total, loss,
# steps/s, ETA, as plain lines where stderr is no terminal.
cp -r "$T/data" "$T/small"
head -n 8 "$T/data/splits/train_files.txt" > "$T/small/splits/train_files.txt"
"$VKDBA" train --preset tiny --ba off --epochs 1 --data "$T/small" --run "$T/p" --val-every 0 > "$T/progress.log" 2>&1 ||
  { cat "$T/progress.log"; exit 1; }
n=$(grep -c '"loss"' "$T/p/log.jsonl")
grep -qE "^train \[#+\] $n/$n [0-9.]+ steps/s ETA [0-9:]+ loss [0-9.]+" "$T/progress.log" ||
  { echo "no progress line of $n/$n steps:"; cat "$T/progress.log"; exit 1; }

# vkdba_ba: a one-level problem (B=1, S=1, C=2, 8x8) in safetensors, then broken copies of it.
python3 - "$T" <<'EOF'
import json, math, struct, sys
def write(path, tensors, meta=None):
    header, blob = {}, b""
    for name, (shape, values) in tensors.items():
        data = struct.pack("<%df" % len(values), *values)
        header[name] = {"dtype": "F32", "shape": shape, "data_offsets": [len(blob), len(blob) + len(data)]}
        blob += data
    if meta: header["__metadata__"] = meta
    h = json.dumps(header).encode()
    open(path, "wb").write(struct.pack("<Q", len(h)) + h + blob)
C, H, W = 2, 8, 8
wave = lambda n, k: [0.5 + 0.4 * math.sin(0.37 * i + k) for i in range(n)]
pose = [1, 0, 0, 0.05, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
K = [6, 0, 4, 0, 6, 4, 0, 0, 1]
t = {"feat_t": ([1, C, H, W], wave(C * H * W, 0)), "feat_s": ([1, 1, C, H, W], wave(C * H * W, 0.3)),
     "depth": ([1, 1, H, W], [2.0 + 0.1 * (i % 5) for i in range(H * W)]), "pose": ([1, 1, 4, 4], pose),
     "K": ([1, 3, 3], K), "mlp.0.weight": ([128, C], wave(128 * C, 1)), "mlp.0.bias": ([128], [0.0] * 128),
     "mlp.1.weight": ([128, 128], [0.01 * v for v in wave(128 * 128, 2)]), "mlp.1.bias": ([128], [0.0] * 128),
     "mlp.2.weight": ([1, 128], [0.01] * 128), "mlp.2.bias": ([1], [0.1])}
d = sys.argv[1]
write(d + "/ok.safetensors", t, {"iterations": "2"})
nan = dict(t); nan["depth"] = ([1, 1, H, W], [float("nan")] + t["depth"][1][1:])
write(d + "/nan.safetensors", nan)
fx0 = dict(t); fx0["K"] = ([1, 3, 3], [0] + K[1:])
write(d + "/fx0.safetensors", fx0)
EOF
"$BA" "$T/ok.safetensors" "$T/ok.out.safetensors" > "$T/ba.log" 2>&1 || { echo "vkdba_ba refused a good input:"; cat "$T/ba.log"; exit 1; }
refused "$BA" "$T/nan.safetensors $T/o.safetensors" "tensor depth has nan at index 0"
refused "$BA" "$T/fx0.safetensors $T/o.safetensors" "tensor K[0] has fx = 0"
refused "$BA" "$T/ok.safetensors $T/o.safetensors --eps nan" "--eps takes a finite number, not 'nan'"
refused "$BA" "$T/ok.safetensors $T/o.safetensors --truncate -5" "--truncate takes an integer from 0 to"
refused "$BA" "$T/ok.safetensors $T/o.safetensors --iterations 2.7" "--iterations takes an integer, not '2.7'"
refused "$BA" "$T/ok.safetensors $T/o.safetensors --truncate 3" "--truncate 3 is more than the 2 iterations"
echo "ok"
