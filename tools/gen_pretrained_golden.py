#!/usr/bin/env python3
"""Golden fixture for the pretrained-weights path: torchvision's own ResNet-18 with
deterministic pseudo-random weights, converted by tools/torch_to_safetensors.py, and its
features for a small image (what tests/test_pretrained.cpp checks vkdba's encoders against).

The weights are not stored (ResNet-18 is 45 MB): every value is a function of the tensor's name
and the element's index (FNV-1a of the name, splitmix64 of the index; `weight_values` below and
its C++ twin in the test), so the C++ test rebuilds the same state dict under the names this
file lists. Recorded: the image [2,3,32,64] in [0,1]; the five feature maps of the depth encoder
for it (ImageNet normalisation, evaluation-mode batch norm); those of the pose encoder (stem
repeated over two frames and halved) for the pair (image 0, image 1); and the BA layer's MLP
initialisation for C = 4, seed 17 from tools/vkdba_weights.py's port of kernels/ba_ref.cpp.

usage: gen_pretrained_golden.py [OUT.safetensors]   (default tests/data/pretrained_golden.safetensors)
Needs python3-torch and python3-torchvision.
"""
import json
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import torch_to_safetensors  # noqa: E402
import vkdba_weights as vw  # noqa: E402

B, H, W = 2, 32, 64
M64 = np.uint64(0xFFFFFFFFFFFFFFFF)


def fnv1a64(name):
    h = 0xCBF29CE484222325
    for b in name.encode():
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def uniform(name, n):
    """n values in [-1, 1) on a 2^-23 grid (exact in float32) for the tensor `name`."""
    with np.errstate(over="ignore"):
        x = np.uint64(fnv1a64(name)) + (np.arange(n, dtype=np.uint64) + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
        z = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(40)).astype(np.float64) / 16777216.0 * 2 - 1


def weight_values(name, shape):
    """The fixture's value of every tensor of torchvision's resnet18 state dict (float64 math,
    then float32): Kaiming-uniform convolutions, batch norm near identity, a small classifier."""
    n = int(np.prod(shape, dtype=np.int64))
    if name.endswith("num_batches_tracked"):
        return np.zeros(shape, dtype=np.int64)
    u = uniform(name, n)
    if len(shape) == 4:
        v = np.sqrt(6.0 / (shape[1] * shape[2] * shape[3])) * u
    elif name.endswith("running_var"):
        v = 1 + 0.5 * u
    elif name.endswith("running_mean"):
        v = 0.1 * u
    elif name.startswith("fc."):
        v = 0.01 * u
    elif name.endswith("weight"):
        v = 1 + 0.2 * u
    else:
        v = 0.1 * u
    return v.astype(np.float32).reshape(shape)


def encoder_features(net, x, conv1_weight=None):
    import torch.nn.functional as F
    w = net.conv1.weight if conv1_weight is None else conv1_weight
    y = net.relu(net.bn1(F.conv2d(x, w, None, 2, 3)))
    feats = [y]
    y = net.maxpool(y)
    for layer in (net.layer1, net.layer2, net.layer3, net.layer4):
        y = layer(y)
        feats.append(y)
    return feats


def main(out):
    import torch
    import torchvision
    net = torchvision.models.resnet18()
    sd = net.state_dict()
    listing = []
    for k, v in sd.items():
        v.copy_(torch.from_numpy(weight_values(k, tuple(v.shape))))
        listing.append([k, list(v.shape)])
    with tempfile.TemporaryDirectory() as tmp:
        pth, st = os.path.join(tmp, "resnet18.pth"), os.path.join(tmp, "resnet18.safetensors")
        torch.save(sd, pth)
        torch_to_safetensors.convert(pth, st)
        back, _ = vw.read_safetensors(st)
    for k, v in sd.items():
        if not np.array_equal(back[k], v.numpy()):
            raise SystemExit("torch_to_safetensors changed tensor %s" % k)
    net = net.double().eval()
    torch.manual_seed(0)
    image = torch.rand(B, 3, H, W).float().double()
    mean, std = (torch.tensor(s, dtype=torch.float64).reshape(1, 3, 1, 1) for s in vw.IMAGE_NORM["imagenet"])
    x = (image - mean) / std
    t = {"input.image": image}
    with torch.no_grad():
        for i, f in enumerate(encoder_features(net, x)):
            t["out.encoder.%d" % i] = f
        pair = torch.cat([x[0:1], x[1:2]], 1)
        w6 = torch.cat([net.conv1.weight] * 2, 1) / 2
        for i, f in enumerate(encoder_features(net, pair, w6)):
            t["out.pose_encoder.%d" % i] = f
    t["ba_mlp_init.c4_seed17"] = vw.ba_mlp_init(4, 17)
    t = {k: np.asarray(v.numpy() if hasattr(v, "numpy") else v, dtype=np.float32) for k, v in t.items()}
    vw.write_safetensors(out, t, {"generator": "tools/gen_pretrained_golden.py", "size": "%dx%dx%d" % (B, H, W),
                                  "state_dict": json.dumps(listing)})
    print("wrote", out, "with", len(t), "tensors;", os.path.getsize(out), "bytes")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tests/data/pretrained_golden.safetensors")
