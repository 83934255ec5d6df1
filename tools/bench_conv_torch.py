#!/usr/bin/env python3
"""PyTorch peer of tools/bench_conv.cpp: the same Monodepth2 convolution shapes, forward,
backward to the input and backward to the weight, timed on 2 threads (the CPU the Vulkan
kernels run on through lavapipe). Reflection-padded layers pad explicitly (F.pad) in the
forward; their backward times the convolution on the padded input.
  python3 tools/bench_conv_torch.py [--size 64x192] [--batch 4] [--reps 5] [--filter S] [--threads 2] [--cpu-time] [--min]
"""
import argparse
import statistics
import time

import torch
import torch.nn.functional as F

# name, count, C, K, k, stride, resolution divisor, reflect: as in bench_conv.cpp
LAYERS = [
    ("enc.conv1", 1, 3, 64, 7, 2, 1, False),
    ("enc.layer1", 4, 64, 64, 3, 1, 4, False),
    ("enc.layer2.down3x3", 1, 64, 128, 3, 2, 4, False),
    ("enc.layer2.down1x1", 1, 64, 128, 1, 2, 4, False),
    ("enc.layer2", 3, 128, 128, 3, 1, 8, False),
    ("enc.layer3.down3x3", 1, 128, 256, 3, 2, 8, False),
    ("enc.layer3.down1x1", 1, 128, 256, 1, 2, 8, False),
    ("enc.layer3", 3, 256, 256, 3, 1, 16, False),
    ("enc.layer4.down3x3", 1, 256, 512, 3, 2, 16, False),
    ("enc.layer4.down1x1", 1, 256, 512, 1, 2, 16, False),
    ("enc.layer4", 3, 512, 512, 3, 1, 32, False),
    ("dec.upconv4_0", 1, 512, 256, 3, 1, 32, True),
    ("dec.upconv4_1", 1, 512, 256, 3, 1, 16, True),
    ("dec.upconv3_0", 1, 256, 128, 3, 1, 16, True),
    ("dec.upconv3_1", 1, 256, 128, 3, 1, 8, True),
    ("dec.upconv2_0", 1, 128, 64, 3, 1, 8, True),
    ("dec.upconv2_1", 1, 128, 64, 3, 1, 4, True),
    ("dec.upconv1_0", 1, 64, 32, 3, 1, 4, True),
    ("dec.upconv1_1", 1, 96, 32, 3, 1, 2, True),
    ("dec.upconv0_0", 1, 32, 16, 3, 1, 2, True),
    ("dec.upconv0_1", 1, 16, 16, 3, 1, 1, True),
    ("dec.disp3", 1, 128, 1, 3, 1, 8, True),
    ("dec.disp2", 1, 64, 1, 3, 1, 4, True),
    ("dec.disp1", 1, 32, 1, 3, 1, 2, True),
    ("dec.disp0", 1, 16, 1, 3, 1, 1, True),
]


CPU_TIME = False
USE_MIN = False
THREADS = 2


def median_ms(fn, reps):
    """Median wall ms; with --cpu-time, process CPU time / threads (as bench_conv --cpu-time)."""
    fn()  # warm-up
    t = []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        t.append((time.process_time() - c0) * 1e3 / THREADS if CPU_TIME else (time.perf_counter() - t0) * 1e3)
    return min(t) if USE_MIN else statistics.median(t)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="64x192")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--filter", default="")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cpu-time", action="store_true", help="report process CPU time / threads instead of wall time")
    ap.add_argument("--min", action="store_true", help="report the fastest run instead of the median")
    a = ap.parse_args()
    global CPU_TIME, THREADS, USE_MIN
    CPU_TIME, THREADS, USE_MIN = a.cpu_time, a.threads, a.min
    torch.set_num_threads(a.threads)
    H, W = (int(v) for v in a.size.split("x"))
    N = a.batch
    print(f"torch {torch.__version__} conv benchmark {H}x{W} batch {N}, {a.threads} threads, {'min' if a.min else 'median'} of {a.reps} ({'cpu/threads' if a.cpu_time else 'wall'} ms, GFLOP/s)")
    print(f"{'layer':20s} {'n':>3s} {'shape':26s} {'fwd':>9s} {'GF/s':>7s} {'bwd_in':>9s} {'GF/s':>7s} {'bwd_w':>9s} {'GF/s':>7s}")
    tot, totf = [0.0, 0.0, 0.0], 0.0
    with torch.no_grad():
        for name, count, C, K, k, s, div, reflect in LAYERS:
            if a.filter and a.filter not in name:
                continue
            h, w = H // div, W // div
            p = k // 2
            x = torch.randn(N, C, h, w)
            wt = torch.randn(K, C, k, k)
            if reflect:
                fwd = lambda: F.conv2d(F.pad(x, (p, p, p, p), mode="reflect"), wt, stride=s)
                xin, conv_pad = F.pad(x, (p, p, p, p), mode="reflect"), 0
            else:
                fwd = lambda: F.conv2d(x, wt, stride=s, padding=p)
                xin, conv_pad = x, p
            y = fwd()
            dy = torch.randn_like(y)

            def bwd(mask):
                return torch.ops.aten.convolution_backward(dy, xin, wt, None, [s, s], [conv_pad, conv_pad], [1, 1],
                                                           False, [0, 0], 1, mask)

            t = [median_ms(fwd, a.reps), median_ms(lambda: bwd([True, False, False]), a.reps),
                 median_ms(lambda: bwd([False, True, False]), a.reps)]
            flops = 2.0 * y.numel() * C * k * k
            shape = f"{C}x{h}x{w}->{K} k{k}s{s}{'r' if reflect else ''}"
            print(f"{name:20s} {count:3d} {shape:26s} " + " ".join(f"{v:9.2f} {flops / v / 1e6:7.1f}" for v in t), flush=True)
            for j in range(3):
                tot[j] += count * t[j]
            totf += count * flops
    print(f"{'total (x count)':20s} {'':3s} {'':26s} " + " ".join(f"{v:9.1f} {totf / v / 1e6:7.1f}" for v in tot))
    print(f"total fwd+bwd {sum(tot):.1f} ms, {3 * totf / sum(tot) / 1e6:.1f} GFLOP/s")


if __name__ == "__main__":
    main()
