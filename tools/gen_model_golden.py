#!/usr/bin/env python3
"""Golden fixture for the networks of the no-BA model, written with PyTorch.

The same networks as host/model/networks.cpp (ResNet-18 encoder, Monodepth2 depth decoder,
pose encoder on 6-channel pairs and pose decoder), with the same parameter names, at a small
odd input size so every upsampling must hit the skip's exact size. It records the inputs, all
parameters, the four disparities and the pose vectors, the gradients of a fixed weighted sum of
those outputs with respect to every parameter, and the batch-norm running statistics after the
training-mode forward. tests/test_model_golden.cpp loads it and checks the Vulkan graph.

usage: gen_model_golden.py OUT.safetensors
"""
import json
import struct
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

ENC = (4, (4, 4, 4, 4))   # stem, stage widths (the C++ test uses the same)
DEC = (4, 4, 4, 4, 4)
POSE_CH = 8
B, H, W = 2, 34, 34


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, 0, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (self.downsample(x) if self.downsample is not None else x))


class Encoder(nn.Module):
    def __init__(self, cin, stem, stages):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, stem, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        c = stem
        for i, s in enumerate(stages):
            stride = 1 if i == 0 else 2
            setattr(self, "layer%d" % (i + 1), nn.Sequential(BasicBlock(c, s, stride), BasicBlock(s, s, 1)))
            c = s

    def forward(self, x):
        c1 = F.relu(self.bn1(self.conv1(x)))
        feats = [c1]
        y = F.max_pool2d(c1, 3, 2, 1)
        for i in range(4):
            y = getattr(self, "layer%d" % (i + 1))(y)
            feats.append(y)
        return feats


class ConvBlock(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, 1, 1, padding_mode="reflect")

    def forward(self, x):
        return F.elu(self.conv(x))


class DepthDecoder(nn.Module):
    def __init__(self, enc_ch, dec_ch):
        super().__init__()
        self.dec_ch = dec_ch
        for i in range(4, -1, -1):
            cin = enc_ch[-1] if i == 4 else dec_ch[i + 1]
            setattr(self, "upconv_%d_0" % i, ConvBlock(cin, dec_ch[i]))
            cin = dec_ch[i] + (enc_ch[i - 1] if i > 0 else 0)
            setattr(self, "upconv_%d_1" % i, ConvBlock(cin, dec_ch[i]))
        for s in range(4):
            setattr(self, "dispconv_%d" % s, nn.Conv2d(dec_ch[s], 1, 3, 1, 1, padding_mode="reflect"))

    def forward(self, feats, size):
        x = feats[4]
        disps = [None] * 4
        for i in range(4, -1, -1):
            x = getattr(self, "upconv_%d_0" % i)(x)
            target = feats[i - 1].shape[2:] if i > 0 else size
            x = F.interpolate(x, size=tuple(target), mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], 1)
            x = getattr(self, "upconv_%d_1" % i)(x)
            if i < 4:
                disps[i] = torch.sigmoid(getattr(self, "dispconv_%d" % i)(x))
        return disps


class PoseDecoder(nn.Module):
    def __init__(self, cin, ch):
        super().__init__()
        self.squeeze = nn.Conv2d(cin, ch, 1)
        self.pose_0 = nn.Conv2d(ch, ch, 3, 1, 1)
        self.pose_1 = nn.Conv2d(ch, ch, 3, 1, 1)
        self.pose_2 = nn.Conv2d(ch, 6, 1)

    def forward(self, x):
        y = F.relu(self.squeeze(x))
        y = F.relu(self.pose_0(y))
        y = F.relu(self.pose_1(y))
        return self.pose_2(y).mean(3).mean(2)


class Model(nn.Module):
    def __init__(self):
        super().__init__()
        stem, stages = ENC
        self.encoder = Encoder(3, stem, stages)
        self.depth = DepthDecoder([stem] + list(stages), DEC)
        self.pose_encoder = Encoder(6, stem, stages)
        self.pose = PoseDecoder(stages[-1], POSE_CH)


def write_safetensors(path, tensors, metadata):
    header = {"__metadata__": metadata}
    blobs, off = [], 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name].detach().cpu().numpy().astype(np.float32))
        b = a.tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "tests/data/model_golden.safetensors"
    torch.manual_seed(0)
    m = Model().double()
    # Non-trivial batch-norm affine parameters and running statistics.
    for mod in m.modules():
        if isinstance(mod, nn.BatchNorm2d):
            with torch.no_grad():
                mod.weight.uniform_(0.5, 1.5)
                mod.bias.uniform_(-0.2, 0.2)
                mod.running_mean.uniform_(-0.1, 0.1)
                mod.running_var.uniform_(0.8, 1.2)
    state0 = {k: v.clone() for k, v in m.state_dict().items() if not k.endswith("num_batches_tracked")}
    image = torch.rand(B, 3, H, W, dtype=torch.float64) * 2 - 1
    # The pairs and the output weights are derived (the C++ test derives them the same way) to
    # keep the fixture small: pair b is (image b, image 1-b); w[i] = sin(0.37 i + k).
    pairs = torch.cat([image, image.flip(0)], 1)
    m.train()
    disps = m.depth(m.encoder(image), (H, W))
    pose = m.pose(m.pose_encoder(pairs)[4])
    def weights(like, k):
        i = torch.arange(like.numel(), dtype=torch.float64)
        return torch.sin(0.37 * i + k).reshape(like.shape)
    wd = [weights(d, s) for s, d in enumerate(disps)]
    wp = weights(pose, 4)
    loss = sum((w * d).sum() for w, d in zip(wd, disps)) + (wp * pose).sum()
    loss.backward()
    t = {}
    for k, v in state0.items():
        t[k] = v
    t["input.image"] = image
    for s in range(4):
        t["out.disp_%d" % s] = disps[s]
    t["out.pose"] = pose
    t["out.loss"] = loss.reshape(1)
    for k, p in m.named_parameters():
        t["grad." + k] = p.grad
    for k, v in m.state_dict().items():
        if "running" in k:
            t["after." + k] = v
    write_safetensors(out, t, {"size": "%dx%dx%d" % (B, H, W), "generator": "tools/gen_model_golden.py"})
    print("wrote", out, "with", len(t), "tensors")


if __name__ == "__main__":
    main()
