"""PyTorch reference for `uada bench --reference PYTHON`.

Times, on CPU with 2 threads, the same work as uada's bench rows:
- one UADA augmentation of a 256-row batch (obs 17, act 6; 3x256 ReLU critics
  with dropout 0.1 after each hidden layer; T stochastic passes of two target
  critics, the Eq. 3 variance, Eq. 4 step and the input gradient of Q1);
- one TD3+BC update (batch 256, 256-256 networks, CORL settings).

Prints one JSON object: {"torch": version, "uada_t100_transitions_per_s": ...,
"uada_t10_transitions_per_s": ..., "td3bc_updates_per_s": ...}. Arguments
`uada` and/or `td3bc` run only those parts (`uada bench` runs each right
before and after its own figure, so both see the machine in the same state).
Exits 3 when torch is not installed.
"""
import copy
import json
import sys
import time

try:
    import torch
    import torch.nn as nn
    import torch.nn.functional as F
except ImportError:
    print(json.dumps({"skipped": "torch is not installed"}))
    sys.exit(3)

torch.set_num_threads(2)
OD, AD, B = 17, 6, 256


def mlp(inp, hidden, out, p=0.0):
    layers, w = [], inp
    for h in hidden:
        layers += [nn.Linear(w, h), nn.ReLU()]
        if p > 0:
            layers.append(nn.Dropout(p))
        w = h
    layers.append(nn.Linear(w, out))
    return nn.Sequential(*layers)


def uada_batch(t_passes, q1, q1t, q2t, actor_t, s, a, r, s2, nd):
    with torch.no_grad():
        a2 = actor_t(s2)
        x = torch.cat([s2, a2], 1).repeat(t_passes, 1)
        q1t.train(); q2t.train()
        y = torch.minimum(q1t(x), q2t(x)).view(t_passes, -1)
        y = r + 0.99 * nd * y
        var = y.var(0, unbiased=False)
        eps = torch.clamp(1e-3 / torch.clamp(var, min=1e-2), 0, 1e-2)
    s = s.clone().requires_grad_(True)
    q1.eval()
    (-q1(torch.cat([s, a], 1))).sum().backward()
    return s.detach() + eps[:, None] * s.grad


def main():
    torch.manual_seed(0)
    crit = [mlp(OD + AD, [256] * 3, 1, 0.1) for _ in range(3)]
    actor = nn.Sequential(mlp(OD, [256, 256], AD), nn.Tanh())
    s, a = torch.randn(B, OD), torch.rand(B, AD) * 2 - 1
    r, s2, nd = torch.randn(B), torch.randn(B, OD), torch.ones(B)
    out = {"torch": torch.__version__}
    parts = sys.argv[1:] or ["uada", "td3bc"]
    for t_passes, reps in [(10, 20), (100, 5)] if "uada" in parts else []:
        uada_batch(t_passes, crit[0], crit[1], crit[2], actor, s, a, r, s2, nd)
        t0 = time.perf_counter()
        for _ in range(reps):
            uada_batch(t_passes, crit[0], crit[1], crit[2], actor, s, a, r, s2, nd)
        out[f"uada_t{t_passes}_transitions_per_s"] = B * reps / (time.perf_counter() - t0)

    # TD3+BC update, CORL settings
    q1, q2 = mlp(OD + AD, [256, 256], 1), mlp(OD + AD, [256, 256], 1)
    pi = nn.Sequential(mlp(OD, [256, 256], AD), nn.Tanh())
    q1t, q2t, pit = (copy.deepcopy(m) for m in (q1, q2, pi))
    qopt = torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=3e-4)
    popt = torch.optim.Adam(pi.parameters(), lr=3e-4)

    def update(it):
        with torch.no_grad():
            noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
            a2 = (pit(s2) + noise).clamp(-1, 1)
            x2 = torch.cat([s2, a2], 1)
            y = r[:, None] + 0.99 * nd[:, None] * torch.minimum(q1t(x2), q2t(x2))
        x = torch.cat([s, a], 1)
        loss = F.mse_loss(q1(x), y) + F.mse_loss(q2(x), y)
        qopt.zero_grad(); loss.backward(); qopt.step()
        if it % 2 == 0:
            p = pi(s)
            q = q1(torch.cat([s, p], 1))
            lmbda = 2.5 / q.abs().mean().detach()
            ploss = -lmbda * q.mean() + F.mse_loss(p, a)
            popt.zero_grad(); ploss.backward(); popt.step()
            with torch.no_grad():
                for net, tgt in ((q1, q1t), (q2, q2t), (pi, pit)):
                    for pp, tp in zip(net.parameters(), tgt.parameters()):
                        tp.mul_(0.995).add_(0.005 * pp)

    if "td3bc" not in parts:
        print(json.dumps(out))
        return
    for i in range(10):
        update(i)
    n = 100
    t0 = time.perf_counter()
    for i in range(n):
        update(i)
    out["td3bc_updates_per_s"] = n / (time.perf_counter() - t0)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
