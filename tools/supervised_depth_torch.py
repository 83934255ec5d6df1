#!/usr/bin/env python3
"""The depth network trained on the generator's exact depth: what the network and the training
budget reach when the depth itself is the target, the ceiling a self-supervised run of the same
network and steps is measured against.

usage: supervised_depth_torch.py DATA --like RUN [--start FILE] [--out DIR] [--epochs 5]
                                 [--lr-step-epochs 4] [--steps N]
                                 [--lr X] [--encoder S;A,B,C,D] [--decoder A,B,C,D,E] [--threads 2]

DATA is a generated dataset (vkdba_generate, or the folder `vkdba` generates into): its
splits/train_files.txt and test_files.txt, each frame's image_02/data/<frame>.png and
exact/depth_02/<frame>.png (16-bit, depth * 256). RUN is a vkdba run folder of the model to
mirror: its checkpoint's metadata gives the network (tools/vkdba_weights.py's layers), the input
size and the depth range. --start takes the depth network's starting weights from a checkpoint
(a `vkdba train --dump-batches DIR` folder's DIR/start.safetensors holds vkdba's initialisation
of the run's seed); without it the network starts from PyTorch's default initialisation.

Training mirrors vkdba's schedule: batch 4 of shuffled training targets, --epochs epochs of
len(train_files) // 4 steps (--steps N stops sooner), Adam (0.9, 0.999, 1e-8) at --lr (default:
that of --start), x0.1 every --lr-step-epochs epochs, random horizontal flips. The defaults are
the cpu preset's schedule; Monodepth2's (the paper preset's) is --epochs 20 --lr-step-epochs 15.
The loss is the scale-invariant log error (Eigen et al. 2014, lambda 0.85) of each of the four
heads' depth, upsampled bilinearly to the input size, on the pixels with exact depth in
(1e-3, 80) m; the depth of a head is vkdba's, 1 / (1/max + (1/min - 1/max) sigmoid).

At the end it prints the test frames' abs_rel against the exact depth (the Garg crop's rows, up
to 80 m, median-scaled per image) beside the training set's mean depth map scored the same way,
and the same for every second training frame. With --out (only when the network is the run's,
without --encoder/--decoder) it writes a run folder holding the run's checkpoint with the depth
network's tensors replaced by the trained ones, so `vkdba eval --run DIR` scores it against the
lidar like any run (the pose network stays the run's).

Needs Debian's python3-torch, python3-numpy and python3-pil; run with /usr/bin/python3.
"""
import argparse
import json
import os
import shutil
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import vkdba_weights as vw  # noqa: E402
from depth_error_by_row import scaled_errors  # noqa: E402


def read_frames(data, split):
    from PIL import Image
    path = os.path.join(data, "splits", split + "_files.txt")
    if not os.path.exists(path):
        raise vw.WeightError("%s: no such split list (a generated dataset has splits/%s_files.txt)" % (path, split))
    images, depths = [], []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            parts = line.split()
            if len(parts) < 2:
                raise vw.WeightError("%s line %d: '%s' is not '<drive folder> <frame>'" % (path, n, line.strip()))
            img = os.path.join(data, parts[0], "image_02", "data", "%010d.png" % int(parts[1]))
            exact = os.path.join(data, parts[0], "exact", "depth_02", "%010d.png" % int(parts[1]))
            for p in (img, exact):
                if not os.path.exists(p):
                    raise vw.WeightError("%s line %d: no %s (only a generated dataset has exact depth)" % (path, n, p))
            images.append(np.asarray(Image.open(img).convert("RGB"), np.float32) / 255)
            depths.append(np.asarray(Image.open(exact), np.float32) / 256)
    if not images:
        raise vw.WeightError("%s lists no frames" % path)
    return np.stack(images).transpose(0, 3, 1, 2), np.stack(depths)[:, None]


def abs_rel(pred, gt):
    """Mean abs_rel over the Garg crop's rows and exact depth in (1e-3, 80) m, median-scaled per image."""
    _, valid, err = scaled_errors(pred[:, 0], gt[:, 0])
    return float(err[valid].mean())


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data")
    ap.add_argument("--like", required=True, help="the vkdba run folder whose model is mirrored")
    ap.add_argument("--start", help="a checkpoint holding the depth network's starting weights")
    ap.add_argument("--out", help="write the trained network as a run folder, for vkdba eval")
    ap.add_argument("--epochs", type=int, default=5, help="epochs (default 5, the cpu preset's)")
    ap.add_argument("--lr-step-epochs", type=int, default=4,
                    help="the rate x0.1 every N epochs (default 4, the cpu preset's; 0: off)")
    ap.add_argument("--steps", type=int, default=0, help="stop after N steps")
    ap.add_argument("--lr", type=float, help="Adam's rate (default: --start's, the rate of the run it starts)")
    ap.add_argument("--encoder", help="another encoder, 'stem;stage widths' (only printed, not --out)")
    ap.add_argument("--decoder", help="other decoder widths, finest first (only printed, not --out)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv[1:])
    import torch
    import torch.nn.functional as F
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    try:
        ckpt = os.path.join(a.like, "checkpoint.safetensors")
        tensors, meta = vw.read_safetensors(ckpt)
        cfg = vw.parse_config(meta, ckpt)
        if a.encoder:
            stem, stages = a.encoder.split(";")
            cfg["encoder"] = (int(stem), tuple(int(x) for x in stages.split(",")))
        if a.decoder:
            cfg["decoder"] = tuple(int(x) for x in a.decoder.split(","))
        if a.out and (a.encoder or a.decoder):
            raise vw.WeightError("--out writes the run's own network; it does not take --encoder or --decoder")
        if a.start and (a.encoder or a.decoder):
            raise vw.WeightError("--start holds the run's own network; other widths (--encoder, --decoder) start "
                                 "from PyTorch's initialisation, without --start")
        net = vw.depth_network(cfg, all_scales=True)
        lr = a.lr
        if a.start:
            start, start_meta = vw.read_safetensors(a.start)
            _, sd = vw.depth_state(start, cfg, all_scales=True)
            net.load_state_dict(sd)
            if lr is None and start_meta.get("state.step") == "0":
                lr = float(start_meta["state.lr"])
        if lr is None:
            raise vw.WeightError("give --lr: only a starting checkpoint of step 0 (--start) says the run's rate")
        train_x, train_g = read_frames(a.data, "train")
        test_x, test_g = read_frames(a.data, "test")
    except (vw.WeightError, ValueError) as e:
        print("supervised_depth_torch: %s" % e, file=sys.stderr)
        return 1
    H, W = cfg["height"], cfg["width"]
    if train_x.shape[2:] != (H, W):
        print("supervised_depth_torch: %s's frames are %dx%d, the run's model takes %dx%d" % (
            a.data, train_x.shape[2], train_x.shape[3], H, W), file=sys.stderr)
        return 1

    per_epoch = len(train_x) // 4
    steps = min(a.steps, a.epochs * per_epoch) if a.steps else a.epochs * per_epoch
    epochs = -(-steps // per_epoch)
    opt = torch.optim.Adam(net.parameters(), lr=lr, betas=(0.9, 0.999), eps=1e-8)
    X, G = torch.from_numpy(train_x), torch.from_numpy(train_g)
    net.train()
    log, t0, step = [], time.time(), 0
    print("%d training frames, %d steps of 4 at lr %g (x0.1 every %d epochs of %d steps), %d test frames" % (
        len(train_x), steps, lr, a.lr_step_epochs, per_epoch, len(test_x)), flush=True)
    for epoch in range(epochs):
        order = rng.permutation(len(train_x))
        for g in opt.param_groups:
            g["lr"] = lr * 0.1 ** (epoch // a.lr_step_epochs if a.lr_step_epochs else 0)
        for b in range(min(per_epoch, steps - step)):
            idx = torch.from_numpy(order[4 * b:4 * b + 4])
            x, g = X[idx], G[idx]
            flip = torch.from_numpy(rng.random(4) < 0.5)
            x = torch.where(flip[:, None, None, None], x.flip(3), x)
            g = torch.where(flip[:, None, None, None], g.flip(3), g)
            valid = (g > 1e-3) & (g < 80)
            loss = 0
            for d in net(x):
                d = F.interpolate(d, size=(H, W), mode="bilinear", align_corners=False)
                e = (torch.log(vw.disp_to_depth(d, cfg)) - torch.log(g.clamp(min=1e-3)))[valid]
                loss = loss + ((e ** 2).mean() - 0.85 * e.mean() ** 2) / 4
            opt.zero_grad()
            loss.backward()
            opt.step()
            step += 1
            log.append({"step": step, "epoch": epoch, "loss": float(loss), "lr": opt.param_groups[0]["lr"]})
            if step % 100 == 0 or step == steps:
                print("step %d/%d  loss %.4f  %.0f s" % (step, steps, float(loss), time.time() - t0), flush=True)
    net.eval()
    with torch.no_grad():
        pred_test = vw.disp_to_depth(net(torch.from_numpy(test_x))[0], cfg).numpy()
        pred_train = vw.disp_to_depth(net(torch.from_numpy(train_x[::2]))[0], cfg).numpy()
    # The mean depth map as vkdba_baselines makes it: depth capped at 80 m, sky counted as 80 m.
    mean = np.where(train_g > 0, np.minimum(train_g, 80), 80).mean(0, keepdims=True)
    mean_map = np.broadcast_to(mean, test_g.shape)
    net_err, mean_err = abs_rel(pred_test, test_g), abs_rel(mean_map, test_g)
    print("test frames: abs_rel %.3f against the exact depth; the training set's mean depth map %.3f (ratio %.2f)" % (
        net_err, mean_err, net_err / mean_err))
    mean_tr = np.broadcast_to(mean, train_g[::2].shape)
    print("every second training frame: abs_rel %.3f; the mean depth map in-sample %.3f" % (
        abs_rel(pred_train, train_g[::2]), abs_rel(mean_tr, train_g[::2])))
    if a.out:
        os.makedirs(a.out, exist_ok=True)
        out = dict(tensors)
        for k, v in net.state_dict().items():
            if not k.endswith("num_batches_tracked"):
                out[k] = v.detach().float().numpy()
        out = {k: v for k, v in out.items() if not k.startswith(("optimizer.", "ema."))}
        m = {k: v for k, v in meta.items() if k.startswith(("model.", "train."))}
        m.update({"format": "vkdba-checkpoint-1", "state.step": str(steps), "state.epoch": str(epochs - 1),
                  "state.samples_in_epoch": str(4 * (steps - (epochs - 1) * per_epoch)), "state.lr": repr(opt.param_groups[0]["lr"]),
                  "state.best_val": "1e+30", "state.bad_vals": "0", "state.train_seconds": repr(time.time() - t0)})
        vw.write_safetensors(os.path.join(a.out, "checkpoint.safetensors"), out, m)
        shutil.copyfile(os.path.join(a.like, "options.txt"), os.path.join(a.out, "options.txt"))
        with open(os.path.join(a.out, "log.jsonl"), "w") as f:
            for r in log:
                f.write(json.dumps(r) + "\n")
        print("wrote %s (vkdba eval --run %s)" % (a.out, a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
