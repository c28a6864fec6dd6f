#!/usr/bin/python3
"""Golden forward outputs of the project's networks, computed by PyTorch.

Builds the cooperator actor/critic (CNN + MLP + GRU), the BC MLP policy and the VAE latent
recurrent actor exactly as algorithms §2.1.1 / §2.2.5 / §2.4.2 describe them, with the same
parameter names as agents/policy.h, fills every parameter and input with a closed-form
deterministic pattern (so no weight files need to be committed), runs the forward pass and writes
tests/data/golden/networks.json. The C++ test (tests/unit/golden_test.cc) rebuilds the same
weights and inputs and compares.

Run with Debian's python3 and python3-torch:  /usr/bin/python3 tools/make_golden.py
"""
import json
import math
import os

import torch
from torch import nn

torch.set_grad_enabled(False)


def pattern(n, offset, scale):
    return torch.tensor([scale * math.sin(0.37 * i + 1.3 * offset + 0.5) for i in range(n)], dtype=torch.float64).float()


def fill(module):
    """Parameter j (in sorted name order), element i: s * sin(0.37 i + 1.3 j + 0.5) + base, with
    s = 1.5 / sqrt(fan_in) for matrices and kernels (fan_in = product of all but the first
    dimension), s = 0.1 for vectors, and base = 1 for LayerNorm weights (names with "ln" ending in
    "weight"), else 0: activations stay in range, so the outputs depend on every layer."""
    params = dict(module.named_parameters())
    for j, name in enumerate(sorted(params)):
        p = params[name]
        if p.dim() > 1:
            scale = 1.5 / math.sqrt(p.numel() // p.shape[0])
            base = 0.0
        else:
            scale = 0.1
            base = 1.0 if ("ln" in name and name.endswith("weight")) else 0.0
        vals = [scale * math.sin(0.37 * i + 1.3 * j + 0.5) + base for i in range(p.numel())]
        p.copy_(torch.tensor(vals, dtype=torch.float64).float().reshape(p.shape))
    return sorted(params)


def obs_pattern(n, x, y, c):
    # small integers 0..5 like the lossless encoding, channels-last [N, X, Y, C]
    vals = [math.floor(2.5 + 2.5 * math.sin(0.731 * i)) for i in range(n * x * y * c)]
    return torch.tensor(vals, dtype=torch.float32).reshape(n, x, y, c)


class Trunk(nn.Module):
    def __init__(self, c, x, y, hidden):
        super().__init__()
        self.conv1 = nn.Conv2d(c, 32, 3, padding=1)
        self.conv2 = nn.Conv2d(32, 64, 3, padding=1)
        self.conv3 = nn.Conv2d(64, 32, 3, padding=1)
        self.fc1 = nn.Linear(32 * x * y, hidden)
        self.ln1 = nn.LayerNorm(hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.ln2 = nn.LayerNorm(hidden)
        self.fc3 = nn.Linear(hidden, hidden)
        self.ln3 = nn.LayerNorm(hidden)

    def forward(self, obs):  # obs [N, X, Y, C] -> (N, C, X, Y) as the reference code permutes
        h = obs.permute(0, 3, 1, 2)
        h = torch.relu(self.conv1(h))
        h = torch.relu(self.conv2(h))
        h = torch.relu(self.conv3(h))
        h = h.flatten(1)
        h = self.ln1(torch.relu(self.fc1(h)))
        h = self.ln2(torch.relu(self.fc2(h)))
        return self.ln3(torch.relu(self.fc3(h)))


def run_gru(gru, seq, h0, masks):
    """seq [T, B, H], masks [T, B]: zero h where an episode starts, one step at a time."""
    h = h0
    out = []
    for t in range(seq.shape[0]):
        h = h * masks[t].unsqueeze(1)
        y, hn = gru(seq[t : t + 1], h.unsqueeze(0))
        h = hn[0]
        out.append(y[0])
    return torch.stack(out)


class RecurrentNet(nn.Module):
    def __init__(self, c, x, y, hidden, outputs):
        super().__init__()
        self.trunk = Trunk(c, x, y, hidden)
        self.gru = nn.GRU(hidden, hidden)
        self.gru_ln = nn.LayerNorm(hidden)
        self.head = nn.Linear(hidden, outputs)

    def forward(self, obs, T, h0, masks):
        f = self.trunk(obs)
        B = obs.shape[0] // T
        y = run_gru(self.gru, f.reshape(T, B, -1), h0, masks)
        return self.head(self.gru_ln(y.reshape(T * B, -1)))


class MlpPolicy(nn.Module):
    def __init__(self, inputs=96, hidden=64, outputs=6):
        super().__init__()
        self.ln0 = nn.LayerNorm(inputs)
        self.fc1 = nn.Linear(inputs, hidden)
        self.ln1 = nn.LayerNorm(hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.ln2 = nn.LayerNorm(hidden)
        self.head = nn.Linear(hidden, outputs)

    def forward(self, x):
        h = self.ln1(torch.relu(self.fc1(self.ln0(x))))
        h = self.ln2(torch.relu(self.fc2(h)))
        return self.head(h)


class LatentRecurrentActor(nn.Module):
    def __init__(self, c, x, y, side_dim, outputs, hidden=256):
        super().__init__()
        self.trunk = Trunk(c, x, y, hidden)
        self.side1 = nn.Linear(side_dim, hidden)
        self.side2 = nn.Linear(hidden, hidden)
        self.side_ln = nn.LayerNorm(hidden)
        self.fuse = nn.Linear(2 * hidden, hidden)
        self.fuse_ln = nn.LayerNorm(hidden)
        self.gru = nn.GRU(hidden, hidden)
        self.gru_ln = nn.LayerNorm(hidden)
        self.head = nn.Linear(hidden, outputs)

    def forward(self, obs, side, T):
        phi = self.trunk(obs)
        eta = self.side_ln(torch.relu(self.side2(torch.relu(self.side1(side)))))
        g = self.fuse_ln(torch.relu(self.fuse(torch.cat([phi, eta], 1))))
        B = obs.shape[0] // T
        h0 = torch.zeros(B, g.shape[1])
        y = run_gru(self.gru, g.reshape(T, B, -1), h0, torch.ones(T, B))
        return self.head(self.gru_ln(y.reshape(T * B, -1)))


def main():
    T, B = 3, 2
    masks = torch.tensor([[1.0, 1.0], [1.0, 0.0], [1.0, 1.0]])
    cases = []
    for name, (c, x, y, hidden, outputs) in {
        "cooperator_actor_cc": (26, 8, 5, 64, 6),
        "cooperator_critic_cc": (54, 8, 5, 64, 1),
        "cooperator_actor_msc": (26, 6, 5, 64, 6),
    }.items():
        net = RecurrentNet(c, x, y, hidden, outputs)
        names = fill(net)
        obs = obs_pattern(T * B, x, y, c)
        h0 = pattern(B * hidden, 99, 0.5).reshape(B, hidden)
        out = net(obs, T, h0, masks)
        cases.append({"name": name, "kind": "recurrent", "channels": c, "width": x, "height": y, "hidden": hidden,
                      "outputs": outputs, "T": T, "B": B, "masks": masks.flatten().tolist(),
                      "num_parameters": sum(p.numel() for p in net.parameters()), "parameters": names,
                      "output": out.flatten().tolist()})
    mlp = MlpPolicy()
    names = fill(mlp)
    x = pattern(4 * 96, 7, 3.0).reshape(4, 96)
    cases.append({"name": "bc_mlp", "kind": "mlp", "inputs": 96, "hidden": 64, "outputs": 6, "N": 4,
                  "num_parameters": sum(p.numel() for p in mlp.parameters()), "parameters": names,
                  "output": mlp(x).flatten().tolist()})
    for name, side_dim, outputs in (("vae_decoder_cc", 16, 6), ("vae_encoder_cc", 6, 16)):
        net = LatentRecurrentActor(26, 8, 5, side_dim, outputs)
        names = fill(net)
        obs = obs_pattern(T * B, 8, 5, 26)
        if side_dim == 6:  # one-hot actions (t·B + b) mod 6
            side = torch.zeros(T * B, 6)
            for k in range(T * B):
                side[k, k % 6] = 1.0
        else:
            side = pattern(T * B * side_dim, 42, 1.0).reshape(T * B, side_dim)
        cases.append({"name": name, "kind": "latent", "channels": 26, "width": 8, "height": 5, "side_dim": side_dim,
                      "outputs": outputs, "hidden": 256, "T": T, "B": B,
                      "num_parameters": sum(p.numel() for p in net.parameters()), "parameters": names,
                      "output": net(obs, side, T).flatten().tolist()})
    out = {"generator": "tools/make_golden.py", "torch": torch.__version__,
           "weights": "parameter j in sorted name order, element i: s*sin(0.37*i + 1.3*j + 0.5) + base (see fill())",
           "obs": "floor(2.5 + 2.5*sin(0.731*i)), channels-last [N, X, Y, C]",
           "h0": "0.5*sin(0.37*i + 1.3*99 + 0.5)", "cases": cases}
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "golden", "networks.json")
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1)
    print("wrote", os.path.normpath(path), "with", len(cases), "cases")


if __name__ == "__main__":
    main()
