#!/usr/bin/python3
"""PyTorch CPU timings of the cooperator actor for `goat bench nn` (same shapes, same threads).

Prints one JSON object: forward_samples_per_s_b256, forward_samples_per_s_b4096,
train_samples_per_s (forward + backward + Adam on 10-step chunks, 256 samples), act_latency_us_batch1
and gemm_256_gflops. Usage: bench_torch.py --threads T --width 8 --height 5 [--seconds S]
"""
import argparse
import json
import time

import torch
from torch import nn


class Actor(nn.Module):
    def __init__(self, c, x, y, hidden=64, outputs=6):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(c, 32, 3, padding=1), nn.ReLU(), nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(),
                                  nn.Conv2d(64, 32, 3, padding=1), nn.ReLU(), nn.Flatten())
        self.mlp = nn.Sequential(nn.Linear(32 * x * y, hidden), nn.ReLU(), nn.LayerNorm(hidden),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.LayerNorm(hidden),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.LayerNorm(hidden))
        self.gru = nn.GRU(hidden, hidden)
        self.gru_ln = nn.LayerNorm(hidden)
        self.head = nn.Linear(hidden, outputs)

    def step(self, obs, h):
        f = self.mlp(self.conv(obs.permute(0, 3, 1, 2)))
        y, h = self.gru(f.unsqueeze(0), h)
        return self.head(self.gru_ln(y[0])), h

    def sequence(self, obs, T, h0):
        f = self.mlp(self.conv(obs.permute(0, 3, 1, 2)))
        B = obs.shape[0] // T
        y, _ = self.gru(f.reshape(T, B, -1), h0)
        return self.head(self.gru_ln(y.reshape(T * B, -1)))


def rate(seconds, fn, units):
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n * units / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--width", type=int, default=8)
    ap.add_argument("--height", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=1.0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    net = Actor(26, a.width, a.height)
    out = {"torch": torch.__version__, "threads": a.threads}
    with torch.no_grad():
        for b in (256, 4096):
            obs = torch.rand(b, a.width, a.height, 26)
            h = torch.zeros(1, b, 64)
            out["forward_samples_per_s_b%d" % b] = rate(a.seconds, lambda: net.step(obs, h), b)
        obs1, h1 = torch.rand(1, a.width, a.height, 26), torch.zeros(1, 1, 64)
        lat = []
        for _ in range(2000):
            t0 = time.perf_counter()
            net.step(obs1, h1)
            lat.append((time.perf_counter() - t0) * 1e6)
        lat.sort()
        out["act_latency_us_batch1"] = {"mean": sum(lat) / len(lat), "p99": lat[int(0.99 * len(lat))]}
        A, B = torch.rand(256, 256), torch.rand(256, 256)
        out["gemm_256_gflops"] = rate(a.seconds, lambda: A @ B, 2 * 256 ** 3) / 1e9
    opt = torch.optim.Adam(net.parameters(), lr=5e-4, eps=1e-5)
    T, Bc = 10, 26
    obs = torch.rand(T * Bc, a.width, a.height, 26)
    h0 = torch.zeros(1, Bc, 64)
    act = torch.randint(0, 6, (T * Bc,))

    def train():
        opt.zero_grad()
        logp = torch.log_softmax(net.sequence(obs, T, h0), 1)
        loss = -logp.gather(1, act.unsqueeze(1)).mean()
        loss.backward()
        opt.step()

    out["train_samples_per_s"] = rate(a.seconds, train, T * Bc)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
