#!/usr/bin/python3
"""PyTorch CPU timing of one MAPPO iteration's network work, for `goat bench train`.

The same actor and centralised critic as the C++ trainer (CNN 3x3 pad 1 -> 3 x [Linear, ReLU,
LayerNorm] -> optional GRU + LayerNorm -> head; the critic reads 2 x 26 planes), the same batch
(E envs x T steps x `seats` learner seats: 2 for self-play, 1 for a cooperator), batched inference at every step of the rollout, then `epochs` x
`minibatches` Adam steps of the clipped PPO loss with entropy bonus (actor) and the clipped Huber
value loss (critic) over 10-step chunks, gradient-norm clipping. The critic reads 52 planes, or 54
with policy-id planes (--critic-planes). Run it under OpenBLAS (OpenMP build) and jemalloc, as
`goat bench train` does, to measure PyTorch as its users tune it. The environment is not stepped
(PyTorch has no Overcooked engine here), so `env_steps_per_s` counts inference + update only,
which favours PyTorch. Prints one JSON object.

Usage: bench_train_torch.py --threads T --width W --height H --envs E --episode-length T
       --conv 32,64,32 --hidden 64 --recurrent 1 --epochs 15 --minibatches 1 --chunk 10
       [--seats 1|2] [--critic-planes 52|54]
"""
import argparse
import json
import time

import torch
from torch import nn


class Net(nn.Module):
    def __init__(self, c, x, y, conv, hidden, outputs, recurrent):
        super().__init__()
        c1, c2, c3 = conv
        self.conv = nn.Sequential(nn.Conv2d(c, c1, 3, padding=1), nn.ReLU(), nn.Conv2d(c1, c2, 3, padding=1), nn.ReLU(),
                                  nn.Conv2d(c2, c3, 3, padding=1), nn.ReLU(), nn.Flatten())
        self.mlp = nn.Sequential(nn.Linear(c3 * x * y, hidden), nn.ReLU(), nn.LayerNorm(hidden),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.LayerNorm(hidden),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.LayerNorm(hidden))
        self.recurrent = recurrent
        if recurrent:
            self.gru = nn.GRU(hidden, hidden)
            self.gru_ln = nn.LayerNorm(hidden)
        self.head = nn.Linear(hidden, outputs)

    def sequence(self, obs, T, h0):
        f = self.mlp(self.conv(obs.permute(0, 3, 1, 2)))
        if self.recurrent:
            B = obs.shape[0] // T
            y, h = self.gru(f.reshape(T, B, -1), h0)
            f = self.gru_ln(y.reshape(T * B, -1))
        else:
            h = h0
        return self.head(f), h


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--width", type=int, default=5)
    ap.add_argument("--height", type=int, default=4)
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--episode-length", type=int, default=400)
    ap.add_argument("--conv", default="32,64,32")
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--recurrent", type=int, default=1)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--minibatches", type=int, default=1)
    ap.add_argument("--chunk", type=int, default=10)
    ap.add_argument("--seats", type=int, default=2, choices=[1, 2])
    ap.add_argument("--critic-planes", type=int, default=52, choices=[52, 54])
    ap.add_argument("--clip", type=float, default=0.2)
    ap.add_argument("--entropy", type=float, default=0.01)
    ap.add_argument("--huber", type=float, default=10.0)
    ap.add_argument("--max-grad-norm", type=float, default=10.0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    conv = [int(v) for v in a.conv.split(",")]
    W, H, T, L = a.width, a.height, a.episode_length, a.chunk
    N = a.seats * a.envs
    actor = Net(26, W, H, conv, a.hidden, 6, bool(a.recurrent))
    critic = Net(a.critic_planes, W, H, conv, a.hidden, 1, bool(a.recurrent))
    aopt = torch.optim.Adam(actor.parameters(), lr=5e-4, eps=1e-5)
    copt = torch.optim.Adam(critic.parameters(), lr=5e-4, eps=1e-5)
    obs = torch.rand(T * N, W, H, 26)
    cobs = torch.rand(T * N, W, H, a.critic_planes)

    # Rollout inference: one batched actor and critic step per time step, recurrent state carried.
    t0 = time.perf_counter()
    actions = torch.empty(T * N, dtype=torch.long)
    old_logp = torch.empty(T * N)
    values = torch.empty(T * N)
    h_a = torch.zeros(1, N, a.hidden)
    h_c = torch.zeros(1, N, a.hidden)
    chunk_h_a, chunk_h_c = [], []
    with torch.no_grad():
        for t in range(T):
            if t % L == 0:
                chunk_h_a.append(h_a)
                chunk_h_c.append(h_c)
            o = obs[t * N:(t + 1) * N]
            logits, h_a = actor.sequence(o, 1, h_a)
            v, h_c = critic.sequence(cobs[t * N:(t + 1) * N], 1, h_c)
            logp = torch.log_softmax(logits, 1)
            act = torch.multinomial(logp.exp(), 1).squeeze(1)
            actions[t * N:(t + 1) * N] = act
            old_logp[t * N:(t + 1) * N] = logp.gather(1, act.unsqueeze(1)).squeeze(1)
            values[t * N:(t + 1) * N] = v.squeeze(1)
    inference_s = time.perf_counter() - t0

    adv = torch.randn(T * N)
    returns = values + torch.randn(T * N)
    chunks = T // L
    M = min(a.minibatches, chunks)
    t1 = time.perf_counter()
    for _ in range(a.epochs):
        order = torch.randperm(chunks) if M > 1 else torch.arange(chunks)
        for group in torch.chunk(order, M):
            aopt.zero_grad()
            copt.zero_grad()
            for c in group.tolist():
                s = slice(c * L * N, (c + 1) * L * N)
                logits, _ = actor.sequence(obs[s], L, chunk_h_a[c])
                logp_all = torch.log_softmax(logits, 1)
                logp = logp_all.gather(1, actions[s].unsqueeze(1)).squeeze(1)
                ratio = torch.exp(logp - old_logp[s])
                surr = torch.min(ratio * adv[s], torch.clamp(ratio, 1 - a.clip, 1 + a.clip) * adv[s])
                entropy = -(logp_all.exp() * logp_all).sum(1).mean()
                ((-surr.mean() - a.entropy * entropy) / len(group)).backward()
                v, _ = critic.sequence(cobs[s], L, chunk_h_c[c])
                v = v.squeeze(1)
                v_clip = values[s] + torch.clamp(v - values[s], -a.clip, a.clip)
                hub = nn.functional.huber_loss
                vloss = torch.max(hub(v, returns[s], reduction="none", delta=a.huber),
                                  hub(v_clip, returns[s], reduction="none", delta=a.huber)).mean()
                (vloss / len(group)).backward()
            nn.utils.clip_grad_norm_(actor.parameters(), a.max_grad_norm)
            nn.utils.clip_grad_norm_(critic.parameters(), a.max_grad_norm)
            aopt.step()
            copt.step()
    update_s = time.perf_counter() - t1
    env_steps = a.envs * T
    print(json.dumps({"torch": torch.__version__, "threads": a.threads, "envs": a.envs, "seats": a.seats,
                      "inference_s": inference_s, "update_s": update_s,
                      "env_steps_per_s": env_steps / (inference_s + update_s),
                      "note": "environment not stepped: inference + update only"}))


if __name__ == "__main__":
    main()
