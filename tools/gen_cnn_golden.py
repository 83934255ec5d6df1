#!/usr/bin/env python3
"""Writes the PyTorch golden fixtures for the CNN kernels (tests/data/cnn_*.safetensors).

Each fixture holds inputs, outputs and gradients of a small, odd-shaped case (batch 3,
7 channels, 13x11 images); tests/test_cnn_golden.cpp compares the Vulkan kernels with them
without needing PyTorch. The loss behind every gradient is sum(y * r) for a stored random r.
Run with the system Python that has torch:  python3 tools/gen_cnn_golden.py [outdir]
"""
import json
import os
import struct
import sys

import torch
import torch.nn.functional as F


def write_safetensors(path, tensors, metadata=None):
    """A minimal safetensors writer (F32 only), so the safetensors package is not needed."""
    header, blobs, offset = {}, [], 0
    for name in sorted(tensors):
        t = tensors[name].detach().to(torch.float32).contiguous().cpu()
        data = t.numpy().tobytes()
        header[name] = {"dtype": "F32", "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    if metadata:
        header["__metadata__"] = {k: str(v) for k, v in metadata.items()}
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * ((8 - len(h) % 8) % 8)  # keep the data 8-byte aligned
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)
    print(f"wrote {path} ({os.path.getsize(path)} bytes)")


def rand(*shape):
    return torch.rand(*shape, dtype=torch.float64) * 2 - 1


def grads_of(y, inputs):
    r = rand(*y.shape)
    gs = torch.autograd.grad((y * r).sum(), inputs)
    return r, gs


def conv_case(name, N, C, H, W, K, k, stride, pad, reflect, bias):
    x = rand(N, C, H, W).requires_grad_()
    w = (rand(K, C, k, k) * 0.3).requires_grad_()
    b = rand(K).requires_grad_() if bias else None
    xin = F.pad(x, (pad,) * 4, mode="reflect") if reflect else x
    y = F.conv2d(xin, w, b, stride=stride, padding=0 if reflect else pad)
    r, gs = grads_of(y, [x, w] + ([b] if bias else []))
    t = {f"{name}.x": x, f"{name}.w": w, f"{name}.y": y, f"{name}.r": r, f"{name}.dx": gs[0], f"{name}.dw": gs[1]}
    if bias:
        t[f"{name}.b"], t[f"{name}.db"] = b, gs[2]
    meta = {f"{name}.stride": stride, f"{name}.pad": pad, f"{name}.reflect": int(reflect)}
    return t, meta


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "tests", "data")
    torch.manual_seed(20240611)
    N, C, H, W = 3, 7, 13, 11

    t, meta = {}, {}
    for case in [("zero_s1", N, C, H, W, 5, 3, 1, 1, False, True),
                 ("reflect_s1", N, C, H, W, 5, 3, 1, 1, True, True),
                 ("zero_s2", N, C, H, W, 6, 3, 2, 1, False, False),
                 ("stem_k7s2", N, 3, H, W, 4, 7, 2, 3, False, False)]:
        a, b = conv_case(*case)
        t.update(a)
        meta.update(b)
    write_safetensors(os.path.join(out, "cnn_conv2d.safetensors"), t, meta)

    # Batch norm in training mode: output, updated running statistics, gradients.
    bn = torch.nn.BatchNorm2d(C, momentum=0.1, eps=1e-5).double()
    with torch.no_grad():
        bn.weight.copy_(rand(C) * 0.5 + 1)
        bn.bias.copy_(rand(C))
        bn.running_mean.copy_(rand(C))
        bn.running_var.copy_(rand(C) * 0.5 + 1)
    t = {"bn.gamma": bn.weight.clone(), "bn.beta": bn.bias.clone(), "bn.running_mean_in": bn.running_mean.clone(),
         "bn.running_var_in": bn.running_var.clone()}
    x = (rand(N, C, H, W) * 2 + 3).requires_grad_()
    bn.train()
    y = bn(x)
    r, (dx, dg, db) = grads_of(y, [x, bn.weight, bn.bias])
    t.update({"bn.x": x, "bn.y": y, "bn.r": r, "bn.dx": dx, "bn.dgamma": dg, "bn.dbeta": db,
              "bn.running_mean_out": bn.running_mean, "bn.running_var_out": bn.running_var})
    write_safetensors(os.path.join(out, "cnn_batchnorm.safetensors"), t)

    # Bilinear resizing, align_corners=False, up to an odd size and down.
    t = {}
    for name, size in [("up", (26, 23)), ("down", (6, 7))]:
        x = rand(N, C, H, W).requires_grad_()
        y = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
        r, (dx,) = grads_of(y, [x])
        t.update({f"{name}.x": x, f"{name}.y": y, f"{name}.r": r, f"{name}.dx": dx})
    write_safetensors(os.path.join(out, "cnn_resample.safetensors"), t)

    # Max pooling 3x3, stride 2, padding 1.
    x = rand(N, C, H, W).requires_grad_()
    y = F.max_pool2d(x, 3, 2, 1)
    r, (dx,) = grads_of(y, [x])
    write_safetensors(os.path.join(out, "cnn_maxpool.safetensors"), {"x": x, "y": y, "r": r, "dx": dx})

    # One Adam step (L2 weight decay) from zero moments, then a second from the first's state.
    p = rand(1000).float().requires_grad_()
    p0 = p.detach().clone()
    opt = torch.optim.Adam([p], lr=1e-2, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.05)
    g1, g2 = rand(1000).float(), rand(1000).float()
    p.grad = g1.clone()
    opt.step()
    p1 = p.detach().clone()
    p.grad = g2.clone()
    opt.step()
    st = opt.state[p]
    write_safetensors(os.path.join(out, "cnn_adam.safetensors"),
                      {"p0": p0, "g1": g1, "g2": g2, "p1": p1, "p2": p.detach(), "m2": st["exp_avg"], "v2": st["exp_avg_sq"]},
                      {"lr": 1e-2, "weight_decay": 0.05})


if __name__ == "__main__":
    main()
