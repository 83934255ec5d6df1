#!/usr/bin/env python3
"""vkdba's training with the BA layer off, in PyTorch: the same networks, losses, initial weights,
batches and optimizer, so its loss curve can be laid over vkdba's step by step.

usage: peer_train_torch.py DUMP [--run RUN] [--steps N] [--threads 2] [--double] [--json OUT]
                           [--save-run DIR] [--explain]

DUMP is the folder `vkdba train --ba off --dump-batches DUMP ...` wrote: start.safetensors (the
checkpoint the run started from: weights, batch-norm statistics, Adam moments, step, learning
rate, and the model's configuration as metadata) and batch_NNNNNN.safetensors per step (the
loader's images, augmented images and K). The peer trains on those, step by step, and with
--run prints beside each step vkdba's own figures from RUN/log.jsonl (every loss term, the
gradient norm) and their relative differences; at the end it compares its weights with the
run's final checkpoint when that is the step it reached. --save-run writes the peer's weights
as a run folder that vkdba evaluates like its own.

What it mirrors, each from its vkdba source:
- networks (host/model/networks.cpp): ResNet-18-style encoders (7x7/2 stem, BN, ReLU, 3x3/2 max
  pool, two basic blocks per stage), Monodepth2's depth decoder (reflection-padded 3x3 convs,
  ELU, nearest upsampling to the skip's size, sigmoid heads at 4 scales, optional decoder batch
  norm and residual heads), the pose encoder on 6-channel pairs and the pose decoder;
- the inputs (model::make_step_inputs): the target is a snippet's middle frame, the networks see
  (x - mean) / std of the augmented frames, the loss the unaugmented ones; pose pairs in time
  order (earlier frame first), and the poses of sources before the target inverted;
- poses (se3 pose_vec): t = 0.01 v, R = Rx Ry Rz of 0.01 w;
- depth (model.cpp): each scale's disparity upsampled bilinearly to the input size, depth =
  1 / (1/max + (1/min - 1/max) disp), divided by its per-image mean + 1e-7;
- the photometric term (kernels/warp_ref.cpp, photometric_ref.cpp, shaders/photometric_combine.comp):
  inverse warping with border clamping (no gradient where clamped), zero where Z <= 1e-3, the
  validity mask (a source whose warp leaves the image does not compete for that pixel), L1 +
  SSIM at alpha 0.85 with 3x3 reflection-padded windows, with auto-masking the identity maps of
  the unwarped sources plus vkdba's hashed noise of 1e-5 (the same numbers), the per-pixel
  minimum, the mean over the pixels with a candidate (all of them with auto-masking), weight
  1/scales;
- the smoothness term (smoothness_ref.cpp): on the disparity divided by its mean + 1e-7 (the
  graph's mean_norm node), which the op divides by its mean + 1e-7 again, edge-aware first
  differences against the target area-downsampled to the scale, weight w / 2^s / scales;
- the step (host/train/trainer.cpp): the sum of the terms, its gradient's global norm, Adam
  (betas 0.9, 0.999, eps 1e-8) at each batch's learning rate; batch norm in training mode with
  momentum 0.1 and the unbiased running variance.

Needs Debian's python3-torch; run with /usr/bin/python3.
"""
import argparse
import glob
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import vkdba_weights as vw  # noqa: E402

import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402


# ---- the configuration, from the checkpoint's metadata ----

def config_of(meta, source, pose_lr_scale=1.0):
    """The model config the peer needs from a checkpoint's model.* metadata; what it does not
    mirror is refused naming the key."""
    cfg = vw.parse_config(meta, source)

    def get(k):
        if k not in meta:
            raise vw.WeightError("%s lacks the metadata key '%s'" % (source, k))
        return meta[k]

    if cfg["ba"] != "off":
        raise vw.WeightError("%s: model.ba = %s; the peer mirrors the model with the BA layer off (--ba off)"
                             % (source, get("model.ba")))
    scales = get("model.scales").split(";")
    if scales[1:]:
        raise vw.WeightError("%s: model.scales = %s; the peer computes the loss at the input size only"
                             % (source, get("model.scales")))
    phot = get("model.photometric").split(";")
    if phot[0] != "min":
        raise vw.WeightError("%s: model.photometric = %s; the peer mirrors the per-pixel minimum"
                             % (source, get("model.photometric")))
    if get("model.smoothness_order") != "1":
        raise vw.WeightError("%s: model.smoothness_order = %s; the peer mirrors first differences"
                             % (source, get("model.smoothness_order")))
    cfg.update({
        "batch": int(get("model.batch")), "sources": int(get("model.sources")), "scales": int(scales[0]),
        "alpha": float(phot[-1].split("=")[1]), "automask": "automask" in phot, "smoothness_weight": float(get("model.smoothness_weight")),
        "translation_scale": float(get("model.translation_scale")), "depth_norm": get("model.depth_norm"),
        "pose_lr_scale": pose_lr_scale,
    })
    return cfg


# ---- the networks (tools/vkdba_weights.py's, with vkdba's parameter names) ----

class Model(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        m = vw.torch_modules()
        stem, stages = cfg["encoder"]
        pstem, pstages = cfg["pose_encoder"]
        self.encoder = m["Encoder"](3, stem, stages)
        self.depth = m["DepthDecoder"]((stem,) + tuple(stages), cfg["decoder"], cfg["decoder_bn"], cfg["residual_heads"])
        self.pose_encoder = m["Encoder"](6, pstem, pstages)
        self.pose = m["PoseDecoder"](pstages[-1], cfg["pose_channels"])
        self.sizes = vw.map_sizes(cfg["height"], cfg["width"])


def load_weights(model, tensors, source, dtype):
    """The checkpoint's weights into the model, every tensor accounted for both ways."""
    want = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    have = vw.weights_of(tensors, source)
    vw.check_tensors(have, {k: tuple(v.shape) for k, v in want.items()}, source)
    sd = {k: torch.from_numpy(np.asarray(have[k], np.float32)).to(dtype) for k in want}
    model.load_state_dict(sd, strict=False)


# ---- the step's pieces (vkdba's kernels and graph nodes) ----

def pose_vec(v):
    """[N, 6] (t, w) -> [N, 4, 4]: t = 0.01 v[:3], R = Rx Ry Rz of 0.01 v[3:]."""
    t, a = 0.01 * v[:, :3], 0.01 * v[:, 3:]
    c, s = torch.cos(a), torch.sin(a)
    one, zero = torch.ones_like(c[:, 0]), torch.zeros_like(c[:, 0])
    Rx = torch.stack([one, zero, zero, zero, c[:, 0], -s[:, 0], zero, s[:, 0], c[:, 0]], 1).view(-1, 3, 3)
    Ry = torch.stack([c[:, 1], zero, s[:, 1], zero, one, zero, -s[:, 1], zero, c[:, 1]], 1).view(-1, 3, 3)
    Rz = torch.stack([c[:, 2], -s[:, 2], zero, s[:, 2], c[:, 2], zero, zero, zero, one], 1).view(-1, 3, 3)
    R = Rx @ Ry @ Rz
    bottom = torch.tensor([0, 0, 0, 1], dtype=v.dtype).expand(v.shape[0], 1, 4)
    return torch.cat([torch.cat([R, t.unsqueeze(2)], 2), bottom], 1)


def se3_inverse(T):
    R, t = T[..., :3, :3], T[..., :3, 3:]
    Ri = R.transpose(-1, -2)
    bottom = torch.zeros_like(T[..., 3:, :])
    bottom[..., 3] = 1
    return torch.cat([torch.cat([Ri, -Ri @ t], -1), bottom], -2)


def warp(src, depth, T, K, z_min=1e-3):
    """kernels/warp_ref.cpp: src [B,C,H,W] sampled at the projection of each target pixel's
    point; -> (warped, valid mask [B,H,W])."""
    B, C, H, W = src.shape
    dt = src.dtype
    ys, xs = torch.meshgrid(torch.arange(H, dtype=dt), torch.arange(W, dtype=dt), indexing="ij")
    fx, fy = K[:, 0, 0].view(B, 1, 1), K[:, 1, 1].view(B, 1, 1)
    cx, cy = K[:, 0, 2].view(B, 1, 1), K[:, 1, 2].view(B, 1, 1)
    d = depth[:, 0]
    q = [(xs - cx) / fx, (ys - cy) / fy]
    P = [d * q[0], d * q[1], d]
    R, t = T[:, :3, :3], T[:, :3, 3]
    X = [R[:, r, 0].view(B, 1, 1) * P[0] + R[:, r, 1].view(B, 1, 1) * P[1] + R[:, r, 2].view(B, 1, 1) * P[2]
         + t[:, r].view(B, 1, 1) for r in range(3)]
    zok = X[2] > z_min
    iz = 1 / torch.where(zok, X[2], torch.ones_like(X[2]))
    zero = torch.zeros_like(d)
    u = torch.where(zok, fx * X[0] * iz + cx, zero)
    v = torch.where(zok, fy * X[1] * iz + cy, zero)
    valid = zok & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
    uc, vc = u.clamp(0, W - 1), v.clamp(0, H - 1)
    x0 = torch.floor(uc.detach()).clamp(max=W - 2)
    y0 = torch.floor(vc.detach()).clamp(max=H - 2)
    ax, ay = (uc - x0).unsqueeze(1), (vc - y0).unsqueeze(1)
    x0, y0 = x0.long(), y0.long()
    flat = src.reshape(B, C, H * W)

    def at(yy, xx):
        idx = (yy * W + xx).view(B, 1, H * W).expand(B, C, H * W)
        return torch.gather(flat, 2, idx).view(B, C, H, W)

    i00, i01, i10, i11 = at(y0, x0), at(y0, x0 + 1), at(y0 + 1, x0), at(y0 + 1, x0 + 1)
    out = (1 - ay) * ((1 - ax) * i00 + ax * i01) + ay * ((1 - ax) * i10 + ax * i11)
    return torch.where(zok.unsqueeze(1), out, torch.zeros_like(out)), valid


def photometric_map(pred, target, alpha):
    """L1 + SSIM per pixel, averaged over channels: [B,C,H,W] -> [B,H,W]."""
    x, y = F.pad(pred, (1, 1, 1, 1), mode="reflect"), F.pad(target, (1, 1, 1, 1), mode="reflect")
    mx, my = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sx = F.avg_pool2d(x * x, 3, 1) - mx * mx
    sy = F.avg_pool2d(y * y, 3, 1) - my * my
    sxy = F.avg_pool2d(x * y, 3, 1) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    n = (2 * mx * my + c1) * (2 * sxy + c2)
    d = (mx * mx + my * my + c1) * (sx + sy + c2)
    ssim = torch.clamp((1 - n / d) / 2, 0, 1)
    return (alpha * ssim + (1 - alpha) * (pred - target).abs()).mean(1)


def identity_noise(B, H, W, S, noise=1e-5, seed=0):
    """shaders/photometric_combine.comp's noise on the identity maps: noise * hash01((i * S + s) ^ seed)
    for pixel i of the B*H*W and source s, in float32 as the shader computes it. -> [S, B, H, W]."""
    M = np.uint64(0xFFFFFFFF)
    i = np.arange(B * H * W, dtype=np.uint64)
    out = []
    for s in range(S):
        v = ((i * np.uint64(S) + np.uint64(s)) & M) ^ np.uint64(seed)
        state = (v * np.uint64(747796405) + np.uint64(2891336453)) & M
        word = (((state >> ((state >> np.uint64(28)) + np.uint64(4))) ^ state) * np.uint64(277803737)) & M
        h = ((word >> np.uint64(22)) ^ word).astype(np.float32) * np.float32(1.0 / 4294967296.0)
        out.append((np.float32(noise) * h).reshape(B, H, W))
    return torch.from_numpy(np.stack(out))


def smoothness(disp, img):
    """Edge-aware first differences of disp / (mean + 1e-7), Monodepth2's get_smooth_loss."""
    d = disp / (disp.mean((2, 3), True) + 1e-7)
    gx = (d[:, :, :, :-1] - d[:, :, :, 1:]).abs() * torch.exp(-(img[:, :, :, :-1] - img[:, :, :, 1:]).abs().mean(1, True))
    gy = (d[:, :, :-1] - d[:, :, 1:]).abs() * torch.exp(-(img[:, :, :-1] - img[:, :, 1:]).abs().mean(1, True))
    return gx.mean() + gy.mean()


def step_inputs(images, images_aug, K, cfg, dtype):
    """The loader's batch [B, F, 3, H, W] -> what the graph reads (model::make_step_inputs)."""
    B, Fr = images.shape[:2]
    mid = Fr // 2
    order = [mid] + [f for f in range(Fr) if f != mid]
    mean, std = vw.IMAGE_NORM[cfg["input_norm"]]
    mean = torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1)
    std = torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1)

    def norm(x):  # in float32, as the host does it, before any cast
        return ((x - mean) / std).to(dtype)

    pairs = []
    for b in range(B):
        for s in range(cfg["sources"]):
            f = order[s + 1]
            first, second = (f, mid) if f < mid else (mid, f)
            pairs.append(torch.cat([norm(images_aug[b:b + 1, first]), norm(images_aug[b:b + 1, second])], 1))
    return {"frames": norm(images_aug[:, mid]), "pairs": torch.cat(pairs, 0), "target": images[:, mid].to(dtype),
            "sources": [images[:, f].to(dtype) for f in order[1:]], "K": K.to(dtype),
            "earlier": sum(1 for f in order[1:] if f < mid)}


def loss_terms(model, inp, cfg, noise, winners=None, candidates=None):
    """The forward of the training graph: {term name: scalar tensor}, "loss" their sum.
    Diagnostics: winners, a list, gets each scale's per-pixel choice (which candidate of the
    minimum won) appended, or, where it already holds that scale's, has it imposed; candidates,
    a list, gets each scale's candidates [2S, B, H, W] (identities, then reprojections)."""
    tgt, srcs, K = inp["target"], inp["sources"], inp["K"]
    B, _, H, W = tgt.shape
    S = len(srcs)
    disps = model.depth(model.encoder(inp["frames"]), model.sizes)
    v = model.pose(model.pose_encoder(inp["pairs"])[4])
    gain = cfg["translation_scale"] / 0.01
    if gain != 1:
        v = torch.cat([v[:, :3] * gain, v[:, 3:]], 1)
    T = pose_vec(v).view(B, S, 4, 4)
    e = inp["earlier"]
    if e > 0:  # pairs in time order: the poses of earlier sources map them to the target
        T = torch.cat([se3_inverse(T[:, :e]), T[:, e:]], 1)
    if cfg["automask"]:
        identity = torch.stack([photometric_map(s, tgt, cfg["alpha"]) for s in srcs]) + noise.to(tgt.dtype)
    terms = {}
    n = cfg["scales"]
    for s in range(n):
        d = disps[s] if s == 0 else F.interpolate(disps[s], (H, W), mode="bilinear", align_corners=False)
        depth = vw.disp_to_depth(d, cfg)
        if cfg["depth_norm"] == "depth":
            depth = depth / (depth.mean((1, 2, 3), True) + 1e-7)
        elif cfg["depth_norm"] == "disp":
            disp = 1 / depth
            depth = 1 / (disp / (disp.mean((1, 2, 3), True) + 1e-7))
        reproj = []
        for j, src in enumerate(srcs):
            w, valid = warp(src, depth, T[:, j], K)
            m = photometric_map(w, tgt, cfg["alpha"])
            reproj.append(torch.where(valid, m, torch.full_like(m, math.inf)))
        cand = torch.cat([identity, torch.stack(reproj)], 0) if cfg["automask"] else torch.stack(reproj)
        if candidates is not None:
            candidates.append(cand)
        if winners is not None and len(winners) > s:
            best = torch.gather(cand, 0, winners[s].unsqueeze(0))[0]
        else:
            best, choice = cand.min(0)
            if winners is not None:
                winners.append(choice)
        if cfg["automask"]:
            terms["photometric_%d" % s] = best.mean() / n
        else:  # a pixel that no source's warp reaches drops out of the mean
            seen = torch.isfinite(best)
            terms["photometric_%d" % s] = torch.where(seen, best, 0).sum() / seen.sum().clamp(min=1) / n
        img = tgt if s == 0 else F.interpolate(tgt, disps[s].shape[2:], mode="area")
        dn = disps[s] / (disps[s].mean((1, 2, 3), True) + 1e-7)  # the graph's mean_norm node
        terms["smoothness_%d" % s] = cfg["smoothness_weight"] / 2 ** s / n * smoothness(dn, img)
    terms["loss"] = sum(terms.values())  # in the graph's order: each scale's photometric, then smoothness
    terms["pose_t"] = T[..., :3, 3].norm(dim=-1).mean()
    return terms


# ---- training ----

def read_dump(folder):
    start = os.path.join(folder, "start.safetensors")
    if not os.path.exists(start):
        raise vw.WeightError("%s has no start.safetensors: write it with vkdba train --dump-batches %s" % (folder, folder))
    batches = sorted(glob.glob(os.path.join(folder, "batch_*.safetensors")))
    if not batches:
        raise vw.WeightError("%s has no batch_*.safetensors" % folder)
    return start, batches


def make_optimizer(model, tensors, meta, cfg, dtype):
    pose = [p for n, p in model.named_parameters() if n.startswith("pose")]
    rest = [p for n, p in model.named_parameters() if not n.startswith("pose")]
    lr = float(meta["state.lr"])
    opt = torch.optim.Adam([{"params": rest, "lr": lr, "scale": 1.0},
                            {"params": pose, "lr": lr * cfg["pose_lr_scale"], "scale": cfg["pose_lr_scale"]}],
                           lr=lr, betas=(0.9, 0.999), eps=1e-8)
    step = int(meta["state.step"])
    if step > 0:  # a resumed run: its Adam moments and step count
        for n, p in model.named_parameters():
            opt.state[p] = {"step": torch.tensor(float(step)),
                            "exp_avg": torch.from_numpy(tensors["optimizer.exp_avg." + n]).to(dtype),
                            "exp_avg_sq": torch.from_numpy(tensors["optimizer.exp_avg_sq." + n]).to(dtype)}
    return opt


def train(folder, steps=0, dtype=torch.float32, pose_lr_scale=1.0, on_step=None, overrides=None):
    """Trains the peer on the dump's batches; -> (per-step dicts of loss terms and grad_norm,
    the model). overrides: config entries to change (a test's deliberately different peer).
    The optimizer and the start's metadata are left on the model (model.optimizer,
    model.start_meta) for save_run."""
    start, batches = read_dump(folder)
    tensors, meta = vw.read_safetensors(start)
    cfg = config_of(meta, start, pose_lr_scale)
    cfg.update(overrides or {})
    model = Model(cfg).to(dtype)
    load_weights(model, tensors, start, dtype)
    model.train()
    opt = make_optimizer(model, tensors, meta, cfg, dtype)
    if steps > 0:
        batches = batches[:steps]
    noise = None
    out = []
    for path in batches:
        bt, bm = vw.read_safetensors(path)
        images, aug, K = (torch.from_numpy(bt[k]) for k in ("images", "images_aug", "K"))
        if images.shape[0] != cfg["batch"] or images.shape[3:] != (cfg["height"], cfg["width"]):
            raise vw.WeightError("%s: images %s do not fit the model (batch %d at %dx%d)" % (
                path, list(images.shape), cfg["batch"], cfg["height"], cfg["width"]))
        inp = step_inputs(images, aug, K, cfg, dtype)
        if noise is None:
            B, _, H, W = inp["target"].shape
            noise = identity_noise(B, H, W, len(inp["sources"]))
        t0 = time.perf_counter()
        terms = loss_terms(model, inp, cfg, noise)
        opt.zero_grad(set_to_none=False)
        terms["loss"].backward()
        gn = torch.sqrt(sum((p.grad.double() ** 2).sum() for p in model.parameters()))
        gcmp = compare_gradients(model, bt, path)
        lr = float(bm["lr"])
        for g in opt.param_groups:
            g["lr"] = lr * g["scale"]
        opt.step()
        rec = {k: float(v.detach()) for k, v in terms.items()}
        rec.update(step=int(bm["step"]), epoch=int(bm["epoch"]), samples_in_epoch=int(bm["samples_in_epoch"]) + int(bt["images"].shape[0]),
                   grad_norm=float(gn), lr=lr, step_ms=1000 * (time.perf_counter() - t0))
        if gcmp:
            rec["gradient_vs_vkdba"] = gcmp
        out.append(rec)
        if on_step:
            on_step(rec)
    model.optimizer, model.start_meta = opt, meta
    return out, model


def compare_gradients(model, bt, source):
    """The peer's gradient against vkdba's of the same step (a run's first batch holds it as
    grad.<name>): None without it, else the relative difference of the whole gradient,
    ||g_peer - g_vkdba|| / ||g_vkdba||, and the tensors' worst, by the same measure."""
    if not any(k.startswith("grad.") for k in bt):
        return None
    num = den = 0.0
    per = {}
    for n, p in model.named_parameters():
        if "grad." + n not in bt:
            raise vw.WeightError("%s has no gradient of '%s'" % (source, n))
        g = bt["grad." + n].astype(np.float64)
        d = float(((p.grad.double().numpy() - g) ** 2).sum())
        num, den = num + d, den + float((g ** 2).sum())
        per[n] = math.sqrt(d / max(float((g ** 2).sum()), 1e-60))
    worst = max(per, key=per.get)
    return {"rel_diff": math.sqrt(num / den), "worst_tensor": worst, "worst_rel_diff": per[worst], "per_tensor": per}


def explain_first_step(folder, margin=3e-5):
    """Why the first step's gradient agrees only to ~1e-4..1e-3 while its loss agrees to ~1e-6:
    the per-pixel minimum's gradient is discontinuous, and rounding flips its choice at pixels
    whose candidates nearly tie. Computes the first step's gradient in float32 and float64,
    counts the flipped choices, then recomputes the float64 gradient with float32's choices
    imposed. -> dict of the figures."""
    start, batches = read_dump(folder)
    tensors, meta = vw.read_safetensors(start)
    cfg = config_of(meta, start)
    bt, _ = vw.read_safetensors(batches[0])

    def gradient(dtype, winners):
        model = Model(cfg).to(dtype)
        load_weights(model, tensors, start, dtype)
        model.train()
        inp = step_inputs(*(torch.from_numpy(bt[k]) for k in ("images", "images_aug", "K")), cfg, dtype)
        B, _, H, W = inp["target"].shape
        loss_terms(model, inp, cfg, identity_noise(B, H, W, len(inp["sources"])), winners)["loss"].backward()
        return torch.cat([p.grad.double().flatten() for p in model.parameters()])

    w32, w64 = [], []
    g32, g64 = gradient(torch.float32, w32), gradient(torch.float64, w64)
    g64_forced = gradient(torch.float64, list(w32))
    d = lambda a, b: float((a - b).norm() / b.norm())  # noqa: E731
    out = {"flips": [int((a != b).sum()) for a, b in zip(w32, w64)], "pixels": int(w32[0].numel()),
           "float32_vs_float64": d(g32, g64), "float32_vs_float64_same_choice": d(g32, g64_forced)}
    if any(k.startswith("grad.") for k in bt):
        out.update(explain_vkdba_gradient(cfg, tensors, start, bt, margin))
    return out


def explain_vkdba_gradient(cfg, tensors, start, bt, margin=3e-5):
    """vkdba's first-step gradient against the float64 peer's, and how much of the difference
    flipped choices at near-tied pixels account for: the gradient change of each possible flip
    (best and second-best candidates within `margin` of each other) is computed, and the flips
    that reduce ||g_vkdba - g_peer - flips|| are taken greedily."""
    model = Model(cfg).to(torch.float64)
    load_weights(model, tensors, start, torch.float64)
    model.train()
    inp = step_inputs(*(torch.from_numpy(bt[k]) for k in ("images", "images_aug", "K")), cfg, torch.float64)
    B, _, H, W = inp["target"].shape
    cands = []
    loss = loss_terms(model, inp, cfg, identity_noise(B, H, W, len(inp["sources"])), candidates=cands)["loss"]
    params = list(model.parameters())
    flat = lambda gs: torch.cat([(g if g is not None else torch.zeros_like(q)).flatten()  # noqa: E731
                                 for g, q in zip(gs, params)])
    g_peer = flat(torch.autograd.grad(loss, params, retain_graph=True))
    g_vk = torch.cat([torch.from_numpy(bt["grad." + n].astype(np.float64)).flatten() for n, _ in model.named_parameters()])
    scale = len(cands) * B * H * W  # each scale's mean over pixels, over the scales
    flips = []
    for c in cands:
        top, idx = c.detach().sort(0)
        for b, y, x in ((top[1] - top[0]) < margin).nonzero().tolist():
            i, j = int(idx[0, b, y, x]), int(idx[1, b, y, x])
            f = (c[j, b, y, x] - c[i, b, y, x]) / scale  # the loss's change if j won instead of i
            if f.requires_grad:
                flips.append(flat(torch.autograd.grad(f, params, retain_graph=True, allow_unused=True)))
    rest, taken = g_vk - g_peer, []
    while True:
        norms = [float((rest - f).norm()) if k not in taken else math.inf for k, f in enumerate(flips)]
        k = int(np.argmin(norms)) if flips else -1
        if k < 0 or norms[k] > 0.999 * float(rest.norm()):
            break
        taken.append(k)
        rest = rest - flips[k]
    n = float(g_vk.norm())
    return {"vkdba_vs_float64": float((g_vk - g_peer).norm()) / n, "near_ties": len(flips), "flips_taken": len(taken),
            "vkdba_vs_float64_after_flips": float(rest.norm()) / n, "margin": margin}


def vkdba_log(run):
    rows = {}
    with open(os.path.join(run, "log.jsonl")) as f:
        for line in f:
            j = json.loads(line)
            if "loss" in j:
                rows[j["step"]] = j
    return rows


def compare_weights(model, run):
    """The peer's weights against the run's final checkpoint: the largest |difference| over each
    tensor's largest |value|, and that tensor."""
    t, meta = vw.read_safetensors(os.path.join(run, "checkpoint.safetensors"))
    worst, name = 0.0, ""
    for k, v in model.state_dict().items():
        if k.endswith("num_batches_tracked"):
            continue
        ref = t[k].astype(np.float64)
        e = float(np.abs(v.double().numpy() - ref).max() / max(np.abs(ref).max(), 1e-30))
        if e > worst:
            worst, name = e, k
    return int(meta["state.step"]), worst, name


def save_run(model, opt, recs, start_meta, src_run, out):
    """The peer's state as a vkdba run folder: checkpoint.safetensors (weights, batch-norm
    statistics, Adam moments, the step reached, the start's model configuration), the source
    run's options.txt and the peer's log.jsonl, so `vkdba eval`, `infer` and `train --resume`
    read the peer's weights as a run of their own."""
    import shutil
    os.makedirs(out, exist_ok=True)
    t = {}
    for n, v in model.state_dict().items():
        if not n.endswith("num_batches_tracked"):
            t[n] = v.detach().float().numpy()
    for n, p in model.named_parameters():
        st = opt.state[p]
        t["optimizer.exp_avg." + n] = st["exp_avg"].float().numpy()
        t["optimizer.exp_avg_sq." + n] = st["exp_avg_sq"].float().numpy()
    meta = {k: v for k, v in start_meta.items() if k.startswith(("model.", "train."))}
    last = recs[-1]
    meta.update({"format": "vkdba-checkpoint-1", "state.step": str(last["step"]), "state.epoch": str(last["epoch"]),
                 "state.samples_in_epoch": str(last["samples_in_epoch"]), "state.lr": repr(last["lr"]),
                 "state.best_val": "1e+30", "state.bad_vals": "0",
                 "state.train_seconds": repr(sum(r["step_ms"] for r in recs) / 1000)})
    vw.write_safetensors(os.path.join(out, "checkpoint.safetensors"), t, meta)
    shutil.copyfile(os.path.join(src_run, "options.txt"), os.path.join(out, "options.txt"))
    with open(os.path.join(out, "log.jsonl"), "w") as f:
        for r in recs:
            f.write(json.dumps({k: v for k, v in r.items() if k != "gradient_vs_vkdba"}) + "\n")


def rel(a, b):
    return abs(a - b) / max(abs(b), 1e-30)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dump")
    ap.add_argument("--run", help="the vkdba run that wrote the dump: its log.jsonl is compared step by step")
    ap.add_argument("--steps", type=int, default=0, help="train on the first N batches (default: all)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--double", action="store_true", help="train the peer in float64 (vkdba trains in float32)")
    ap.add_argument("--pose-lr-scale", type=float, default=1.0, help="the run's --pose-lr-scale (not in checkpoints)")
    ap.add_argument("--json", help="write the per-step records (and vkdba's) to this file")
    ap.add_argument("--save-run", metavar="DIR",
                    help="write the peer's weights as a vkdba run folder (needs --run, whose options.txt it takes), "
                         "for vkdba eval / infer")
    ap.add_argument("--explain", action="store_true",
                    help="the first step's gradient in float32 and float64, with and without the same choices at the "
                         "per-pixel minimum (why gradients agree less closely than losses)")
    ap.add_argument("--explain-margin", type=float, default=3e-5,
                    help="--explain: the pixels whose two best candidates lie this close are the possible flips")
    a = ap.parse_args(argv[1:])
    torch.set_num_threads(a.threads)
    log = vkdba_log(a.run) if a.run else {}
    terms = ["loss", "grad_norm"] + ["photometric_%d" % s for s in range(4)] + ["smoothness_%d" % s for s in range(4)]

    def show(r):
        v = log.get(r["step"])
        if not v:
            print("%4d  %.7e  %-13s  %-9s  %.7e  %s" % (r["step"], r["loss"], "-", "-", r["grad_norm"], "-"))
            return
        worst = max(terms[2:], key=lambda k: rel(r[k], v[k]) if k in v else 0)
        print("%4d  %.7e  %.7e  %.2e   %.7e  %.7e  %.2e   %-13s %.1e  %6.0f" % (
            r["step"], r["loss"], v["loss"], rel(r["loss"], v["loss"]), r["grad_norm"], v["grad_norm"],
            rel(r["grad_norm"], v["grad_norm"]), worst, rel(r[worst], v[worst]), r["step_ms"]))

    if a.explain:
        e = explain_first_step(a.dump, a.explain_margin)
        print("first step, peer in float32 against float64: the per-pixel minimum's choice differs at %s of %d "
              "pixels (scales 0..3); the gradients differ by %.2e relative, and by %.2e with float32's choices "
              "imposed on float64" % (", ".join(map(str, e["flips"])), e["pixels"], e["float32_vs_float64"],
                                      e["float32_vs_float64_same_choice"]))
        if "vkdba_vs_float64" in e:
            print("vkdba's gradient against the float64 peer's: %.2e relative; %d flipped choices, of the %d pixels "
                  "whose two best candidates lie within %.0e, account for all but %.2e" % (
                      e["vkdba_vs_float64"], e["flips_taken"], e["near_ties"], e["margin"],
                      e["vkdba_vs_float64_after_flips"]))
        return 0
    print("step  peer loss      vkdba loss     rel diff   peer |g|       vkdba |g|      rel diff   worst term (rel)   peer ms")
    try:
        recs, model = train(a.dump, a.steps, torch.float64 if a.double else torch.float32, a.pose_lr_scale, show)
        g = recs[0].get("gradient_vs_vkdba")
        if g:
            print("gradient of step %d against vkdba's: ||g_peer - g_vkdba|| / ||g_vkdba|| = %.2e; worst tensor %s: %.2e"
                  % (recs[0]["step"], g["rel_diff"], g["worst_tensor"], g["worst_rel_diff"]))
        if a.save_run:
            if not a.run:
                raise vw.WeightError("--save-run needs --run, the vkdba run whose options.txt the peer's run takes")
            save_run(model, model.optimizer, recs, model.start_meta, a.run, a.save_run)
            print("wrote the peer's run into %s (vkdba eval --run %s)" % (a.save_run, a.save_run))
        if a.run and os.path.exists(os.path.join(a.run, "checkpoint.safetensors")):
            step, worst, name = compare_weights(model, a.run)
            if step == recs[-1]["step"]:
                print("weights after step %d: largest difference %.2e of the tensor's largest value (%s)" % (step, worst, name))
    except vw.WeightError as e:
        print("peer_train_torch: %s" % e, file=sys.stderr)
        return 1
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"peer": recs, "vkdba": [log[r["step"]] for r in recs if r["step"] in log]}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
