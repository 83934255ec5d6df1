#!/bin/bash
# Datasets on disk through the main command. A KITTI raw tree with two date folders of different
# image sizes and calibrations (plus odometry and Cityscapes), a split in the field's format,
# the tree read-only; then: train 3 steps, evaluate depth on a test list and pose on an
# odometry sequence, infer; train on Cityscapes and start a KITTI run from it with --init. The
# tree must be byte for byte what it was (chmod does not stop root, so it is also compared).
# And on the generated data, --dataset kitti / odometry give the generated path's numbers.
#   datasets_cli.sh VKDBA VKDBA_GENERATE
set -euo pipefail
VKDBA=$1 GEN=$2
T=$(mktemp -d)
trap 'chmod -R u+w "$T"; rm -rf "$T"' EXIT
K=$T/kitti
run() {  # run LOG ARGS...: vkdba must succeed
  local log=$1
  shift
  "$VKDBA" "$@" --no-progress > "$T/$log" 2>&1 || { echo "failed: vkdba $*"; cat "$T/$log"; exit 1; }
}
refused() {  # refused "EXPECTED" ARGS...: vkdba must fail with the message
  local want=$1
  shift
  if "$VKDBA" "$@" --no-progress > "$T/refused.log" 2>&1; then echo "accepted: vkdba $*"; cat "$T/refused.log"; exit 1; fi
  grep -qF -- "$want" "$T/refused.log" || { echo "vkdba $*: expected '$want', got:"; cat "$T/refused.log"; exit 1; }
}
json() { python3 -c "import json,sys; j=json.load(open(sys.argv[1])); print($2)" "$1"; }

# Date 2011_09_26 at 40x132 with odometry 09 and a Cityscapes sequence; 2011_09_30 at 38x126.
"$GEN" --out "$K" --height 40 --width 132 --drives 1 --frames 12 --test-drives 1 --test-frames 8 --test-list 4 \
  --odometry-sequences 09 --odometry-frames 10 --cityscapes-sequences 1 --quiet --seed 1 > /dev/null
"$GEN" --out "$T/b" --date 2011_09_30 --height 38 --width 126 --drives 1 --frames 10 --test-drives 1 \
  --test-frames 6 --test-list 3 --odometry-sequences "" --quiet --seed 2 > /dev/null
cp -r "$T/b/2011_09_30" "$K/"
grep -q "S_rect_02: 1.260000e+02 3.800000e+01" "$K/2011_09_30/calib_cam_to_cam.txt"
# The field's format: training frames unpadded ("... 473 r"), test frames padded.
S=$T/split
mkdir -p "$S"
cat "$K/splits/train_files.txt" "$T/b/splits/train_files.txt" | sed -E 's/ 0+([0-9])/ \1/' > "$S/train_files.txt"
cat "$K/splits/val_files.txt" "$T/b/splits/val_files.txt" | sed -E 's/ 0+([0-9])/ \1/' > "$S/val_files.txt"
cat "$K/splits/test_files.txt" "$T/b/splits/test_files.txt" > "$S/test_files.txt"
grep -q "^2011_09_30/2011_09_30_drive_0001_sync [1-9][0-9]* [lr]$" "$S/train_files.txt"
n_train=$(wc -l < "$S/train_files.txt")
n_test=$(wc -l < "$S/test_files.txt")
listing() { (cd "$K" && find . -printf '%p %s %T@\n' | sort && find . -type f -exec sha256sum {} + | sort); }
listing > "$T/before.txt"
chmod -R a-w "$K"

# A frame missing from the list: refused naming it and the count; --skip-missing trains on the rest.
cp "$S/train_files.txt" "$T/missing.txt"
echo "2011_09_30/2011_09_30_drive_0001_sync 40 l" >> "$T/missing.txt"
refused "1 missing frame" train --preset tiny --ba off --steps 1 --dataset kitti --data "$K" --split "$T/missing.txt" --run "$T/m"
grep -qF "2011_09_30/2011_09_30_drive_0001_sync/image_02/data/0000000040.png" "$T/refused.log" ||
  { echo "the missing frame is not named:"; cat "$T/refused.log"; exit 1; }

# Train 3 steps on both dates (the split folder: train_files.txt and val_files.txt).
run train.log train --preset tiny --ba off --steps 3 --dataset kitti --data "$K" --split "$S" --run "$T/r" --val-every 2
grep -qF "$S/train_files.txt: $n_train entries" "$T/train.log" || { cat "$T/train.log"; exit 1; }
[ "$(grep -c '"loss"' "$T/r/log.jsonl")" = 3 ] || { echo "not 3 steps"; cat "$T/r/log.jsonl"; exit 1; }
ls "$T/r/cache"/index_*.txt > /dev/null
# The same list with a missing frame, skipped.
run skip.log train --preset tiny --ba off --steps 1 --dataset kitti --data "$K" --split "$T/missing.txt" --skip-missing \
  --run "$T/m" --val-every 0
grep -qF -- "--skip-missing: 1 entries left out for 1 missing frames" "$T/skip.log" || { cat "$T/skip.log"; exit 1; }

# Depth on the test list (the run's saved --split is its training split: eval takes its own).
run eval.log eval --run "$T/r" --split "$S/test_files.txt" --cache "$T/cache"
[ "$(json "$T/r/eval.json" "j['depth']['num_images']")" = "$n_test" ] || { cat "$T/r/eval.json"; exit 1; }
ls "$T/cache/gt"/gt_*.bin > /dev/null
cp "$T/r/eval.json" "$T/depth1.json"
# Without --split, eval's list is the Eigen test split, not the run's training split.
refused "splits/eigen/test_files.txt" eval --run "$T/r"
# Again from the ground-truth cache: the same numbers.
run eval2.log eval --run "$T/r" --split "$S/test_files.txt" --cache "$T/cache"
[ "$(json "$T/r/eval.json" "j['depth']['metrics']")" = "$(json "$T/depth1.json" "j['depth']['metrics']")" ] ||
  { echo "the cached ground truth gave other numbers"; exit 1; }
run eval3.log eval --run "$T/r" --split "$S/test_files.txt" --no-median-scaling
[ "$(json "$T/r/eval.json" "j['depth']['options']['median_scaling']")" = False ] || { cat "$T/r/eval.json"; exit 1; }
# Pose on the odometry sequence: ATE per sequence and its trajectory plot.
run pose.log eval --run "$T/r" --dataset odometry --data "$K/odometry" --sequences 9
json "$T/r/eval.json" "j['pose']['09']['ate_mean']" > /dev/null
[ -s "$T/r/trajectory_09.png" ] && [ -s "$T/r/09_pred_kitti.txt" ]

# Infer an image of the second date: float32 depth at the image's own size, only what --save asks.
run infer.log infer --run "$T/r" --out "$T/out" --save npy,png16 "$K/2011_09_30/2011_09_30_drive_0001_sync/image_02/data/0000000003.png"
python3 - "$T/out/0000000003_depth.npy" <<'EOF'
import ast, struct, sys
b = open(sys.argv[1], "rb").read()
n = struct.unpack("<H", b[8:10])[0]
h = ast.literal_eval(b[10:10 + n].decode())
assert h["descr"] == "<f4" and h["shape"] == (38, 126), h
assert len(b) == 10 + n + 4 * 38 * 126
d = struct.unpack("<%df" % (38 * 126), b[10 + n:])
assert all(v > 0 for v in d), "depth must be positive"
EOF
[ -s "$T/out/0000000003_depth.png" ] && [ ! -e "$T/out/0000000003_disp.png" ]
refused "--save takes a list of npy, png16 and color" infer --run "$T/r" --out "$T/out" --save npz "$K"

# Odometry training on a sequence (its frames from times.txt), and a cache inside the dataset refused.
run odom.log train --preset tiny --ba off --steps 3 --dataset odometry --data "$K/odometry" --sequences 09 --run "$T/o" \
  --val-every 0
grep -qF "odometry_train_09.txt: 10 entries, 2 with neighbours outside their video left out" "$T/odom.log" ||
  { cat "$T/odom.log"; exit 1; }
refused "is inside the dataset --data $K" train --preset tiny --steps 1 --dataset kitti --data "$K" --split "$S" \
  --cache "$K/cache" --run "$T/c"

# Cityscapes (the hood crop), then a KITTI run that starts from its weights.
run cs.log train --preset tiny --ba off --steps 3 --dataset cityscapes --data "$K/cityscapes" --run "$T/cs"
run init.log train --preset tiny --ba off --steps 3 --dataset kitti --data "$K" --split "$S" --init "$T/cs" --run "$T/i" \
  --val-every 0
grep -qF "starting from the weights of $T/cs/checkpoint.safetensors" "$T/init.log" || { cat "$T/init.log"; exit 1; }
refused "--init $T/cs: its weights do not fit this model" train --preset tiny --ba on --steps 1 --dataset kitti \
  --data "$K" --split "$S" --init "$T/cs" --run "$T/i2"
refused "--init $T/none: no checkpoint" train --preset tiny --steps 1 --dataset kitti --data "$K" --split "$S" \
  --init "$T/none" --run "$T/i3"

chmod -R u+w "$K"
listing > "$T/after.txt"
cmp -s "$T/before.txt" "$T/after.txt" || { echo "the dataset changed:"; diff "$T/before.txt" "$T/after.txt" | head; exit 1; }

# The generated data through --dataset kitti and odometry: the generated path's numbers.
run gen.log eval --run "$T/r" --dataset generated --data "$T/gen"
cp "$T/r/eval.json" "$T/gen.json"
run genk.log eval --run "$T/r" --dataset kitti --data "$T/gen" --split "$T/gen/splits/test_files.txt"
[ "$(json "$T/r/eval.json" "j['depth']")" = "$(json "$T/gen.json" "j['depth']")" ] ||
  { echo "--dataset kitti on the generated tree: other depth numbers"; exit 1; }
run geno.log eval --run "$T/r" --dataset odometry --data "$T/gen/odometry" --sequences 09
[ "$(json "$T/r/eval.json" "j['pose']")" = "$(json "$T/gen.json" "j['pose']")" ] ||
  { echo "--dataset odometry on the generated tree: other pose numbers"; exit 1; }
# Training too: the same frames (with the generated data's static filter) give the same losses.
run gtrain.log train --preset tiny --ba off --steps 2 --data "$T/gen" --run "$T/g1" --val-every 0
run ktrain.log train --preset tiny --ba off --steps 2 --dataset kitti --data "$T/gen" --split "$T/gen/splits" \
  --static-filter on --run "$T/g2" --val-every 0
losses() { python3 -c "import json,sys; print([json.loads(l)['loss'] for l in open(sys.argv[1]) if '\"loss\"' in l])" "$1"; }
[ "$(losses "$T/g1/log.jsonl")" = "$(losses "$T/g2/log.jsonl")" ] ||
  { echo "--dataset kitti on the generated tree trained differently:"; losses "$T/g1/log.jsonl"; losses "$T/g2/log.jsonl"; exit 1; }
echo "datasets on disk: train, eval, infer, cityscapes, --init; the dataset unchanged"
