#!/usr/bin/env python3
"""A vkdba run's weights -> Monodepth2's four-file model folder.

usage: export_monodepth2.py RUN OUT_DIR [--checkpoint FILE] [--ema]

Writes OUT_DIR/encoder.pth, depth.pth, pose_encoder.pth and pose.pth with the key names of
Monodepth2's ResnetEncoder(18), DepthDecoder, ResnetEncoder(18, num_input_images=2) and
PoseDecoder(num_input_features=1, num_frames_to_predict_for=2) state dicts, so its networks load
them with load_state_dict (and its test_simple.py / evaluate_depth.py read the folder). encoder.pth
carries `height`, `width` and `use_stereo` (False) as Monodepth2's trainer saves them. The parts
vkdba has no use for are written as zeros: the encoders' ImageNet classifiers (fc.*) and the
batch-norm counters. The pose decoder's two frame predictions are both vkdba's one (Monodepth2
uses frame 0's).

The run must have Monodepth2's architecture: ResNet-18 encoders (the paper preset), decoder
widths 16,32,64,128,256 without batch norm or residual heads, pose decoder width 256, and
Monodepth2's input normalisation. The BA layer's parts are not exported. Needs python3-torch.
"""
import argparse
import os
import sys

import numpy as np

import vkdba_weights as vw


def check_architecture(cfg, source):
    problems = []
    if cfg["encoder"] != vw.RESNET18 or cfg["pose_encoder"] != vw.RESNET18:
        problems.append("encoders %s / %s, not ResNet-18's %s" % (cfg["encoder"], cfg["pose_encoder"], vw.RESNET18))
    if cfg["decoder"] != vw.MD2_DECODER:
        problems.append("decoder widths %s, not %s" % (cfg["decoder"], vw.MD2_DECODER))
    if cfg["decoder_bn"] or cfg["residual_heads"]:
        problems.append("a decoder with batch norm or residual heads")
    if cfg["pose_channels"] != vw.MD2_POSE_CHANNELS:
        problems.append("pose decoder width %d, not %d" % (cfg["pose_channels"], vw.MD2_POSE_CHANNELS))
    if cfg["input_norm"] != "monodepth2":
        problems.append("input normalisation '%s' (Monodepth2's encoder normalises by 0.45 / 0.225)" % cfg["input_norm"])
    if problems:
        raise vw.WeightError("%s is not Monodepth2's architecture: %s" % (source, "; ".join(problems)))


def encoder_state(params, prefix, source):
    """vkdba's `prefix.*` encoder -> a ResnetEncoder state dict (keys `encoder.<torchvision name>`)."""
    import torch
    in_ch = 6 if prefix == "pose_encoder" else 3
    sd = {}
    for name, shape in vw.resnet18_shapes(in_ch).items():
        k = prefix + "." + name
        if k not in params:
            raise vw.WeightError("tensor '%s' missing in %s" % (k, source))
        if tuple(params[k].shape) != shape:
            raise vw.WeightError("tensor '%s' in %s has shape %s, expected %s" % (k, source, list(params[k].shape), list(shape)))
        sd["encoder." + name] = torch.from_numpy(params[k].copy())
    for name, shape in vw.resnet18_extras().items():
        dtype = torch.int64 if name.endswith("num_batches_tracked") else torch.float32
        sd["encoder." + name] = torch.zeros(shape, dtype=dtype)
    return sd


def export(params, cfg, out_dir, source):
    import torch
    check_architecture(cfg, source)
    os.makedirs(out_dir, exist_ok=True)

    def get(k, shape):
        if k not in params:
            raise vw.WeightError("tensor '%s' missing in %s" % (k, source))
        if tuple(params[k].shape) != tuple(shape):
            raise vw.WeightError("tensor '%s' in %s has shape %s, expected %s" % (k, source, list(params[k].shape), list(shape)))
        return torch.from_numpy(params[k].copy())

    files = {}
    enc = encoder_state(params, "encoder", source)
    enc["height"], enc["width"], enc["use_stereo"] = cfg["height"], cfg["width"], False
    files["encoder.pth"] = enc
    shapes = vw.md2_depth_shapes()
    files["depth.pth"] = {m: get(k, shapes[k]) for k, m in vw.md2_depth_names().items()}
    files["pose_encoder.pth"] = encoder_state(params, "pose_encoder", source)
    pose, md2 = {}, vw.md2_pose_shapes(2)
    for k, m in vw.md2_pose_names().items():
        if k.startswith("pose.pose_2."):
            v = get(k, (6,) + md2[m][1:])[vw.POSE_PERM]  # vkdba's (t, r) -> (axis-angle, t)
            pose[m] = torch.cat([v, v], 0)
        else:
            pose[m] = get(k, md2[m])
    files["pose.pth"] = pose
    for name, sd in files.items():
        path = os.path.join(out_dir, name)
        torch.save(sd, path + ".tmp")
        os.replace(path + ".tmp", path)
    return sorted(files)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run")
    ap.add_argument("out_dir")
    ap.add_argument("--checkpoint", help="checkpoint file (default RUN/checkpoint.safetensors)")
    ap.add_argument("--ema", action="store_true", help="the weights' moving average (a run trained with --ema)")
    a = ap.parse_args(argv[1:])
    path = a.checkpoint or os.path.join(a.run, "checkpoint.safetensors")
    try:
        tensors, meta = vw.read_safetensors(path)
        cfg = vw.parse_config(meta, path)
        params = vw.weights_of(tensors, path, a.ema)
        names = export(params, cfg, a.out_dir, path)
    except vw.WeightError as e:
        print("export_monodepth2: %s" % e, file=sys.stderr)
        return 1
    note = ""
    if abs(cfg["min_depth"] - 0.1) > 1e-6 or abs(cfg["max_depth"] - 100) > 1e-3:
        note = " (trained for depths %g..%g m: pass --min_depth / --max_depth to Monodepth2)" % (cfg["min_depth"], cfg["max_depth"])
    print("wrote %s into %s%s" % (", ".join(names), a.out_dir, note))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
