#!/usr/bin/env python3
"""How much of a generated dataset Monodepth2's auto-masking drops at the exact geometry.

Warps each snippet's two neighbours into its middle frame with the generator's exact depth
(exact/depth_02) and poses (exact/poses_cam0.txt), through the loss's own warp and SSIM + L1 at
alpha 0.85 (the PyTorch peer's mirror of vkdba's), and counts the pixels where an unwarped
neighbour matches the middle frame better than every warped one that reaches it (the auto-mask's
test): pixels that auto-masking drops even when depth and pose are right. Prints the share by
band of exact depth over the Garg crop's rows (the sky, which has no exact depth, is not
counted), and the mean photometric error of the exact warp against that of the unwarped frames
(a check that the geometry is read right: the warp's must be far lower).

    /usr/bin/python3 tools/automask_share.py runs/data [--drives 16]
"""
import argparse
import glob
import os
import sys

import numpy as np
import torch
from PIL import Image

import peer_train_torch as peer  # the loss's warp and photometric error, as vkdba computes them
from depth_error_by_row import GARG_TOP

BANDS = [0, 5, 10, 15, 20, 30, 40, 60, 80, np.inf]


def calib_k(root):
    path = os.path.join(root, "calib_cam_to_cam.txt")
    if not os.path.exists(path):
        sys.exit("automask_share: %s is missing" % path)
    for line in open(path):
        if line.startswith("P_rect_02:"):
            return np.array([float(v) for v in line.split()[1:]]).reshape(3, 4)[:, :3]
    sys.exit("automask_share: %s has no P_rect_02" % path)


def image(path):
    return torch.tensor(np.asarray(Image.open(path).convert("RGB"), np.float32) / 255).permute(2, 0, 1)[None]


def read_poses(path):
    if not os.path.exists(path):
        sys.exit("automask_share: %s is missing (not a generated drive?)" % path)
    return [np.vstack([np.array([float(v) for v in line.split()]).reshape(3, 4), [0, 0, 0, 1]]) for line in open(path)]


def share(root, drives, pose_offset=0):
    """-> (pixels per band, masked pixels per band, mean warp error, mean identity error) over the
    snippets of the first `drives` drives. pose_offset shifts the source frames' poses by that many
    frames (a wrong geometry, for the check)."""
    K = calib_k(os.path.join(root, "2011_09_26"))
    Kt = torch.tensor(K, dtype=torch.float32)[None]
    folders = sorted(glob.glob(os.path.join(root, "2011_09_26", "*_sync")))[:drives]
    if not folders:
        sys.exit("automask_share: %s holds no 2011_09_26/*_sync drive" % root)
    total, masked, errors = np.zeros(len(BANDS) - 1), np.zeros(len(BANDS) - 1), []
    for d in folders:
        poses = read_poses(os.path.join(d, "exact", "poses_cam0.txt"))
        frames = sorted(glob.glob(os.path.join(d, "image_02", "data", "*.png")))
        for t in range(1, len(frames) - 1):
            target = image(frames[t])
            exact = os.path.join(d, "exact", "depth_02", os.path.basename(frames[t]))
            if not os.path.exists(exact):
                sys.exit("automask_share: %s is missing" % exact)
            depth = np.asarray(Image.open(exact), np.float64) / 256
            z = torch.tensor(np.where(depth > 0, depth, 1e4), dtype=torch.float32)[None, None]  # the sky: far
            warped, unwarped = [], []
            for s in (t - 1, t + 1):
                src = image(frames[s])
                ps = poses[min(max(s + pose_offset * (s - t), 0), len(poses) - 1)]
                T = torch.tensor(np.linalg.inv(ps) @ poses[t], dtype=torch.float32)[None]
                w, valid = peer.warp(src, z, T, Kt)
                # a source whose warp leaves the image does not compete for the pixel
                warped.append(torch.where(valid, peer.photometric_map(w, target, 0.85), torch.inf)[0])
                unwarped.append(peer.photometric_map(src, target, 0.85)[0])
            rep, ident = torch.minimum(*warped).numpy(), torch.minimum(*unwarped).numpy()
            seen = np.isfinite(rep)
            errors.append((rep[seen].mean(), ident[seen].mean()))
            far = np.where(depth > 0, depth, np.inf)
            rows = np.arange(depth.shape[0])[:, None] >= int(GARG_TOP * depth.shape[0])
            for i in range(len(BANDS) - 1):
                sel = (far >= BANDS[i]) & (far < BANDS[i + 1]) & rows
                total[i] += sel.sum()
                masked[i] += (sel & (ident < rep)).sum()
    rep, ident = np.mean(errors, 0)
    return total, masked, float(rep), float(ident)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", help="a generated dataset root")
    ap.add_argument("--drives", type=int, default=16, help="drives to count, in name order (default 16)")
    a = ap.parse_args(argv)
    total, masked, rep, ident = share(a.data, a.drives)
    for i in range(len(BANDS) - 1):
        hi = "" if np.isinf(BANDS[i + 1]) else "%g" % BANDS[i + 1]
        print("%4g-%-3s m: %5.1f%% of the pixels, %5.1f%% of them masked" % (
            BANDS[i], hi, 100 * total[i] / total.sum(), 100 * masked[i] / max(total[i], 1)))
    print("all: %.1f%% masked; photometric error of the exact warp %.4f, of the unwarped frames %.4f" % (
        100 * masked.sum() / total.sum(), rep, ident))


if __name__ == "__main__":
    main(sys.argv[1:])
