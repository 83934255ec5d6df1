#!/usr/bin/env python3
"""A Monodepth2 model folder -> a vkdba run folder.

usage: import_monodepth2.py MODEL_DIR --run RUN [--ba off|on|prior] [--batch N] [--seed N] [--force]

MODEL_DIR holds what Monodepth2's trainer saves (and its released models ship): encoder.pth (a
ResNet-18 ResnetEncoder's state dict with its `height`, `width` and `use_stereo` entries),
depth.pth (DepthDecoder), pose_encoder.pth (the 6-channel ResnetEncoder) and pose.pth
(PoseDecoder; its frame-0 prediction is the one Monodepth2 uses and the one kept). RUN gets
checkpoint.safetensors (vkdba's checkpoint at step 0, host/train/checkpoint.cpp), options.txt
(`--preset paper`, the model with Monodepth2's widths, and --ba) and an empty log.jsonl, so `vkdba infer
--run RUN`, `vkdba eval --run RUN` and `vkdba train --run RUN --resume` work on it.

With --ba off (the default) the run is Monodepth2's model: vkdba's depth equals Monodepth2's
for the same image (disparity to depth over 0.1..100 m, its defaults). Poses: the translation
is Monodepth2's; the rotation's three numbers are read as vkdba's Rx Ry Rz angles instead of an
axis-angle vector, which agree to first order (they differ by O(angle^2)). With --ba on or
prior the BA layer's parts Monodepth2 lacks are initialised: the damping MLPs exactly as the BA
op initialises them (kernels/ba_ref.cpp ba_mlp_init, seed --seed), the feature-pyramid convs
from nn.Conv2d's default distribution (seeded by --seed). Needs python3-torch.
"""
import argparse
import os
import sys

import numpy as np

import vkdba_weights as vw

PAPER_H, PAPER_W, FEATURE_CHANNELS = 192, 640, 128


def read_encoder(path, in_channels):
    sd = vw.load_pth(path)
    tensors, other = vw.to_numpy_state_dict(sd)
    for k in other:
        if k not in ("height", "width", "use_stereo"):
            raise vw.WeightError("entry '%s' in %s is neither a tensor nor one of height, width, use_stereo" % (k, path))
    vw.check_tensors(tensors, vw.resnet18_shapes(in_channels, prefix="encoder."), path,
                     optional=vw.resnet18_extras(prefix="encoder."))
    return {k[len("encoder."):]: v for k, v in tensors.items() if not k.startswith("encoder.fc.")
            and not k.endswith("num_batches_tracked")}, other


def read_plain(path, expected):
    tensors, other = vw.to_numpy_state_dict(vw.load_pth(path))
    for k in other:
        raise vw.WeightError("entry '%s' in %s is not a tensor" % (k, path))
    vw.check_tensors(tensors, expected, path)
    return tensors


def pose_frames(path):
    """How many frames Monodepth2's PoseDecoder in `path` predicts for (its last conv's width / 6)."""
    tensors, _ = vw.to_numpy_state_dict(vw.load_pth(path))
    b = tensors.get("net.3.bias")
    if b is None:
        raise vw.WeightError("tensor 'net.3.bias' missing in %s (not a Monodepth2 PoseDecoder?)" % path)
    if b.ndim != 1 or b.shape[0] % 6 or b.shape[0] == 0:
        raise vw.WeightError("tensor 'net.3.bias' in %s has shape %s: not 6 numbers per frame" % (path, list(b.shape)))
    return b.shape[0] // 6


def ba_parts(seed):
    """The feature pyramid and the BA layer's MLPs of the paper preset (host/model/networks.cpp
    feature_pyramid over the depth encoder's stem and first three stages)."""
    rng = np.random.default_rng(seed)
    out, C = {}, FEATURE_CHANNELS
    for j, cin in ((3, 256 + 128), (2, C + 64), (1, C + 64)):
        bound = 1.0 / np.sqrt(cin * 9)
        out["fpn.merge_%d.weight" % j] = rng.uniform(-bound, bound, (C, cin, 3, 3)).astype(np.float32)
        out["fpn.merge_%d.bias" % j] = rng.uniform(-bound, bound, (C,)).astype(np.float32)
    for level in range(3):
        out["ba.level%d.mlp" % (level + 1)] = vw.ba_mlp_init(C, seed + 17 * level)
    return out


def import_model(model_dir, ba="off", seed=0):
    """-> (vkdba parameters name -> array, (height, width) of the encoder.pth)."""
    p = {}
    enc, extra = read_encoder(os.path.join(model_dir, "encoder.pth"), 3)
    for k in ("height", "width"):
        if k not in extra:
            raise vw.WeightError("%s has no '%s' entry (Monodepth2's trainer saves the training size there)"
                                 % (os.path.join(model_dir, "encoder.pth"), k))
    size = (int(extra["height"]), int(extra["width"]))
    p.update({"encoder." + k: v for k, v in enc.items()})
    names = vw.md2_depth_names()
    shapes = vw.md2_depth_shapes()
    depth = read_plain(os.path.join(model_dir, "depth.pth"), {names[k]: s for k, s in shapes.items()})
    p.update({k: depth[names[k]] for k in names})
    penc, _ = read_encoder(os.path.join(model_dir, "pose_encoder.pth"), 6)
    p.update({"pose_encoder." + k: v for k, v in penc.items()})
    pose_path = os.path.join(model_dir, "pose.pth")
    pose = read_plain(pose_path, vw.md2_pose_shapes(pose_frames(pose_path)))
    for k, m in vw.md2_pose_names().items():
        v = pose[m]
        if k.startswith("pose.pose_2."):
            v = v[vw.POSE_PERM]  # frame 0's (axis-angle, t) -> vkdba's (t, r)
        p[k] = v
    if ba != "off":
        p.update(ba_parts(seed))
    return {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in p.items()}, size


def write_run(run, params, ba, batch, seed, source, force=False):
    ckpt = os.path.join(run, "checkpoint.safetensors")
    if os.path.exists(ckpt) and not force:
        raise vw.WeightError("%s already exists (--force replaces it)" % ckpt)
    meta = vw.paper_metadata(ba=ba, batch=batch)
    meta["imported_from"] = "monodepth2:" + os.path.basename(os.path.normpath(source))
    vw.write_checkpoint(ckpt, params, meta, seed=seed)
    opts = ["--preset paper", "--ba " + ba]
    if batch != 4:
        opts.append("--batch %d" % batch)
    if seed != 0:
        opts.append("--seed %d" % seed)
    # An empty training log, as a fresh run has: eval's report reads it.
    open(os.path.join(run, "log.jsonl"), "w").close()
    tmp = os.path.join(run, "options.txt.tmp")
    with open(tmp, "w") as f:
        f.write("\n".join(opts) + "\n")
    os.replace(tmp, os.path.join(run, "options.txt"))


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model_dir")
    ap.add_argument("--run", required=True, help="vkdba run folder to write")
    ap.add_argument("--ba", default="off", choices=["off", "on", "prior"])
    ap.add_argument("--batch", type=int, default=4, help="the run's training batch (vkdba --batch)")
    ap.add_argument("--seed", type=int, default=0, help="the run's seed (vkdba --seed); seeds the BA parts")
    ap.add_argument("--force", action="store_true", help="replace the run's checkpoint")
    a = ap.parse_args(argv[1:])
    try:
        if a.batch < 1:
            raise vw.WeightError("--batch takes a positive number, not %d" % a.batch)
        params, size = import_model(a.model_dir, a.ba, a.seed)
        if size != (PAPER_H, PAPER_W):
            raise vw.WeightError("%s was trained at %dx%d; vkdba's model with Monodepth2's widths (the paper preset) "
                                 "runs at %dx%d" % (os.path.join(a.model_dir, "encoder.pth"), size[0], size[1],
                                                    PAPER_H, PAPER_W))
        write_run(a.run, params, a.ba, a.batch, a.seed, a.model_dir, a.force)
    except vw.WeightError as e:
        print("import_monodepth2: %s" % e, file=sys.stderr)
        return 1
    print("wrote %s: %d tensors from %s (BA %s); try: vkdba infer --run %s --out OUT IMAGE"
          % (os.path.join(a.run, "checkpoint.safetensors"), len(params), a.model_dir, a.ba, a.run))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
