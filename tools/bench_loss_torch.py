#!/usr/bin/env python3
"""The computation of tools/bench_loss.cpp in PyTorch, for comparison on the same cores.

One training step's self-supervised loss, forward + backward: 4 scales x (bilinear upsampling
of the depth to the input size, inverse warping of 2 source views with grid_sample (border
padding), Monodepth2's SSIM + L1 reprojection loss with auto-masking (identity loss + 1e-5
noise) and the per-pixel minimum) + edge-aware smoothness (weight 1e-3/2^i) at each scale,
batch 4. Gradients reach the depth and disparity at every scale and the poses.

Run: python3 tools/bench_loss_torch.py [--size 192x640] [--batch 4] [--reps 7] [--threads 2] [--cpu-time]
Prints the median over reps after one warm-up; --cpu-time reports process CPU time / threads.
"""
import argparse
import os
import sys
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(__file__))
from gen_vs_golden import reprojection_loss, smooth_loss  # noqa: E402  (the Monodepth2 formulas)


def warp(src, depth, pose, K):
    B, C, H, W = src.shape
    ys, xs = torch.meshgrid(torch.arange(H, dtype=src.dtype), torch.arange(W, dtype=src.dtype), indexing="ij")
    fx, fy, cx, cy = (K[:, i, j].reshape(B, 1) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
    d = depth.reshape(B, -1)
    xs, ys = xs.reshape(1, -1), ys.reshape(1, -1)
    P = torch.stack([(xs - cx) / fx * d, (ys - cy) / fy * d, d], dim=1)
    X = pose[:, :3, :3] @ P + pose[:, :3, 3:]
    z = X[:, 2].clamp(min=1e-3)
    u = fx * X[:, 0] / z + cx
    v = fy * X[:, 1] / z + cy
    grid = torch.stack([(2 * u + 1) / W - 1, (2 * v + 1) / H - 1], dim=-1).reshape(B, H, W, 2)
    return F.grid_sample(src, grid, mode="bilinear", padding_mode="border", align_corners=False)


def pose_vec(p):
    t = 0.01 * p[..., :3]
    a = 0.01 * p[..., 3:]
    c, s = torch.cos(a), torch.sin(a)
    one, zero = torch.ones_like(c[..., 0]), torch.zeros_like(c[..., 0])
    Rx = torch.stack([one, zero, zero, zero, c[..., 0], -s[..., 0], zero, s[..., 0], c[..., 0]], -1).reshape(*p.shape[:-1], 3, 3)
    Ry = torch.stack([c[..., 1], zero, s[..., 1], zero, one, zero, -s[..., 1], zero, c[..., 1]], -1).reshape(*p.shape[:-1], 3, 3)
    Rz = torch.stack([c[..., 2], -s[..., 2], zero, s[..., 2], c[..., 2], zero, zero, zero, one], -1).reshape(*p.shape[:-1], 3, 3)
    T = torch.zeros(*p.shape[:-1], 4, 4)
    T[..., :3, :3] = Rx @ Ry @ Rz
    T[..., :3, 3] = t
    T[..., 3, 3] = 1
    return T


def step(target, sources, pose, K, depths, disps, images):
    B, _, H, W = target.shape
    loss = 0.0
    identity = [reprojection_loss(s, target) for s in sources]
    for i in range(4):
        d = depths[i] if i == 0 else F.interpolate(depths[i], [H, W], mode="bilinear", align_corners=False)
        reproj = [reprojection_loss(warp(s, d, pose[:, j], K), target) for j, s in enumerate(sources)]
        ident = torch.cat(identity, 1) + torch.rand(B, len(sources), H, W) * 1e-5
        combined = torch.cat([ident, torch.cat(reproj, 1)], 1)
        loss = loss + torch.min(combined, dim=1)[0].mean() / 4
        loss = loss + 1e-3 / 2 ** i * smooth_loss(disps[i], images[i]) / 4
    loss.backward()
    return loss


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="192x640")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cpu-time", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    H, W = (int(x) for x in a.size.split("x"))
    B = a.batch
    torch.manual_seed(0)
    target = torch.rand(B, 3, H, W)
    sources = [torch.rand(B, 3, H, W) for _ in range(2)]
    K = torch.tensor([[0.58 * W, 0, 0.5 * W - 0.5], [0, 1.92 * H, 0.5 * H - 0.5], [0, 0, 1]]).expand(B, 3, 3)
    pv = (torch.rand(B, 2, 6) * 2 - 1).requires_grad_()
    depths = [(5 + 25 * torch.rand(B, 1, H >> i, W >> i)).requires_grad_() for i in range(4)]
    disps = [(0.01 + 0.29 * torch.rand(B, 1, H >> i, W >> i)).requires_grad_() for i in range(4)]
    images = [torch.rand(B, 3, H >> i, W >> i) for i in range(4)]
    times = []
    for r in range(a.reps + 1):
        for t in [pv] + depths + disps:
            t.grad = None
        w0, c0 = time.perf_counter(), time.process_time()
        pose = pose_vec(pv)
        L = step(target, sources, pose, K, depths, disps, images)
        dt = (time.process_time() - c0) / a.threads if a.cpu_time else time.perf_counter() - w0
        if r > 0:
            times.append(dt * 1e3)
    times.sort()
    print(f"torch loss fwd+bwd {H}x{W} batch {B}, 4 scales, 2 sources: median {times[len(times) // 2]:.1f} ms "
          f"({'cpu/threads' if a.cpu_time else 'wall'}, {a.reps} reps, min {times[0]:.1f}, max {times[-1]:.1f}), "
          f"{a.threads} threads, loss {L.item():.5f}")


if __name__ == "__main__":
    main()
