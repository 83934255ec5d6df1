"""Monodepth2's networks as its repository defines them (networks/resnet_encoder.py,
depth_decoder.py, pose_decoder.py and layers.py), written out again for the tests: the same
modules, module names and forward passes, so their state dicts have Monodepth2's keys and their
outputs are Monodepth2's. The ResNet is torchvision's own. Needs python3-torch and
python3-torchvision.
"""
from collections import OrderedDict

import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision


class ResnetEncoder(nn.Module):
    """ResNet-18 on num_input_images stacked frames (the stem widened for more than one)."""

    def __init__(self, num_input_images=1):
        super().__init__()
        self.num_ch_enc = [64, 64, 128, 256, 512]
        self.encoder = torchvision.models.resnet18()
        if num_input_images > 1:
            self.encoder.conv1 = nn.Conv2d(3 * num_input_images, 64, 7, 2, 3, bias=False)

    def forward(self, image):
        e = self.encoder
        x = e.relu(e.bn1(e.conv1((image - 0.45) / 0.225)))
        feats = [x]
        feats.append(e.layer1(e.maxpool(x)))
        for layer in (e.layer2, e.layer3, e.layer4):
            feats.append(layer(feats[-1]))
        return feats


class Conv3x3(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(cin, cout, 3)

    def forward(self, x):
        return self.conv(self.pad(x))


class ConvBlock(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = Conv3x3(cin, cout)
        self.nonlin = nn.ELU(inplace=True)

    def forward(self, x):
        return self.nonlin(self.conv(x))


class DepthDecoder(nn.Module):
    def __init__(self, num_ch_enc, scales=range(4)):
        super().__init__()
        self.scales = scales
        dec = [16, 32, 64, 128, 256]
        self.convs = OrderedDict()
        for i in range(4, -1, -1):
            self.convs[("upconv", i, 0)] = ConvBlock(num_ch_enc[-1] if i == 4 else dec[i + 1], dec[i])
            self.convs[("upconv", i, 1)] = ConvBlock(dec[i] + (num_ch_enc[i - 1] if i > 0 else 0), dec[i])
        for s in scales:
            self.convs[("dispconv", s)] = Conv3x3(dec[s], 1)
        self.decoder = nn.ModuleList(list(self.convs.values()))

    def forward(self, feats):
        out, x = {}, feats[-1]
        for i in range(4, -1, -1):
            x = [F.interpolate(self.convs[("upconv", i, 0)](x), scale_factor=2, mode="nearest")]
            if i > 0:
                x.append(feats[i - 1])
            x = self.convs[("upconv", i, 1)](torch.cat(x, 1))
            if i in self.scales:
                out[("disp", i)] = torch.sigmoid(self.convs[("dispconv", i)](x))
        return out


class PoseDecoder(nn.Module):
    def __init__(self, num_ch_enc, num_input_features=1, num_frames_to_predict_for=2):
        super().__init__()
        self.frames = num_frames_to_predict_for
        self.convs = OrderedDict()
        self.convs["squeeze"] = nn.Conv2d(num_ch_enc[-1], 256, 1)
        self.convs[("pose", 0)] = nn.Conv2d(num_input_features * 256, 256, 3, 1, 1)
        self.convs[("pose", 1)] = nn.Conv2d(256, 256, 3, 1, 1)
        self.convs[("pose", 2)] = nn.Conv2d(256, 6 * num_frames_to_predict_for, 1)
        self.net = nn.ModuleList(list(self.convs.values()))

    def forward(self, input_features):
        out = torch.cat([F.relu(self.convs["squeeze"](f[-1])) for f in input_features], 1)
        for i in range(3):
            out = self.convs[("pose", i)](out)
            if i != 2:
                out = F.relu(out)
        out = 0.01 * out.mean(3).mean(2).view(-1, self.frames, 1, 6)
        return out[..., :3], out[..., 3:]  # axis-angle, translation


def disp_to_depth(disp, min_depth=0.1, max_depth=100.0):
    lo, hi = 1 / max_depth, 1 / min_depth
    scaled = lo + (hi - lo) * disp
    return scaled, 1 / scaled


def random_model(seed, height=192, width=640):
    """The four networks with random weights (batch-norm statistics too), in evaluation mode,
    and the state dicts Monodepth2's trainer would save for them."""
    torch.manual_seed(seed)
    nets = {"encoder": ResnetEncoder(1), "pose_encoder": ResnetEncoder(2)}
    nets["depth"] = DepthDecoder(nets["encoder"].num_ch_enc)
    nets["pose"] = PoseDecoder(nets["pose_encoder"].num_ch_enc)
    for net in nets.values():
        for m in net.modules():
            if isinstance(m, nn.BatchNorm2d):
                with torch.no_grad():
                    m.weight.uniform_(0.5, 1.5)
                    m.bias.uniform_(-0.2, 0.2)
                    m.running_mean.uniform_(-0.1, 0.1)
                    m.running_var.uniform_(0.5, 1.5)
                    m.num_batches_tracked.fill_(1000)
        net.eval()
    # Sharper disparity heads, so the maps span more of the sigmoid than PyTorch's init gives.
    with torch.no_grad():
        for s in range(4):
            nets["depth"].convs[("dispconv", s)].conv.weight.mul_(20)
    states = {k: dict(v.state_dict()) for k, v in nets.items()}
    states["encoder"].update({"height": height, "width": width, "use_stereo": False})
    return nets, states
