#!/usr/bin/env python3
"""Golden fixtures for view synthesis and the self-supervised losses, computed with PyTorch.

Writes tests/data/vs_warp.safetensors, vs_ssim.safetensors, vs_smooth.safetensors and
vs_upsample.safetensors. Everything is computed in float64 and stored as float32.

- Warping uses F.grid_sample (bilinear, align_corners=False). Our pixel convention puts pixel
  centres at integer coordinates; grid_sample's normalised coordinate for pixel x is
  g = (2x + 1)/W - 1, which maps back to x exactly under align_corners=False. Sample points are
  generic (not exact integers), where our x0 = min(floor(x), W-2) rule and grid_sample agree.
- SSIM and the reprojection loss are written the way Monodepth2 writes them (ReflectionPad2d(1)
  + AvgPool2d(3, 1), clamp((1 - SSIM)/2, 0, 1), 0.85 SSIM + 0.15 L1, means over channels).
- Smoothness is Monodepth2's get_smooth_loss on mean-normalised disparity.
Gradients come from autograd against a fixed random upstream gradient.

Run: python3 tools/gen_vs_golden.py [output_dir]   (default tests/data)
"""
import json
import os
import struct
import sys

import torch
import torch.nn.functional as F


def write_safetensors(path, tensors, metadata=None):
    """A minimal safetensors writer: 8-byte header length, JSON header, raw little-endian data."""
    header, blobs, offset = {}, [], 0
    for name in sorted(tensors):
        t = tensors[name].detach().to(torch.float32).contiguous()
        raw = t.numpy().astype("<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(t.shape), "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    if metadata:
        header["__metadata__"] = {k: str(v) for k, v in metadata.items()}
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for b in blobs:
            f.write(b)


def se3_exp(xi):
    """xi [N,6] = (v, w) -> [N,4,4], by the matrix exponential of the 4x4 twist."""
    n = xi.shape[0]
    X = torch.zeros(n, 4, 4, dtype=xi.dtype)
    v, w = xi[:, :3], xi[:, 3:]
    X[:, 0, 1], X[:, 0, 2], X[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    X[:, 1, 0], X[:, 2, 0], X[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    X[:, :3, 3] = v
    return torch.matrix_exp(X)


def warp(src, depth, pose, K, padding):
    """Inverse warp of src [B,C,H,W] into the target view; pose [B,4,4] maps target to source."""
    B, C, H, W = src.shape
    ys, xs = torch.meshgrid(torch.arange(H, dtype=src.dtype), torch.arange(W, dtype=src.dtype), indexing="ij")
    fx, fy, cx, cy = K[:, 0, 0, None, None], K[:, 1, 1, None, None], K[:, 0, 2, None, None], K[:, 1, 2, None, None]
    d = depth[:, 0]
    P = torch.stack([(xs - cx) / fx * d, (ys - cy) / fy * d, d], dim=1).reshape(B, 3, -1)
    X = pose[:, :3, :3] @ P + pose[:, :3, 3:]
    u = fx.reshape(B, 1) * X[:, 0] / X[:, 2] + cx.reshape(B, 1)
    v = fy.reshape(B, 1) * X[:, 1] / X[:, 2] + cy.reshape(B, 1)
    grid = torch.stack([(2 * u + 1) / W - 1, (2 * v + 1) / H - 1], dim=-1).reshape(B, H, W, 2)
    out = F.grid_sample(src, grid, mode="bilinear", padding_mode=padding, align_corners=False)
    mask = ((X[:, 2] > 1e-3) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)).to(src.dtype)
    return out, mask.reshape(B, 1, H, W)


def ssim_map(x, y):
    """Monodepth2's SSIM module: (1 - SSIM)/2 clamped to [0, 1], per channel."""
    pad = torch.nn.ReflectionPad2d(1)
    pool = torch.nn.AvgPool2d(3, 1)
    x, y = pad(x), pad(y)
    mu_x, mu_y = pool(x), pool(y)
    sigma_x = pool(x ** 2) - mu_x ** 2
    sigma_y = pool(y ** 2) - mu_y ** 2
    sigma_xy = pool(x * y) - mu_x * mu_y
    C1, C2 = 0.01 ** 2, 0.03 ** 2
    n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    d = (mu_x ** 2 + mu_y ** 2 + C1) * (sigma_x + sigma_y + C2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def reprojection_loss(pred, target):
    l1 = (target - pred).abs().mean(1, True)
    return 0.85 * ssim_map(pred, target).mean(1, True) + 0.15 * l1


def smooth_loss(disp, img):
    mean_disp = disp.mean(2, True).mean(3, True)
    disp = disp / (mean_disp + 1e-7)
    gdx = (disp[:, :, :, :-1] - disp[:, :, :, 1:]).abs()
    gdy = (disp[:, :, :-1, :] - disp[:, :, 1:, :]).abs()
    gix = (img[:, :, :, :-1] - img[:, :, :, 1:]).abs().mean(1, keepdim=True)
    giy = (img[:, :, :-1, :] - img[:, :, 1:, :]).abs().mean(1, keepdim=True)
    return (gdx * torch.exp(-gix)).mean() + (gdy * torch.exp(-giy)).mean()


def main():
    out_dir = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "tests", "data")
    torch.manual_seed(1234)
    dt = torch.float64
    B, C, H, W = 2, 3, 13, 17

    # Warping: smooth-ish random texture, depth in [1.5, 3], small motions, per-image K.
    src = torch.rand(B, C, H, W, dtype=dt).requires_grad_()
    depth = (1.5 + 1.5 * torch.rand(B, 1, H, W, dtype=dt)).requires_grad_()
    xi = torch.tensor([[0.08, -0.05, 0.1, 0.02, -0.03, 0.04], [-0.1, 0.06, -0.05, -0.04, 0.02, 0.03]], dtype=dt)
    pose = se3_exp(xi).requires_grad_()
    K = torch.tensor([[[15.0, 0, 8.2], [0, 14.0, 6.1], [0, 0, 1]], [[16.0, 0, 7.2], [0, 14.0, 6.6], [0, 0, 1]]], dtype=dt)
    g = torch.randn(B, C, H, W, dtype=dt)
    tensors = {"src": src, "depth": depth, "pose": pose, "K": K, "grad_out": g}
    for padding in ("border", "zeros"):
        out, mask = warp(src, depth, pose, K, padding)
        gs, gd, gp = torch.autograd.grad((out * g).sum(), [src, depth, pose])
        tensors.update({f"warped_{padding}": out, f"grad_src_{padding}": gs, f"grad_depth_{padding}": gd,
                        f"grad_pose_{padding}": gp, "mask": mask})
    write_safetensors(os.path.join(out_dir, "vs_warp.safetensors"), tensors,
                      {"what": "F.grid_sample inverse warp, align_corners=False", "z_min": 1e-3})

    # SSIM / reprojection loss.
    Hs, Ws = 11, 14
    target = torch.rand(B, C, Hs, Ws, dtype=dt)
    pred = (0.7 * target + 0.3 * torch.rand(B, C, Hs, Ws, dtype=dt)).requires_grad_()
    m = reprojection_loss(pred, target)
    gm = torch.randn(B, 1, Hs, Ws, dtype=dt)
    (gpred,) = torch.autograd.grad((m * gm).sum(), [pred])
    write_safetensors(os.path.join(out_dir, "vs_ssim.safetensors"),
                      {"pred": pred, "target": target, "map": m, "grad_map": gm, "grad_pred": gpred},
                      {"what": "Monodepth2 compute_reprojection_loss", "alpha": 0.85})

    # Smoothness.
    disp = (0.1 + torch.rand(B, 1, Hs, Ws, dtype=dt)).requires_grad_()
    img = torch.rand(B, C, Hs, Ws, dtype=dt)
    L = smooth_loss(disp, img)
    (gdisp,) = torch.autograd.grad(L, [disp])
    write_safetensors(os.path.join(out_dir, "vs_smooth.safetensors"),
                      {"disp": disp, "img": img, "loss": L.reshape(1), "grad_disp": gdisp},
                      {"what": "Monodepth2 get_smooth_loss, weight 1"})

    # Bilinear upsampling of a coarse depth, as Monodepth2 does before warping.
    coarse = torch.rand(B, 1, 4, 5, dtype=dt).requires_grad_()
    fine = F.interpolate(coarse, [H, W], mode="bilinear", align_corners=False)
    gf = torch.randn(B, 1, H, W, dtype=dt)
    (gc,) = torch.autograd.grad((fine * gf).sum(), [coarse])
    write_safetensors(os.path.join(out_dir, "vs_upsample.safetensors"),
                      {"coarse": coarse, "fine": fine, "grad_fine": gf, "grad_coarse": gc},
                      {"what": "F.interpolate bilinear, align_corners=False"})


if __name__ == "__main__":
    main()
