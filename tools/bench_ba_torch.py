#!/usr/bin/env python3
"""The BA layer of docs/ba-layer.md in PyTorch with autograd, as a peer benchmark for
tools/bench_ba.cpp: one level, fixed LM steps, forward and backward, on the same CPU cores.

    /usr/bin/python3 tools/bench_ba_torch.py [--size 48x160] [--channels 64] [--batch 4]
                                             [--sources 2] [--iterations 6] [--threads 2]
Same math as the Vulkan layer (residuals, Jacobians through central-difference gradient maps,
normal equations, Schur complement, Cholesky, tau-tanh step bound, SE(3) update, damping MLP);
bilinear sampling by grid_sample (align_corners=True on pixel coordinates)."""
import argparse
import time

import torch
import torch.nn.functional as Fn


def hat(w):
    z = torch.zeros_like(w[..., 0])
    return torch.stack([z, -w[..., 2], w[..., 1], w[..., 2], z, -w[..., 0], -w[..., 1], w[..., 0], z], -1).reshape(
        w.shape[:-1] + (3, 3))


def se3_exp(xi):
    v, w = xi[..., :3], xi[..., 3:]
    s = (w * w).sum(-1, keepdim=True).unsqueeze(-1) + 1e-12
    th = s.sqrt()
    A, B, C = th.sin() / th, (1 - th.cos()) / s, (th - th.sin()) / (s * th)
    W = hat(w)
    W2 = W @ W
    I = torch.eye(3, dtype=xi.dtype).expand(W.shape)
    R = I + A * W + B * W2
    t = ((I + B * W + C * W2) @ v.unsqueeze(-1)).squeeze(-1)
    return R, t


def ba_level(ft, fs, d, R, t, K, mlp, iters, eps=1e-4, tau=0.5, lmin=0.01, zmin=1e-3):
    Bn, S, C, H, W = fs.shape
    N = H * W
    gx = 0.5 * (Fn.pad(fs.reshape(Bn * S, C, H, W), (0, 1, 0, 0), mode="replicate")[..., 1:] -
                Fn.pad(fs.reshape(Bn * S, C, H, W), (1, 0, 0, 0), mode="replicate")[..., :-1])
    gy = 0.5 * (Fn.pad(fs.reshape(Bn * S, C, H, W), (0, 0, 0, 1), mode="replicate")[..., 1:, :] -
                Fn.pad(fs.reshape(Bn * S, C, H, W), (0, 0, 1, 0), mode="replicate")[..., :-1, :])
    maps = torch.cat([fs.reshape(Bn * S, C, H, W), gx, gy], 1)  # [BS, 3C, H, W]
    fx, fy, cx, cy = K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2]
    ii, jj = torch.meshgrid(torch.arange(H, dtype=ft.dtype), torch.arange(W, dtype=ft.dtype), indexing="ij")
    q = torch.stack([(jj.reshape(-1)[None] - cx[:, None]) / fx[:, None],
                     (ii.reshape(-1)[None] - cy[:, None]) / fy[:, None], torch.ones(Bn, N, dtype=ft.dtype)], -1)
    d = d.reshape(Bn, N)
    d0 = d
    ftf = ft.reshape(Bn, C, N)
    for _ in range(iters):
        a = torch.einsum("bsij,bnj->bsni", R, q)  # [B,S,N,3]
        X = d[:, None, :, None] * a + t[:, :, None, :]
        Z = X[..., 2]
        front = Z > zmin
        Zs = torch.where(front, Z, torch.ones_like(Z))
        u = fx[:, None, None] * X[..., 0] / Zs + cx[:, None, None]
        v = fy[:, None, None] * X[..., 1] / Zs + cy[:, None, None]
        valid = (front & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)).to(ft.dtype)
        grid = torch.stack([2 * u / (W - 1) - 1, 2 * v / (H - 1) - 1], -1).reshape(Bn * S, 1, N, 2)
        smp = Fn.grid_sample(maps, grid, mode="bilinear", align_corners=True).reshape(Bn, S, 3, C, N)
        r = (smp[:, :, 0] - ftf[:, None]) * valid[:, :, None]  # [B,S,C,N]
        P0 = torch.stack([fx[:, None, None] / Zs, torch.zeros_like(Zs), -fx[:, None, None] * X[..., 0] / Zs ** 2], -1)
        P1 = torch.stack([torch.zeros_like(Zs), fy[:, None, None] / Zs, -fy[:, None, None] * X[..., 1] / Zs ** 2], -1)
        Jt = (smp[:, :, 1, :, :, None] * P0[:, :, None] + smp[:, :, 2, :, :, None] * P1[:, :, None]) * valid[:, :, None, :, None]
        Jr = torch.cross(X[:, :, None].expand_as(Jt), Jt, dim=-1)
        J = torch.cat([Jt, Jr], -1)  # [B,S,C,N,6]
        Jd = (Jt * a[:, :, None]).sum(-1)  # [B,S,C,N]
        Hs = torch.einsum("bscni,bscnj->bsij", J, J)
        g = torch.einsum("bscni,bscn->bsi", J, r).reshape(Bn, 6 * S)
        h = (Jd * Jd).sum((1, 2))
        e = (Jd * r).sum((1, 2))
        w = torch.einsum("bscni,bscn->bnsi", J, Jd).reshape(Bn, N, 6 * S)
        cnt = valid.sum((1, 2)).clamp(min=1)
        m = r.abs().sum((1, 3)) / cnt[:, None]
        z = Fn.relu(Fn.linear(Fn.relu(Fn.linear(Fn.relu(Fn.linear(m, mlp[0], mlp[1])), mlp[2], mlp[3])), mlp[4], mlp[5]))
        lam = z[:, 0] + lmin
        Hd = Hs + lam[:, None, None, None] * torch.diag_embed(torch.diagonal(Hs, dim1=-2, dim2=-1)) + \
            eps * torch.eye(6, dtype=ft.dtype)
        ht = (1 + lam[:, None]) * h + eps
        M = torch.block_diag(*[Hd[b, s] for b in range(Bn) for s in range(S)]).reshape(Bn, S * 6, Bn, S * 6)
        M = torch.stack([M[b, :, b] for b in range(Bn)]) - torch.einsum("bni,bnj->bij", w / ht[..., None], w)
        bvec = g - torch.einsum("bni,bn->bi", w, e / ht)
        L = torch.linalg.cholesky(M)
        dxi = -torch.cholesky_solve(bvec[..., None], L)[..., 0]
        dd = -(e + (w * dxi[:, None]).sum(-1)) / ht
        sc = tau * d
        dd = sc * torch.tanh(dd / sc)
        d = d + dd
        Re, te = se3_exp(dxi.reshape(Bn, S, 6))
        R, t = Re @ R, (Re @ t[..., None])[..., 0] + te
    return d, R, t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="48x160")
    ap.add_argument("--channels", type=int, default=64)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--sources", type=int, default=2)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    H, W = (int(x) for x in a.size.split("x"))
    B, S, C = a.batch, a.sources, a.channels
    torch.manual_seed(0)
    yy, xx = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
    base = torch.stack([torch.sin(0.37 * xx + 0.11 * yy + k) + 0.5 * torch.sin(0.05 * xx - 0.29 * yy + 2 * k)
                        for k in range(C)])
    ft = base[None].repeat(B, 1, 1, 1).requires_grad_()
    fs = (base[None, None].repeat(B, S, 1, 1, 1) + 0.05 * torch.randn(B, S, C, H, W)).requires_grad_()
    d = torch.full((B, 1, H, W), 2.5).requires_grad_()
    R = torch.eye(3).repeat(B, S, 1, 1).requires_grad_()
    t = torch.tensor([[0.05, 0.01, 0.1], [-0.05, 0.01, 0.1]])[:S].repeat(B, 1, 1).requires_grad_()
    K = torch.tensor([[0.58 * W, 0, 0.5 * W], [0, 1.92 * H, 0.5 * H], [0, 0, 1]]).repeat(B, 1, 1)
    mlp = [(torch.rand(128, C) * 2 - 1) / C ** 0.5, torch.full((128,), 0.1), (torch.rand(128, 128) * 2 - 1) / 128 ** 0.5,
           torch.full((128,), 0.1), torch.rand(1, 128) * 0.002, torch.full((1,), 0.1)]
    mlp = [p.requires_grad_() for p in mlp]
    best_f = best_b = 1e30
    for rep in range(a.repeat + 1):
        t0 = time.perf_counter()
        do, Ro, to = ba_level(ft, fs, d, R, t, K, mlp, a.iterations)
        loss = do.sum() * 1e-3 + (Ro.sum() + to.sum()) * 1e-2
        t1 = time.perf_counter()
        loss.backward()
        t2 = time.perf_counter()
        if rep > 0:
            best_f, best_b = min(best_f, t1 - t0), min(best_b, t2 - t1)
    print(f"PyTorch BA level B={B} S={S} C={C} {H}x{W}, {a.iterations} steps, {a.threads} threads: "
          f"forward {best_f * 1e3:.1f} ms, backward {best_b * 1e3:.1f} ms, fwd+bwd {(best_f + best_b) * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
