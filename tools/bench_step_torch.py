#!/usr/bin/env python3
"""The peer of vkdba's training step in PyTorch (CPU, or CUDA with --device cuda): a Monodepth2-like step with the same
networks as host/model (ResNet-18 encoder + depth decoder, pose encoder + decoder), inverse
warping of two sources at four scales, SSIM + L1 photometric loss with the per-pixel minimum,
edge-aware smoothness, backward and Adam. Prints the median step time.

usage: bench_step_torch.py [--preset cpu|paper] [--batch 4] [--steps 5] [--threads 2] [--device cpu|cuda]
"""
import argparse
import os
import statistics
import sys
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import gen_model_golden as g  # noqa: E402  (the same network definitions as the golden fixture)

PRESETS = {
    "cpu": dict(H=64, W=192, enc=(16, (32, 64, 128, 256)), dec=(8, 16, 32, 64, 128), pose_ch=64),
    "paper": dict(H=192, W=640, enc=(64, (64, 128, 256, 512)), dec=(16, 32, 64, 128, 256), pose_ch=256),
}


def ssim(x, y):
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mx, my = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sx = F.avg_pool2d(x * x, 3, 1) - mx ** 2
    sy = F.avg_pool2d(y * y, 3, 1) - my ** 2
    sxy = F.avg_pool2d(x * y, 3, 1) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    n = (2 * mx * my + c1) * (2 * sxy + c2)
    d = (mx ** 2 + my ** 2 + c1) * (sx + sy + c2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def photometric(pred, target):
    return 0.85 * ssim(pred, target).mean(1, True) + 0.15 * (pred - target).abs().mean(1, True)


def pose_matrix(v):
    t, r = 0.01 * v[:, :3], 0.01 * v[:, 3:]
    cx, cy, cz = torch.cos(r).unbind(1)
    sx, sy, sz = torch.sin(r).unbind(1)
    o, z = torch.ones_like(cx), torch.zeros_like(cx)
    Rx = torch.stack([o, z, z, z, cx, -sx, z, sx, cx], 1).view(-1, 3, 3)
    Ry = torch.stack([cy, z, sy, z, o, z, -sy, z, cy], 1).view(-1, 3, 3)
    Rz = torch.stack([cz, -sz, z, sz, cz, z, z, z, o], 1).view(-1, 3, 3)
    return Rx @ Ry @ Rz, t


def warp(src, depth, R, t, K):
    B, _, H, W = src.shape
    ys, xs = torch.meshgrid(torch.arange(H, dtype=src.dtype, device=src.device),
                            torch.arange(W, dtype=src.dtype, device=src.device), indexing="ij")
    pix = torch.stack([xs, ys, torch.ones_like(xs)], 0).view(1, 3, -1)
    rays = torch.linalg.inv(K) @ pix
    X = R @ (rays * depth.view(B, 1, -1)) + t.view(B, 3, 1)
    uv = (K @ X)[:, :2] / X[:, 2:3].clamp(min=1e-3)
    grid = torch.stack([uv[:, 0] / (W - 1) * 2 - 1, uv[:, 1] / (H - 1) * 2 - 1], -1).view(B, H, W, 2)
    return F.grid_sample(src, grid, padding_mode="border", align_corners=True)


def smooth(disp, img):
    d = disp / (disp.mean((2, 3), True) + 1e-7)
    gx = (d[:, :, :, :-1] - d[:, :, :, 1:]).abs() * torch.exp(-(img[:, :, :, :-1] - img[:, :, :, 1:]).abs().mean(1, True))
    gy = (d[:, :, :-1] - d[:, :, 1:]).abs() * torch.exp(-(img[:, :, :-1] - img[:, :, 1:]).abs().mean(1, True))
    return gx.mean() + gy.mean()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu", help="cpu, or cuda (timed with the device synchronised)")
    a = ap.parse_args()
    if a.device == "cuda" and not torch.cuda.is_available():
        sys.exit("bench_step_torch: --device cuda, but this PyTorch sees no CUDA device")
    dev = torch.device(a.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    torch.set_num_threads(a.threads)
    p = PRESETS[a.preset]
    g.ENC, g.DEC, g.POSE_CH = p["enc"], p["dec"], p["pose_ch"]
    B, H, W, S = a.batch, p["H"], p["W"], 2
    m = g.Model().to(dev)
    opt = torch.optim.Adam(m.parameters(), lr=2e-4)
    frames = torch.rand(B, S + 1, 3, H, W, device=dev)
    K = torch.tensor([[0.58 * W, 0, W / 2], [0, 1.92 * H, H / 2], [0, 0, 1.0]], device=dev).expand(B, 3, 3)
    times = []
    for it in range(a.steps + 1):
        sync()
        t0 = time.perf_counter()
        target = frames[:, 0]
        disps = m.depth(m.encoder((target - 0.45) / 0.225), (H, W))
        pairs = torch.cat([torch.cat([target, frames[:, s + 1]], 1) for s in range(S)], 0)
        pv = m.pose(m.pose_encoder((pairs - 0.45) / 0.225)[4])
        loss = 0
        for sc in range(4):
            disp = F.interpolate(disps[sc], (H, W), mode="bilinear", align_corners=False)
            depth = 1 / (0.01 + (10 - 0.01) * disp)
            depth = depth / depth.mean((2, 3), True)
            maps = []
            for s in range(S):
                R, t = pose_matrix(pv[s * B:(s + 1) * B])
                maps.append(photometric(warp(frames[:, s + 1], depth, R, t, K), target))
                maps.append(photometric(frames[:, s + 1], target) + 1e-5 * torch.rand_like(maps[-1]))
            loss = loss + torch.cat(maps, 1).min(1)[0].mean() / 4
            img = F.interpolate(target, disps[sc].shape[2:], mode="area")
            loss = loss + 1e-3 / 2 ** sc * smooth(disps[sc], img) / 4
        opt.zero_grad()
        loss.backward()
        opt.step()
        sync()
        if it > 0:  # the first step warms up
            times.append(time.perf_counter() - t0)
    where = torch.cuda.get_device_name(dev) if dev.type == "cuda" else "%d threads" % a.threads
    print("pytorch step %s %dx%d batch %d, %s: median %.3f s (min %.3f) over %d steps"
          % (a.preset, H, W, B, where, statistics.median(times), min(times), len(times)))


if __name__ == "__main__":
    main()
