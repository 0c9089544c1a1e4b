"""PyTorch (and d3rlpy) reference for `uada bench --reference PYTHON`.

Times on CPU, with as many threads as uada's rows use (`os.cpu_count()`, or
`UADA_BENCH_THREADS`), the same work as uada's bench rows, each written in
every reasonable way we know, and reports the fastest way with the others:

- `uada`: one UADA augmentation of a 256-row batch (obs 17, act 6; 3x256
  ReLU critics with dropout 0.1 after each hidden layer; T stochastic passes
  of two target critics, the Eq. 3 variance, the Eq. 4 step and the input
  gradient of Q1), at T = 10 and T = 100. Variants: the T passes stacked
  into one matmul per layer or looped; the first layer (no dropout before
  it) once for all passes; chunks of 5, 10 or 25 stacked passes;
  `torch.func.vmap` over the passes; under `no_grad` or `inference_mode`;
  the stacked passes through `torch.compile` (default mode and
  `max-autotune-no-cudagraphs`).
- `td3bc`: one TD3+BC update (batch 256, 256-256 networks, CORL settings,
  critics with dropout 0.1 as uada's). Variants: Adam's default loop or
  `foreach`/`fused`, Polyak averaging by a parameter loop or one
  `torch._foreach` call, the two critics as one batched ensemble (`bmm`),
  and the networks through `torch.compile`.
- `cql` (CORL's CQL update: SAC policy, twin critics, 10 random, 10 pi(s)
  and 10 pi(s') actions per state, logsumexp, automatic entropy), `bcq`
  (Fujimoto's: VAE 750-750, perturbation model, 10 candidates per next
  state) and `bear` (VAE 750-750, tanh-Gaussian actor, Laplacian MMD over 10
  samples, Lagrange multiplier, past warm-up): the plain way and with
  `fused` Adam and `_foreach` Polyak (`inference_mode` cannot make their
  targets: a loss saves them for its backward pass).
- `iql`: one IQL update (CORL's settings, 256-256 networks, value network
  and critics with dropout 0.1 as uada's bench learner: expectile value
  loss, critics on r + gamma V(s'), advantage-weighted Gaussian actor with
  cosine learning-rate decay, Polyak targets every update). Variants as for
  `td3bc`.
- `rebrac`: one ReBRAC update (batch 1024, 3x256 networks, critics
  Linear -> ReLU -> LayerNorm -> dropout 0.1 per hidden layer as uada's, the
  BC penalty in the actor's loss and in the critic's target, actor delay 2).
  Variants as for `td3bc`.
- `d3rlpy`: d3rlpy's own `TD3PlusBC`, `CQL`, `IQL` and `ReBRAC` `update` on the same
  batch shapes and network sizes, when d3rlpy is installed.

Each figure is the best of several timed blocks (the same statistic as
uada's rows: on a shared machine the least disturbed block is the closest to
what the code can do), with variants interleaved block by block so a burst
of load hits them alike.

Prints one JSON object: {"torch": version, "threads": n, PART: {"best": rate,
"variant": name, "unit": ..., "variants": {name: rate or "failed: why"}}}
plus flat keys `uada_t100_transitions_per_s`, `uada_t10_transitions_per_s`,
`td3bc_updates_per_s`, `cql_updates_per_s`, `bcq_updates_per_s`,
`bear_updates_per_s`, `iql_updates_per_s`, `rebrac_updates_per_s`,
`awac_updates_per_s`, `d3rlpy_td3bc_updates_per_s`, `d3rlpy_cql_updates_per_s`,
`d3rlpy_iql_updates_per_s`, `d3rlpy_rebrac_updates_per_s`, `d3rlpy_awac_updates_per_s`. Arguments name the parts to run (default: all
but `d3rlpy`; `uada:10` or `uada:100` for one T, `d3rlpy:iql` and the like
for one of d3rlpy's algorithms); `uada bench` runs each part right before and after its own
figure, so both see the machine in the same state. `UADA_TORCH_COMPILE=0`
skips the `torch.compile` variants. `UADA_REF_THREADS=N` runs on N of the
cores this process may use (its affinity and PyTorch's thread count; uada
bench's 1-thread rows), and `UADA_REF_VARIANT=NAME` times only that
variant where a part has it (the 1-thread rows time the variant fastest on
all threads). Exits 3 when torch is not installed.
"""
import copy
import json
import math
import os
import sys
import time

# Cores first, before torch sizes its pools.
if os.environ.get("UADA_REF_THREADS") and hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[: int(os.environ["UADA_REF_THREADS"])])

try:
    import torch
    import torch.nn as nn
    import torch.nn.functional as F
except ImportError:
    print(json.dumps({"skipped": "torch is not installed"}))
    sys.exit(3)

THREADS = int(os.environ.get("UADA_REF_THREADS") or os.environ.get("UADA_BENCH_THREADS") or os.cpu_count() or 1)
ONLY = os.environ.get("UADA_REF_VARIANT")
torch.set_num_threads(THREADS)
COMPILE = os.environ.get("UADA_TORCH_COMPILE", "1") != "0"
OD, AD, B = 17, 6, 256
GAMMA, TAU = 0.99, 0.005


def mlp(inp, hidden, out, p=0.0, layer_norm=False):
    layers, w = [], inp
    for h in hidden:
        layers += [nn.Linear(w, h), nn.ReLU()]
        if layer_norm:
            layers.append(nn.LayerNorm(h, eps=1e-6))
        if p > 0:
            layers.append(nn.Dropout(p))
        w = h
    layers.append(nn.Linear(w, out))
    return nn.Sequential(*layers)


def best_rates(variants, blocks, per_block, units):
    """{name: units per second of the best block, or "failed: why"}.

    Each variant is a callable `step(i)`; each gets two warm-up calls (where
    `torch.compile` compiles), then blocks of `per_block` calls, interleaved.
    With `UADA_REF_VARIANT` naming one of them, only that one runs."""
    if ONLY in variants:
        variants = {ONLY: variants[ONLY]}
    best, out = {}, {}
    for name, step in list(variants.items()):
        try:
            step(0)
            step(1)
            best[name] = math.inf
        except Exception as e:  # a variant this torch cannot run is reported, not fatal
            out[name] = f"failed: {type(e).__name__}: {str(e).splitlines()[0][:160] if str(e) else ''}"
    i = 2
    for _ in range(blocks):
        for name in best:
            t0 = time.perf_counter()
            for _ in range(per_block):
                variants[name](i)
                i += 1
            best[name] = min(best[name], (time.perf_counter() - t0) / per_block)
    for name, t in best.items():
        out[name] = units / t
    return out


def summary(rates, unit):
    ok = {k: v for k, v in rates.items() if isinstance(v, float)}
    name = max(ok, key=ok.get) if ok else None
    return {"best": ok.get(name), "variant": name, "unit": unit, "variants": rates}


def polyak_loop(pairs):
    with torch.no_grad():
        for net, tgt in pairs:
            for pp, tp in zip(net.parameters(), tgt.parameters()):
                tp.mul_(1 - TAU).add_(TAU * pp)


def polyak_foreach(pairs):
    src = [p for net, _ in pairs for p in net.parameters()]
    dst = [p for _, tgt in pairs for p in tgt.parameters()]
    with torch.no_grad():
        torch._foreach_lerp_(dst, src, TAU)


def adam(params, lr, how):
    if how == "fused":
        return torch.optim.Adam(params, lr=lr, fused=True)
    if how == "foreach":
        return torch.optim.Adam(params, lr=lr, foreach=True)
    return torch.optim.Adam(params, lr=lr, foreach=False)


def update_figures(out, name, make, blocks, ensemble):
    """Times `make(adam_how, polyak, ensemble=False, compiled=False)`'s
    update every way (Adam's loop, `foreach` or `fused`; Polyak by a loop or
    one `_foreach` call; with `ensemble`, the critics as one `bmm` ensemble;
    the networks through `torch.compile`) in blocks of two updates (the
    policy and targets of TD3+BC and ReBRAC move every second one), and
    records the summary under `name`."""
    variants = {
        "Adam loop, Polyak loop": make("loop", polyak_loop),
        "foreach Adam, _foreach Polyak": make("foreach", polyak_foreach),
        "fused Adam, _foreach Polyak": make("fused", polyak_foreach),
    }
    if ensemble:
        variants["bmm ensemble critics, fused Adam, _foreach Polyak"] = make("fused", polyak_foreach, ensemble=True)
    if COMPILE:
        variants["torch.compile networks, fused Adam, _foreach Polyak"] = make("fused", polyak_foreach, compiled=True)
    out[name] = summary(best_rates(variants, blocks, 2, 1.0), "updates/s")
    out[f"{name}_updates_per_s"] = out[name]["best"]


def batch():
    g = torch.Generator().manual_seed(0)
    s, a = torch.randn(B, OD, generator=g), torch.rand(B, AD, generator=g) * 2 - 1
    r, s2 = torch.randn(B, 1, generator=g), torch.randn(B, OD, generator=g)
    nd = torch.ones(B, 1)
    return s, a, r, s2, nd


# ---------------------------------------------------------------- UADA

def uada_part(out, only=None):
    torch.manual_seed(0)
    crit = [mlp(OD + AD, [256] * 3, 1, 0.1) for _ in range(3)]
    actor = nn.Sequential(mlp(OD, [256, 256], AD), nn.Tanh())
    s, a, r, s2, nd = batch()
    r, nd = r[:, 0], nd[:, 0]
    q1, q1t, q2t = crit

    def grad_step(eps):
        x = s.clone().requires_grad_(True)
        q1.eval()
        (-q1(torch.cat([x, a], 1))).sum().backward()
        return x.detach() + eps[:, None] * x.grad

    def eps_of(y):
        var = y.var(0, unbiased=False)
        return torch.clamp(1e-4 / torch.clamp(var, min=1e-2), 0, 1e-3)

    def stacked_y(t_passes):
        a2 = actor(s2)
        x = torch.cat([s2, a2], 1).repeat(t_passes, 1)
        q1t.train(); q2t.train()
        y = torch.minimum(q1t(x), q2t(x)).view(t_passes, -1)
        return r + GAMMA * nd * y

    def looped_y(t_passes):
        a2 = actor(s2)
        x = torch.cat([s2, a2], 1)
        q1t.train(); q2t.train()
        ys = [torch.minimum(q1t(x), q2t(x))[:, 0] for _ in range(t_passes)]
        return r + GAMMA * nd * torch.stack(ys)

    def once_y(t_passes, chunk=None):
        """The first layer (no dropout before it) once for all passes, the
        rest stacked; with `chunk`, a loop over chunks of that many stacked
        passes keeping running sums (less memory than all T at once)."""
        a2 = actor(s2)
        x = torch.cat([s2, a2], 1)
        q1t.train(); q2t.train()
        h1, h2 = q1t[1](q1t[0](x)), q2t[1](q2t[0](x))
        c = chunk or t_passes
        parts = []
        for _ in range(t_passes // c):
            y = torch.minimum(q1t[2:](h1.repeat(c, 1)), q2t[2:](h2.repeat(c, 1))).view(c, -1)
            parts.append(r + GAMMA * nd * y)
        return torch.cat(parts, 0)

    def vmapped_y(t_passes):
        """`torch.func.vmap` over the passes, each with its own dropout draws."""
        a2 = actor(s2)
        x = torch.cat([s2, a2], 1)
        q1t.train(); q2t.train()
        y = torch.func.vmap(lambda _k: torch.minimum(q1t(x), q2t(x))[:, 0], randomness="different")(torch.arange(t_passes))
        return r + GAMMA * nd * y

    compiled = torch.compile(stacked_y, dynamic=False) if COMPILE else None
    compiled_once = torch.compile(once_y, dynamic=False) if COMPILE else None
    compiled_tuned = torch.compile(once_y, dynamic=False, mode="max-autotune-no-cudagraphs") if COMPILE else None
    for t_passes, blocks in [(10, 30), (100, 8)]:
        if only is not None and t_passes != only:
            continue
        def variant(make, ctx):
            def step(_i):
                with ctx():
                    eps = eps_of(make(t_passes))
                return grad_step(eps)
            return step
        variants = {
            "stacked, no_grad": variant(stacked_y, torch.no_grad),
            "stacked, inference_mode": variant(stacked_y, torch.inference_mode),
            "looped, inference_mode": variant(looped_y, torch.inference_mode),
        }
        variants["stacked, first layer once, inference_mode"] = variant(once_y, torch.inference_mode)
        if t_passes >= 20:
            for c in (5, 10, 25):
                variants[f"chunks of {c} stacked, first layer once, inference_mode"] = variant(lambda t, c=c: once_y(t, c), torch.inference_mode)
        variants["torch.func.vmap over passes, no_grad"] = variant(vmapped_y, torch.no_grad)
        if compiled is not None:
            variants["stacked, torch.compile, no_grad"] = variant(compiled, torch.no_grad)
            variants["stacked, first layer once, torch.compile, no_grad"] = variant(compiled_once, torch.no_grad)
            variants["stacked, first layer once, torch.compile max-autotune-no-cudagraphs, no_grad"] = variant(compiled_tuned, torch.no_grad)
        key = f"uada_t{t_passes}"
        out[key] = summary(best_rates(variants, blocks, 1, B), "transitions/s")
        out[f"{key}_transitions_per_s"] = out[key]["best"]


# ---------------------------------------------------------------- TD3+BC

class Ensemble(nn.Module):
    """`n` MLPs evaluated as one: each layer is a batched matmul (the way
    CORL's ensemble critics are written)."""

    def __init__(self, n, inp, hidden, out, p):
        super().__init__()
        widths = [inp] + hidden + [out]
        self.w = nn.ParameterList()
        self.b = nn.ParameterList()
        for fi, fo in zip(widths[:-1], widths[1:]):
            bound = 1 / math.sqrt(fi)
            self.w.append(nn.Parameter(torch.empty(n, fi, fo).uniform_(-bound, bound)))
            self.b.append(nn.Parameter(torch.empty(n, 1, fo).uniform_(-bound, bound)))
        self.p = p

    def forward(self, x):  # x: (n, rows, inp) or (rows, inp)
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(len(self.w[0]), -1, -1)
        last = len(self.w) - 1
        for i, (w, b) in enumerate(zip(self.w, self.b)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = F.dropout(F.relu(x), self.p, self.training)
        return x  # (n, rows, out)


def td3bc_part(out):
    torch.manual_seed(0)
    s, a, r, s2, nd = batch()

    def make(opt_how, polyak, ensemble=False, compiled=False):
        pi = nn.Sequential(mlp(OD, [256, 256], AD), nn.Tanh())
        pit = copy.deepcopy(pi)
        if ensemble:
            qs = Ensemble(2, OD + AD, [256, 256], 1, 0.1)
            qst = copy.deepcopy(qs)
            crit_params = list(qs.parameters())
            pairs = [(qs, qst), (pi, pit)]
        else:
            q1, q2 = mlp(OD + AD, [256, 256], 1, 0.1), mlp(OD + AD, [256, 256], 1, 0.1)
            q1t, q2t = copy.deepcopy(q1), copy.deepcopy(q2)
            crit_params = list(q1.parameters()) + list(q2.parameters())
            pairs = [(q1, q1t), (q2, q2t), (pi, pit)]
        qopt = adam(crit_params, 3e-4, opt_how)
        popt = adam(pi.parameters(), 3e-4, opt_how)
        f_pi, f_pit = (torch.compile(pi), torch.compile(pit)) if compiled else (pi, pit)
        if not ensemble:
            f_q1, f_q2, f_q1t, f_q2t = (torch.compile(m) for m in (q1, q2, q1t, q2t)) if compiled else (q1, q2, q1t, q2t)

        def step(it):
            with torch.no_grad():
                noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
                a2 = (f_pit(s2) + noise).clamp(-1, 1)
                x2 = torch.cat([s2, a2], 1)
                if ensemble:
                    qst.eval()
                    tq = qst(x2).min(0).values
                else:
                    q1t.eval(); q2t.eval()
                    tq = torch.minimum(f_q1t(x2), f_q2t(x2))
                y = r + GAMMA * nd * tq
            x = torch.cat([s, a], 1)
            if ensemble:
                qs.train()
                loss = ((qs(x) - y.unsqueeze(0)) ** 2).mean(dim=(1, 2)).sum()
            else:
                q1.train(); q2.train()
                loss = F.mse_loss(f_q1(x), y) + F.mse_loss(f_q2(x), y)
            qopt.zero_grad(set_to_none=True); loss.backward(); qopt.step()
            if it % 2 == 0:
                p = f_pi(s)
                xp = torch.cat([s, p], 1)
                if ensemble:
                    qs.eval()
                    q = qs(xp)[0]
                else:
                    q1.eval()
                    q = f_q1(xp)
                lmbda = 2.5 / q.abs().mean().detach()
                ploss = -lmbda * q.mean() + F.mse_loss(p, a)
                popt.zero_grad(set_to_none=True); ploss.backward(); popt.step()
                polyak(pairs)
        return step

    update_figures(out, "td3bc", make, 40, ensemble=True)


# ---------------------------------------------------------------- IQL

class GaussianActor(nn.Module):
    """CORL's IQL policy: a tanh mean and a state-independent log sigma."""

    def __init__(self):
        super().__init__()
        self.net = mlp(OD, [256, 256], AD)
        self.log_std = nn.Parameter(torch.zeros(AD))

    def forward(self, x):
        return torch.tanh(self.net(x)), self.log_std.clamp(-20.0, 2.0)


def iql_part(out):
    """One IQL update as uada's bench learner runs it (CORL's settings;
    value network and twin critics with dropout 0.1): the expectile value
    loss on the target critics' min, critics on r + gamma V(s'), the
    advantage-weighted Gaussian NLL of the actor (exp(3 adv) clipped at
    100) with its cosine learning-rate decay, Polyak targets every update."""
    torch.manual_seed(0)
    s, a, r, s2, nd = batch()
    h = [256, 256]

    def make(opt_how, polyak, ensemble=False, compiled=False):
        pi, v = GaussianActor(), mlp(OD, h, 1, 0.1)
        if ensemble:
            qs = Ensemble(2, OD + AD, h, 1, 0.1)
            qst = copy.deepcopy(qs)
            crit_params, pairs = list(qs.parameters()), [(qs, qst)]
        else:
            q1, q2 = mlp(OD + AD, h, 1, 0.1), mlp(OD + AD, h, 1, 0.1)
            q1t, q2t = copy.deepcopy(q1), copy.deepcopy(q2)
            crit_params, pairs = list(q1.parameters()) + list(q2.parameters()), [(q1, q1t), (q2, q2t)]
        qopt, vopt, popt = adam(crit_params, 3e-4, opt_how), adam(v.parameters(), 3e-4, opt_how), adam(pi.parameters(), 3e-4, opt_how)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(popt, 1_000_000)
        f = (lambda m: torch.compile(m)) if compiled else (lambda m: m)
        f_pi, f_v = f(pi), f(v)
        if not ensemble:
            f_q1, f_q2, f_q1t, f_q2t = (f(m) for m in (q1, q2, q1t, q2t))

        def twin(x, target):
            if ensemble:
                net = qst if target else qs
                net.train(not target)
                return net(x)[:, :, 0]
            nets = (q1t, q2t) if target else (q1, q2)
            for m in nets:
                m.train(not target)
            fs = (f_q1t, f_q2t) if target else (f_q1, f_q2)
            return torch.stack([fs[0](x)[:, 0], fs[1](x)[:, 0]])

        def step(_it):
            x = torch.cat([s, a], 1)
            with torch.no_grad():
                q_hat = twin(x, True).min(0).values
                v.eval()
                next_v = f_v(s2)[:, 0]
            v.train()
            adv = q_hat - f_v(s)[:, 0]
            w_exp = torch.where(adv < 0, 0.3, 0.7)
            vloss = (w_exp * adv * adv).mean()
            vopt.zero_grad(set_to_none=True); vloss.backward(); vopt.step()
            y = r[:, 0] + GAMMA * nd[:, 0] * next_v
            qloss = ((twin(x, False) - y[None]) ** 2).mean(1).sum()
            qopt.zero_grad(set_to_none=True); qloss.backward(); qopt.step()
            weight = torch.exp(3.0 * adv.detach()).clamp(max=100.0)
            mu, ls = f_pi(s)
            nll = (0.5 * ((a - mu) / ls.exp()) ** 2 + ls + 0.5 * math.log(2 * math.pi)).sum(1)
            ploss = (weight * nll).mean()
            popt.zero_grad(set_to_none=True); ploss.backward(); popt.step(); sched.step()
            polyak(pairs)
        return step

    update_figures(out, "iql", make, 40, ensemble=True)


# ---------------------------------------------------------------- AWAC

class MeanGaussianActor(nn.Module):
    """CORL's AWAC policy: an unsquashed mean and a state-independent log sigma."""

    def __init__(self, hidden):
        super().__init__()
        self.net = mlp(OD, hidden, AD)
        self.log_std = nn.Parameter(torch.zeros(AD))

    def forward(self, x):
        return self.net(x), self.log_std.clamp(-20.0, 2.0)


def awac_part(out):
    """One AWAC update as uada's bench learner runs it (CORL's settings:
    256-256-256, critics with dropout 0.1): critics on r + gamma min Q'(s',
    a' ~ pi), then the actor's NLL weighted by exp((Q(s,a) - Q(s, a~pi)) / lambda)
    clipped at 100 through the updated critics, Polyak targets every update."""
    torch.manual_seed(0)
    s, a, r, s2, nd = batch()
    h = [256, 256, 256]
    lam = 1.0 / 3.0

    def make(opt_how, polyak, ensemble=False, compiled=False):
        pi = MeanGaussianActor(h)
        if ensemble:
            qs = Ensemble(2, OD + AD, h, 1, 0.1)
            qst = copy.deepcopy(qs)
            crit_params, pairs = list(qs.parameters()), [(qs, qst)]
        else:
            q1, q2 = mlp(OD + AD, h, 1, 0.1), mlp(OD + AD, h, 1, 0.1)
            q1t, q2t = copy.deepcopy(q1), copy.deepcopy(q2)
            crit_params, pairs = list(q1.parameters()) + list(q2.parameters()), [(q1, q1t), (q2, q2t)]
        qopt, popt = adam(crit_params, 3e-4, opt_how), adam(pi.parameters(), 3e-4, opt_how)
        f = (lambda m: torch.compile(m)) if compiled else (lambda m: m)
        f_pi = f(pi)
        if not ensemble:
            f_q1, f_q2, f_q1t, f_q2t = (f(m) for m in (q1, q2, q1t, q2t))

        def twin(x, target, train):
            if ensemble:
                net = qst if target else qs
                net.train(train)
                return net(x)[:, :, 0]
            nets = (q1t, q2t) if target else (q1, q2)
            for m in nets:
                m.train(train)
            fs = (f_q1t, f_q2t) if target else (f_q1, f_q2)
            return torch.stack([fs[0](x)[:, 0], fs[1](x)[:, 0]])

        def sample(x):
            mu, ls = f_pi(x)
            return (mu + ls.exp() * torch.randn_like(mu)).clamp(-1.0, 1.0)

        def step(_it):
            with torch.no_grad():
                a2 = sample(s2)
                y = r[:, 0] + GAMMA * nd[:, 0] * twin(torch.cat([s2, a2], 1), True, False).min(0).values
            qloss = ((twin(torch.cat([s, a], 1), False, True) - y[None]) ** 2).mean(1).sum()
            qopt.zero_grad(set_to_none=True); qloss.backward(); qopt.step()
            with torch.no_grad():
                v = twin(torch.cat([s, sample(s)], 1), False, False).min(0).values
                q = twin(torch.cat([s, a], 1), False, False).min(0).values
                weight = torch.exp((q - v) / lam).clamp(max=100.0)
            mu, ls = f_pi(s)
            nll = (0.5 * ((a - mu) / ls.exp()) ** 2 + ls + 0.5 * math.log(2 * math.pi)).sum(1)
            ploss = (weight * nll).mean()
            popt.zero_grad(set_to_none=True); ploss.backward(); popt.step()
            polyak(pairs)
        return step

    update_figures(out, "awac", make, 40, ensemble=True)


# ---------------------------------------------------------------- ReBRAC

RB, BETA1, BETA2 = 1024, 0.001, 0.01


def rebrac_part(out):
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    s, a = torch.randn(RB, OD, generator=g), torch.rand(RB, AD, generator=g) * 2 - 1
    r, s2 = torch.randn(RB, 1, generator=g), torch.randn(RB, OD, generator=g)
    a2_data, nd = torch.rand(RB, AD, generator=g) * 2 - 1, torch.ones(RB, 1)
    h = [256, 256, 256]

    def make(opt_how, polyak, compiled=False):
        pi = nn.Sequential(mlp(OD, h, AD), nn.Tanh())
        pit = copy.deepcopy(pi)
        q1, q2 = mlp(OD + AD, h, 1, 0.1, True), mlp(OD + AD, h, 1, 0.1, True)
        q1t, q2t = copy.deepcopy(q1), copy.deepcopy(q2)
        pairs = [(q1, q1t), (q2, q2t), (pi, pit)]
        qopt = adam(list(q1.parameters()) + list(q2.parameters()), 1e-3, opt_how)
        popt = adam(pi.parameters(), 1e-3, opt_how)
        f = (lambda m: torch.compile(m)) if compiled else (lambda m: m)
        f_pi, f_pit, f_q1, f_q2, f_q1t, f_q2t = (f(m) for m in (pi, pit, q1, q2, q1t, q2t))

        def step(it):
            with torch.no_grad():
                noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
                a2 = (f_pit(s2) + noise).clamp(-1, 1)
                x2 = torch.cat([s2, a2], 1)
                q1t.eval(); q2t.eval()
                tq = torch.minimum(f_q1t(x2), f_q2t(x2)) - BETA2 * ((a2 - a2_data) ** 2).sum(1, keepdim=True)
                y = r + GAMMA * nd * tq
            x = torch.cat([s, a], 1)
            q1.train(); q2.train()
            loss = F.mse_loss(f_q1(x), y) + F.mse_loss(f_q2(x), y)
            qopt.zero_grad(set_to_none=True); loss.backward(); qopt.step()
            if it % 2 == 0:
                p = f_pi(s)
                xp = torch.cat([s, p], 1)
                q1.eval(); q2.eval()
                q = torch.minimum(f_q1(xp), f_q2(xp))
                lmbda = 1.0 / q.abs().mean().detach()
                ploss = (BETA1 * ((p - a) ** 2).sum(1, keepdim=True) - lmbda * q).mean()
                popt.zero_grad(set_to_none=True); ploss.backward(); popt.step()
                polyak(pairs)
        return step

    update_figures(out, "rebrac", make, 10, ensemble=False)


# ---------------------------------------------------------------- CQL, BCQ, BEAR

def learner_figures(out, name, make, blocks):
    """Times `make(adam_how, polyak, target_ctx)`'s update both ways, in
    blocks of two updates, and records the summary under `name`."""
    variants = {
        "Adam loop, Polyak loop, no_grad": make("loop", polyak_loop, torch.no_grad),
        "fused Adam, _foreach Polyak": make("fused", polyak_foreach, torch.no_grad),
    }
    out[name] = summary(best_rates(variants, blocks, 2, 1.0), "updates/s")
    out[f"{name}_updates_per_s"] = out[name]["best"]


class TanhGaussian(nn.Module):
    def __init__(self, hidden):
        super().__init__()
        self.net = mlp(OD, hidden, 2 * AD)

    def forward(self, s, k=1):
        mu, log_std = self.net(s).chunk(2, -1)
        std = log_std.clamp(-20, 2).exp()
        if k > 1:
            mu, std = mu.repeat_interleave(k, 0), std.repeat_interleave(k, 0)
        u = mu + std * torch.randn_like(mu)
        act = torch.tanh(u)
        logp = (-0.5 * ((u - mu) / std) ** 2 - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - torch.log(1 - act ** 2 + 1e-6).sum(-1)
        return act, logp


def cql_part(out, k=10):
    torch.manual_seed(0)
    s, a, r, s2, nd = batch()
    log_u = -AD * math.log(2.0)

    def make(opt_how, polyak, ctx):
        pi = TanhGaussian([256] * 3)
        q1, q2 = mlp(OD + AD, [256] * 3, 1, 0.1), mlp(OD + AD, [256] * 3, 1, 0.1)
        q1t, q2t = copy.deepcopy(q1), copy.deepcopy(q2)
        log_alpha = torch.zeros(1, requires_grad=True)
        popt = adam(pi.parameters(), 1e-4, opt_how)
        qopt = adam(list(q1.parameters()) + list(q2.parameters()), 3e-4, opt_how)
        aopt = adam([log_alpha], 1e-4, opt_how)

        def step(_i):
            a_pi, logp = pi(s)
            q1.eval(); q2.eval()
            xq = torch.cat([s, a_pi], 1)
            q_new = torch.minimum(q1(xq), q2(xq))[:, 0]
            alpha_loss = -(log_alpha * (logp.detach() - AD)).mean()
            alpha = log_alpha.exp().detach()
            actor_loss = (alpha * logp - q_new).mean()
            aopt.zero_grad(set_to_none=True); alpha_loss.backward(); aopt.step()
            popt.zero_grad(set_to_none=True); actor_loss.backward(); popt.step()
            with ctx():
                a2, _ = pi(s2)
                x2 = torch.cat([s2, a2], 1)
                y = r + GAMMA * nd * torch.minimum(q1t(x2), q2t(x2))
                s_rep = s.repeat_interleave(k, 0)
                rand = torch.rand(B * k, AD) * 2 - 1
                a_cur, lp_cur = pi(s, k)
                a_nxt, lp_nxt = pi(s2, k)
                rows = torch.cat([torch.cat([s, a], 1), torch.cat([s_rep, rand], 1),
                                  torch.cat([s_rep, a_cur], 1), torch.cat([s_rep, a_nxt], 1)])
                dens = torch.cat([torch.full((B, k), log_u), lp_cur.view(B, k), lp_nxt.view(B, k)], 1)
            q1.train(); q2.train()
            loss = 0
            for q in (q1, q2):
                qa = q(rows)[:, 0]
                qd = qa[:B]
                loss = loss + F.mse_loss(qd[:, None], y)
                ood = torch.cat([qa[B:B + B * k].view(B, k), qa[B + B * k:B + 2 * B * k].view(B, k),
                                 qa[B + 2 * B * k:].view(B, k)], 1) - dens
                loss = loss + 10.0 * (torch.logsumexp(ood, 1).mean() - qd.mean())
            qopt.zero_grad(set_to_none=True); loss.backward(); qopt.step()
            polyak([(q1, q1t), (q2, q2t)])
        return step

    learner_figures(out, "cql", make, 6)


class Vae(nn.Module):
    def __init__(self):
        super().__init__()
        self.latent = 2 * AD
        self.enc = mlp(OD + AD, [750, 750], 2 * self.latent)
        self.dec = mlp(OD + self.latent, [750, 750], AD)

    def loss(self, s, a):
        mu, log_std = self.enc(torch.cat([s, a], 1)).chunk(2, -1)
        log_std = log_std.clamp(-4, 15)
        std = log_std.exp()
        z = mu + std * torch.randn_like(std)
        recon = torch.tanh(self.dec(torch.cat([s, z], 1)))
        kl = -0.5 * (1 + 2 * log_std - mu ** 2 - std ** 2).mean()
        return F.mse_loss(recon, a) + 0.5 * kl

    def sample(self, s):
        z = torch.randn(len(s), self.latent).clamp(-0.5, 0.5)
        return torch.tanh(self.dec(torch.cat([s, z], 1)))


def vae_step(vae, vopt, s, a):
    vl = vae.loss(s, a)
    vopt.zero_grad(set_to_none=True); vl.backward(); vopt.step()


def twin_td_step(q1, q2, qopt, x, y):
    """One step of both critics (dropout on) towards the target `y`."""
    q1.train(); q2.train()
    ql = F.mse_loss(q1(x), y) + F.mse_loss(q2(x), y)
    qopt.zero_grad(set_to_none=True); ql.backward(); qopt.step()


def soft_clipped(tq1, tq2, k, r, nd):
    tq = 0.75 * torch.minimum(tq1, tq2) + 0.25 * torch.maximum(tq1, tq2)
    return r + GAMMA * nd * tq.view(B, k).max(1, keepdim=True).values


def bcq_part(out, k=10, phi=0.05):
    torch.manual_seed(0)
    s, a, r, s2, nd = batch()

    def make(opt_how, polyak, ctx):
        vae = Vae()
        actor = mlp(OD + AD, [400, 300], AD)
        actor_t = copy.deepcopy(actor)
        q1, q2 = mlp(OD + AD, [400, 300], 1, 0.1), mlp(OD + AD, [400, 300], 1, 0.1)
        q1t, q2t = copy.deepcopy(q1), copy.deepcopy(q2)
        vopt = adam(vae.parameters(), 1e-3, opt_how)
        aopt = adam(actor.parameters(), 1e-3, opt_how)
        qopt = adam(list(q1.parameters()) + list(q2.parameters()), 1e-3, opt_how)

        def perturb(net, st, at):
            return (at + phi * torch.tanh(net(torch.cat([st, at], 1)))).clamp(-1, 1)

        def step(_i):
            vae_step(vae, vopt, s, a)
            with ctx():
                s2r = s2.repeat_interleave(k, 0)
                a2 = perturb(actor_t, s2r, vae.sample(s2r))
                x2 = torch.cat([s2r, a2], 1)
                y = soft_clipped(q1t(x2), q2t(x2), k, r, nd)
            twin_td_step(q1, q2, qopt, torch.cat([s, a], 1), y)
            with ctx():
                sampled = vae.sample(s)
            q1.eval()
            al = -q1(torch.cat([s, perturb(actor, s, sampled)], 1)).mean()
            aopt.zero_grad(set_to_none=True); al.backward(); aopt.step()
            polyak([(q1, q1t), (q2, q2t), (actor, actor_t)])
        return step

    learner_figures(out, "bcq", make, 8)


def laplacian_mmd(x, y, sigma=20.0):
    # x, y: (B, k, AD)
    def kern(u, v):
        return torch.exp(-(u[:, :, None, :] - v[:, None, :, :]).abs().sum(-1) / (2 * sigma)).mean((1, 2))
    return torch.sqrt(kern(x, x) + kern(y, y) - 2 * kern(x, y) + 1e-6)


def bear_part(out, k=10):
    torch.manual_seed(0)
    s, a, r, s2, nd = batch()

    def make(opt_how, polyak, ctx):
        vae = Vae()
        actor = TanhGaussian([400, 300])
        actor_t = copy.deepcopy(actor)
        q1, q2 = mlp(OD + AD, [400, 300], 1, 0.1), mlp(OD + AD, [400, 300], 1, 0.1)
        q1t, q2t = copy.deepcopy(q1), copy.deepcopy(q2)
        log_lagrange = torch.zeros(1, requires_grad=True)
        vopt = adam(vae.parameters(), 1e-3, opt_how)
        aopt = adam(actor.parameters(), 1e-4, opt_how)
        qopt = adam(list(q1.parameters()) + list(q2.parameters()), 3e-4, opt_how)
        lopt = adam([log_lagrange], 1e-3, opt_how)

        def step(_i):
            vae_step(vae, vopt, s, a)
            with ctx():
                s2r = s2.repeat_interleave(k, 0)
                a2, _ = actor_t(s2, k)
                x2 = torch.cat([s2r, a2], 1)
                y = soft_clipped(q1t(x2), q2t(x2), k, r, nd)
            twin_td_step(q1, q2, qopt, torch.cat([s, a], 1), y)
            with ctx():
                behaviour = vae.sample(s.repeat_interleave(k, 0)).view(B, k, AD)
            acts, _ = actor(s, k)
            mmd = laplacian_mmd(acts.view(B, k, AD), behaviour)
            q1.eval(); q2.eval()
            xq = torch.cat([s, acts.view(B, k, AD)[:, 0]], 1)
            qmin = torch.minimum(q1(xq), q2(xq))[:, 0]
            lag = log_lagrange.exp().detach()
            al = (-qmin + lag * mmd).mean()
            aopt.zero_grad(set_to_none=True); al.backward(); aopt.step()
            ll = -(log_lagrange.exp() * (mmd.detach().mean() - 0.05))
            lopt.zero_grad(set_to_none=True); ll.backward(); lopt.step()
            polyak([(q1, q1t), (q2, q2t), (actor, actor_t)])
        return step

    learner_figures(out, "bear", make, 8)


# ---------------------------------------------------------------- d3rlpy

def d3rlpy_part(out, only=None):
    try:
        import io, contextlib
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            import d3rlpy
            import numpy as np
    except ImportError:
        out["d3rlpy"] = "skipped: d3rlpy is not installed"
        return
    out["d3rlpy_version"] = d3rlpy.__version__
    rng = np.random.default_rng(0)
    f32 = np.float32
    def minibatch(n):
        return d3rlpy.dataset.TransitionMiniBatch(
            observations=rng.standard_normal((n, OD)).astype(f32),
            actions=rng.uniform(-1, 1, (n, AD)).astype(f32),
            rewards=rng.standard_normal((n, 1)).astype(f32),
            next_observations=rng.standard_normal((n, OD)).astype(f32),
            next_actions=rng.uniform(-1, 1, (n, AD)).astype(f32),
            terminals=np.zeros((n, 1), f32),
            intervals=np.ones((n, 1), f32),
            transitions=[],
        )
    mb, mb_rebrac = minibatch(B), minibatch(RB)
    enc = d3rlpy.models.VectorEncoderFactory
    algos = {
        "td3bc": d3rlpy.algos.TD3PlusBCConfig(
            batch_size=B,
            actor_encoder_factory=enc([256, 256]),
            critic_encoder_factory=enc([256, 256], dropout_rate=0.1),
        ),
        "cql": d3rlpy.algos.CQLConfig(
            batch_size=B,
            n_action_samples=10,
            actor_encoder_factory=enc([256, 256, 256]),
            critic_encoder_factory=enc([256, 256, 256], dropout_rate=0.1),
        ),
        "iql": d3rlpy.algos.IQLConfig(
            batch_size=B,
            expectile=0.7,
            weight_temp=3.0,
            max_weight=100.0,
            actor_encoder_factory=enc([256, 256]),
            critic_encoder_factory=enc([256, 256], dropout_rate=0.1),
            value_encoder_factory=enc([256, 256], dropout_rate=0.1),
        ),
        "rebrac": d3rlpy.algos.ReBRACConfig(
            batch_size=RB,
            actor_encoder_factory=enc([256, 256, 256]),
            critic_encoder_factory=enc([256, 256, 256], use_layer_norm=True, dropout_rate=0.1),
        ),
        "awac": d3rlpy.algos.AWACConfig(
            batch_size=B,
            lam=1.0 / 3.0,
            n_action_samples=1,
            actor_encoder_factory=enc([256, 256, 256]),
            critic_encoder_factory=enc([256, 256, 256], dropout_rate=0.1),
        ),
    }
    for name, cfg in algos.items():
        if only is not None and name != only:
            continue
        algo = cfg.create(device="cpu:0")
        algo.create_impl((OD,), AD)
        batch_of = mb_rebrac if name == "rebrac" else mb
        blocks = {"td3bc": 40, "cql": 6, "iql": 40, "rebrac": 10, "awac": 40}[name]
        rates = best_rates({"d3rlpy update": lambda _i, algo=algo, batch_of=batch_of: algo.update(batch_of)}, blocks, 2, 1.0)
        out[f"d3rlpy_{name}"] = summary(rates, "updates/s")
        out[f"d3rlpy_{name}_updates_per_s"] = out[f"d3rlpy_{name}"]["best"]


D3RLPY_ALGOS = ("td3bc", "cql", "iql", "rebrac", "awac")
PART_ARGS = {"uada": ("10", "100"), "d3rlpy": D3RLPY_ALGOS}
PARTS = {"uada": uada_part, "td3bc": td3bc_part, "cql": cql_part, "bcq": bcq_part, "bear": bear_part, "iql": iql_part, "rebrac": rebrac_part, "awac": awac_part, "d3rlpy": d3rlpy_part}


def main():
    out = {"torch": torch.__version__, "threads": THREADS}
    parts = sys.argv[1:] or ["uada", "td3bc", "cql", "bcq", "bear", "iql", "rebrac", "awac"]
    for p in parts:
        name, _, arg = p.partition(":")
        if name not in PARTS or (arg and arg not in PART_ARGS.get(name, ())):
            print(json.dumps({"error": f"unknown part {p!r}; expected one of {sorted(PARTS)} "
                              f"(uada:10, uada:100 for one T; d3rlpy:ALGO for one of {list(D3RLPY_ALGOS)})"}))
            sys.exit(2)
    for p in parts:
        name, _, arg = p.partition(":")
        if arg:
            PARTS[name](out, int(arg) if name == "uada" else arg)
        else:
            PARTS[name](out)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
