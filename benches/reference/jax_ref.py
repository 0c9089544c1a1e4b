"""JAX reference for `uada bench --reference PYTHON` (beside torch_ref.py).

Times on CPU the same work as uada's bench rows and torch_ref.py's parts,
each written in every reasonable way we know in JAX, every variant one
function compiled by XLA with `jax.jit`, and reports the fastest way with
the others:

- `uada`: one UADA augmentation of a 256-row batch (obs 17, act 6; 3x256
  ReLU critics with dropout 0.1 after each hidden layer; T stochastic passes
  of two target critics, the Eq. 3 variance, the Eq. 4 step and the input
  gradient of Q1), at T = 10 and T = 100. Variants: the T passes stacked
  into one matmul per layer, `vmap` over the passes, `lax.scan` over the
  passes (running sums, no T x 256 x 256 activations), `lax.scan` over
  chunks of 2, 5, 10, 20, 25 or 50 stacked passes (each size that splits T
  into two or more chunks); the first layer (no dropout precedes it)
  computed once for all passes or per pass; dropout masks as Bernoulli
  draws or as 16 random bits per element against a threshold (uada's
  rule), from threefry (JAX's default) or from XLA's RngBitGenerator
  (`rbg`, Philox on CPU).
- `td3bc`: one TD3+BC update (batch 256, 256-256 networks, CORL settings,
  critics with dropout 0.1 as uada's, optax Adam, Polyak averaging) over
  donated state. Variants: the actor's every-second-step update chosen
  inside one jitted function with `lax.cond`, or two jitted functions
  picked by parity in Python; the two critics as separate networks or as
  one `vmap`ped ensemble; threefry or `rbg` keys (uint16-bit masks).
- `cql`: one CQL update as torch_ref.py's (CORL's: SAC tanh-Gaussian policy,
  twin 3x256 critics with dropout 0.1, automatic α, the conservative term
  over 10 uniform, 10 π(s) and 10 π(s') actions): separate critics or a
  `vmap` ensemble; threefry or `rbg` keys.
- `iql`: one IQL update (CORL's settings, 256-256 networks, value network
  and critics with dropout 0.1 as uada's bench learner): the critics
  separate or a `vmap` ensemble; threefry or `rbg` keys.
- `awac`: one AWAC update (CORL's settings, 3x256 networks, critics with
  dropout 0.1 as uada's bench learner): separate critics or a `vmap`
  ensemble; threefry or `rbg` keys.
- `rebrac`: one ReBRAC update (batch 1024, 3x256 networks, critics
  Dense -> ReLU -> LayerNorm -> dropout 0.1 per hidden layer as uada's, BC
  penalties in the actor's loss and the critic's target, actor delay 2):
  `lax.cond` or two jits by parity; separate critics or a `vmap` ensemble;
  threefry or `rbg` keys.

Each figure is the best of several timed blocks (the statistic uada's rows
use), variants interleaved block by block, every call waited on with
`block_until_ready`; compilation happens in two warm-up calls outside the
timing. Threads: XLA's CPU client uses every core it is given;
`UADA_REF_THREADS=N` gives it N of the cores this process may use (its
affinity, set before jax loads; uada bench's 1-thread rows), and
`UADA_REF_VARIANT=NAME` times only that variant where a part has it (the
1-thread rows time the variant fastest on all threads).

Prints one JSON object: {"jax": version, "threads": n, PART: {"best": rate,
"variant": name, "unit": ..., "variants": {name: rate or "failed: why"}}}
plus flat keys `uada_t100_transitions_per_s`, `uada_t10_transitions_per_s`,
`td3bc_updates_per_s`, `iql_updates_per_s`, `rebrac_updates_per_s`, `awac_updates_per_s`. Arguments name the parts (default: all; `uada:10` or
`uada:100` for one T). Exits 3 when jax or optax is not installed.
"""
import json
import math
import os
import sys
import time

# Cores first, before XLA sizes its thread pool.
if os.environ.get("UADA_REF_THREADS") and hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[: int(os.environ["UADA_REF_THREADS"])])

try:
    import jax
    import jax.numpy as jnp
    import optax
    from jax import lax
except ImportError as e:
    print(json.dumps({"skipped": f"jax or optax is not installed ({e})"}))
    sys.exit(3)

OD, AD, B = 17, 6, 256
GAMMA, TAU, P = 0.99, 0.005, 0.1
THREADS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
ONLY = os.environ.get("UADA_REF_VARIANT")


def best_rates(variants, blocks, per_block, units):
    """{name: units per second of the best block, or "failed: why"}: each
    variant is a callable `step(i)` returning arrays to wait on, or a pair
    `(step, k)` for a step that does `k` times the work of one (k updates
    in one jitted call); two warm-up calls each (where XLA compiles), then
    interleaved timed blocks of `per_block` units of work. With
    `UADA_REF_VARIANT` naming one of them, only that one runs."""
    variants = {ONLY: variants[ONLY]} if ONLY in variants else dict(variants)
    best, out, per_call = {}, {}, {}
    for name, v in list(variants.items()):
        step, k = v if isinstance(v, tuple) else (v, 1)
        variants[name], per_call[name] = step, k
        try:
            jax.block_until_ready(step(0))
            jax.block_until_ready(step(1))
            best[name] = math.inf
        except Exception as e:  # a variant this jax cannot run is reported, not fatal
            out[name] = f"failed: {type(e).__name__}: {str(e).splitlines()[0][:160] if str(e) else ''}"
    i = 2
    for _ in range(blocks):
        for name in best:
            calls = max(1, per_block // per_call[name])
            t0 = time.perf_counter()
            for _ in range(calls):
                jax.block_until_ready(variants[name](i))
                i += 1
            best[name] = min(best[name], (time.perf_counter() - t0) / (calls * per_call[name]))
    for name, t in best.items():
        out[name] = units / t
    return out


def summary(rates, unit):
    ok = {k: v for k, v in rates.items() if isinstance(v, float)}
    name = max(ok, key=ok.get) if ok else None
    return {"best": ok.get(name), "variant": name, "unit": unit, "variants": rates}


def mlp_init(key, sizes):
    """torch.nn.Linear's initialisation: U(-1/sqrt(fan_in), 1/sqrt(fan_in))."""
    params = []
    for fi, fo in zip(sizes[:-1], sizes[1:]):
        key, kw, kb = jax.random.split(key, 3)
        bound = 1.0 / math.sqrt(fi)
        params.append((jax.random.uniform(kw, (fi, fo), jnp.float32, -bound, bound), jax.random.uniform(kb, (fo,), jnp.float32, -bound, bound)))
    return params


def dropout(key, x, bits=False):
    """Inverted dropout at rate P: a Bernoulli draw per element, or (`bits`)
    16 random bits per element compared with round(P * 65536), as uada's
    masks are made."""
    if bits:
        keep = jax.random.bits(key, x.shape, jnp.uint16) >= jnp.uint16(round(P * 65536))
    else:
        keep = jax.random.bernoulli(key, 1.0 - P, x.shape)
    return jnp.where(keep, x * (1.0 / (1.0 - P)), 0.0)


def mlp(params, x, key=None, start=0, bits=False):
    """ReLU MLP from layer `start`; with `key`, dropout after each hidden layer."""
    last = len(params) - 1
    for i in range(start, len(params)):
        w, b = params[i]
        x = x @ w + b
        if i < last:
            x = jax.nn.relu(x)
            if key is not None:
                x = dropout(jax.random.fold_in(key, i), x, bits)
    return x


def twin_critics(q, x, key, ensemble):
    """Both critics' values on x: (2, rows), the critics separate (a tuple) or
    a `vmap`ped ensemble (stacked); dropout with 16-bit masks from `key`."""
    if ensemble:
        if key is None:
            return jax.vmap(lambda p: mlp(p, x)[:, 0])(q)
        return jax.vmap(lambda p, k: mlp(p, x, k, bits=True)[:, 0])(q, jax.random.split(key, 2))
    if key is None:
        return jnp.stack([mlp(p, x)[:, 0] for p in q])
    k1, k2 = jax.random.split(key)
    return jnp.stack([mlp(q[0], x, k1, bits=True)[:, 0], mlp(q[1], x, k2, bits=True)[:, 0]])


def actor(params, s):
    return jnp.tanh(mlp(params, s))


def batch():
    g = jax.random.split(jax.random.key(0), 4)
    s, a = jax.random.normal(g[0], (B, OD)), jax.random.uniform(g[1], (B, AD)) * 2 - 1
    r, s2 = jax.random.normal(g[2], (B,)), jax.random.normal(g[3], (B, OD))
    return s, a, r, s2, jnp.ones((B,))


def make_key(impl, seed):
    return jax.random.key(seed, impl=impl)


LOOP = 10  # updates per jitted call in the `lax.fori_loop` variants
LOOP_IQL = LOOP_AWAC = LOOP
LOOP_CQL = 4  # a CQL update is 50x a TD3+BC one: fewer per call


def in_loop(update, k=LOOP):
    """`k` calls of `update(st, key)` in one jitted function, a
    `lax.fori_loop` over donated state: the way JAX training code runs its
    update loop (many updates per dispatch, as ReBRAC's authors' code
    does), so no Python sits between updates."""
    def f(st, key):
        return lax.fori_loop(0, k, lambda j, x: update(x, jax.random.fold_in(key, j)), st)
    return jax.jit(f, donate_argnums=0)


def delayed_pair(critic_step, actor_step):
    """Two updates of a learner whose actor and targets move every second
    step: critic and actor, then critic alone (no `lax.cond` needed)."""
    def pair(st, key):
        k0, k1 = jax.random.split(key)
        return critic_step(actor_step(critic_step(st, k0)), k1)
    return pair


def looped_step(f, st, base, out_key):
    """A variant's `step(i)` over state held in a dict, for `best_rates`."""
    state = {"st": st}

    def step(i):
        state["st"] = f(state["st"], jax.random.fold_in(base, i))
        return state["st"][out_key]
    return step


# ---------------------------------------------------------------- UADA

def uada_part(out, only=None):
    keys = jax.random.split(jax.random.key(0), 4)
    q1, q1t, q2t = (mlp_init(keys[i], [OD + AD, 256, 256, 256, 1]) for i in range(3))
    pi = mlp_init(keys[3], [OD, 256, 256, AD])
    s, a, r, s2, nd = batch()

    def finish(y_mean, y_var):
        eps = jnp.clip(1e-4 / jnp.maximum(y_var, 1e-2), 0.0, 1e-3)
        g = jax.grad(lambda x: -mlp(q1, jnp.concatenate([x, a], 1)).sum())(s)
        return s + eps[:, None] * g

    def target(x, k, bits):
        """min of the two target critics' stochastic passes on x (rows)."""
        k1, k2 = jax.random.split(k)
        return jnp.minimum(mlp(q1t, x, k1, bits=bits)[:, 0], mlp(q2t, x, k2, bits=bits)[:, 0])

    def target_from_first(h1, h2, k, bits):
        """The same from each critic's shared first-layer output (pre-dropout)."""
        k1, k2 = jax.random.split(k)
        d1 = dropout(jax.random.fold_in(k1, 0), h1, bits)
        d2 = dropout(jax.random.fold_in(k2, 0), h2, bits)
        return jnp.minimum(mlp(q1t, d1, k1, 1, bits)[:, 0], mlp(q2t, d2, k2, 1, bits)[:, 0])

    def first_layers(x):
        return tuple(jax.nn.relu(x @ p[0][0] + p[0][1]) for p in (q1t, q2t))

    def stacked(t, once, bits):
        def f(key):
            x = jnp.concatenate([s2, actor(pi, s2)], 1)
            ks = jax.random.split(key, 2)
            if once:
                h1, h2 = first_layers(x)
                h1, h2 = jnp.tile(h1, (t, 1)), jnp.tile(h2, (t, 1))
                q = target_from_first(h1, h2, ks[0], bits)
            else:
                q = target(jnp.tile(x, (t, 1)), ks[0], bits)
            y = r[None] + GAMMA * nd[None] * q.reshape(t, B)
            return finish(y.mean(0), y.var(0))
        return f

    def vmapped(t, once, bits):
        def f(key):
            x = jnp.concatenate([s2, actor(pi, s2)], 1)
            ks = jax.random.split(key, t)
            if once:
                h1, h2 = first_layers(x)
                q = jax.vmap(lambda k: target_from_first(h1, h2, k, bits))(ks)
            else:
                q = jax.vmap(lambda k: target(x, k, bits))(ks)
            y = r[None] + GAMMA * nd[None] * q
            return finish(y.mean(0), y.var(0))
        return f

    def scanned(t, once, chunk, bits):
        def f(key):
            x = jnp.concatenate([s2, actor(pi, s2)], 1)
            h = first_layers(x) if once else None
            def body(carry, k):
                sm, sq = carry
                if once:
                    h1, h2 = (jnp.tile(v, (chunk, 1)) for v in h)
                    q = target_from_first(h1, h2, k, bits)
                else:
                    q = target(jnp.tile(x, (chunk, 1)), k, bits)
                y = r[None] + GAMMA * nd[None] * q.reshape(chunk, B)
                return (sm + y.sum(0), sq + (y * y).sum(0)), None
            zero = jnp.zeros((B,))
            (sm, sq), _ = lax.scan(body, (zero, zero), jax.random.split(key, t // chunk))
            mean = sm / t
            return finish(mean, jnp.maximum(sq / t - mean * mean, 0.0))
        return f

    for t, blocks in [(10, 30), (100, 8)]:
        if only is not None and t != only:
            continue
        # (how, passes, first layer once, uint16-bit masks, PRNG)
        # chunked scans: every chunk size that splits T into 2 or more chunks
        chunks = [c for c in (2, 5, 10, 20, 25, 50) if t % c == 0 and t // c >= 2]
        plan = []
        for bits in (False, True):
            plan += [(how, True, bits, "threefry2x32") for how in ("stacked", "vmap", "lax.scan")]
            plan += [(f"lax.scan of {c} stacked", True, bits, "threefry2x32") for c in chunks]
        plan += [(how, False, True, "threefry2x32") for how in ("stacked", "vmap")]
        plan += [("stacked", True, True, "rbg"), ("vmap", True, False, "rbg")]
        variants = {}
        for how, once, bits, impl in plan:
            if how.startswith("lax.scan of "):
                fn = scanned(t, once, int(how.split()[2]), bits)
            else:
                fn = {
                    "stacked": lambda: stacked(t, once, bits),
                    "vmap": lambda: vmapped(t, once, bits),
                    "lax.scan": lambda: scanned(t, once, 1, bits),
                }[how]()
            name = ", ".join([
                how,
                "first layer once" if once else "first layer per pass",
                "uint16-bit masks" if bits else "Bernoulli masks",
                "threefry" if impl == "threefry2x32" else "rbg (Philox)",
            ])
            jf, base = jax.jit(fn), make_key(impl, 1)
            variants[name] = (lambda jf, base: lambda i: jf(jax.random.fold_in(base, i)))(jf, base)
        key = f"uada_t{t}"
        out[key] = summary(best_rates(variants, blocks, 1, B), "transitions/s")
        out[f"{key}_transitions_per_s"] = out[key]["best"]


# ---------------------------------------------------------------- TD3+BC

def td3bc_part(out):
    s, a, r, s2, nd = batch()
    opt = optax.adam(3e-4)

    def init(ensemble):
        ks = jax.random.split(jax.random.key(0), 3)
        pi = mlp_init(ks[0], [OD, 256, 256, AD])
        qs = [mlp_init(k, [OD + AD, 256, 256, 1]) for k in ks[1:]]
        q = jax.tree.map(lambda *x: jnp.stack(x), *qs) if ensemble else tuple(qs)
        copy = lambda tree: jax.tree.map(jnp.copy, tree)  # donated state: no buffer twice
        st = {"pi": pi, "pit": copy(pi), "q": q, "qt": copy(q)}
        st["qopt"] = opt.init(st["q"])
        st["popt"] = opt.init(st["pi"])
        return st

    def q1_of(q, x, ensemble):
        p = jax.tree.map(lambda v: v[0], q) if ensemble else q[0]
        return mlp(p, x)[:, 0]

    def critic_step(st, key, ensemble):
        kn, kd = jax.random.split(key)
        noise = jnp.clip(jax.random.normal(kn, a.shape) * 0.2, -0.5, 0.5)
        a2 = jnp.clip(actor(st["pit"], s2) + noise, -1.0, 1.0)
        tq = twin_critics(st["qt"], jnp.concatenate([s2, a2], 1), None, ensemble).min(0)
        y = lax.stop_gradient(r + GAMMA * nd * tq)
        x = jnp.concatenate([s, a], 1)
        loss = lambda q: ((twin_critics(q, x, kd, ensemble) - y[None]) ** 2).mean(1).sum()
        g = jax.grad(loss)(st["q"])
        upd, qopt = opt.update(g, st["qopt"], st["q"])
        return {**st, "q": optax.apply_updates(st["q"], upd), "qopt": qopt}

    def actor_step(st, ensemble):
        def loss(pi):
            p = actor(pi, s)
            q = q1_of(st["q"], jnp.concatenate([s, p], 1), ensemble)
            lmbda = 2.5 / lax.stop_gradient(jnp.abs(q).mean())
            return -lmbda * q.mean() + ((p - a) ** 2).mean()
        g = jax.grad(loss)(st["pi"])
        upd, popt = opt.update(g, st["popt"], st["pi"])
        pi = optax.apply_updates(st["pi"], upd)
        soft = lambda t, o: optax.incremental_update(o, t, TAU)
        return {**st, "pi": pi, "popt": popt, "pit": soft(st["pit"], pi), "qt": soft(st["qt"], st["q"])}

    def variants_for(ensemble, impl):
        tag = ("vmap ensemble critics" if ensemble else "two critics") + (", threefry" if impl == "threefry2x32" else ", rbg (Philox)")
        base = make_key(impl, 2)

        def with_cond(st, key, it):
            st = critic_step(st, key, ensemble)
            return lax.cond(it % 2 == 0, lambda x: actor_step(x, ensemble), lambda x: x, st)

        both = jax.jit(lambda st, key: actor_step(critic_step(st, key, ensemble), ensemble), donate_argnums=0)
        only = jax.jit(lambda st, key: critic_step(st, key, ensemble), donate_argnums=0)
        cond = jax.jit(with_cond, donate_argnums=0)
        state = {"cond": init(ensemble), "parity": init(ensemble)}

        def step_cond(i):
            state["cond"] = cond(state["cond"], jax.random.fold_in(base, i), i)
            return state["cond"]["q"]

        def step_parity(i):
            f = both if i % 2 == 0 else only
            state["parity"] = f(state["parity"], jax.random.fold_in(base, i))
            return state["parity"]["q"]

        pair = delayed_pair(lambda st, k: critic_step(st, k, ensemble), lambda st: actor_step(st, ensemble))
        found = {f"one jit, lax.cond, {tag}": step_cond, f"two jits by parity, {tag}": step_parity,
                 f"two updates per jit, {tag}": (looped_step(jax.jit(pair, donate_argnums=0), init(ensemble), base, "q"), 2)}
        if impl == "threefry2x32":
            found[f"lax.fori_loop of {LOOP} updates per jit, {tag}"] = (
                looped_step(in_loop(pair, LOOP // 2), init(ensemble), base, "q"), LOOP)
        return found

    variants = {}
    for ensemble in (False, True):
        for impl in ("threefry2x32", "rbg"):
            variants.update(variants_for(ensemble, impl))
    # blocks of 10 updates: the policy and targets move every second one
    out["td3bc"] = summary(best_rates(variants, 20, LOOP, 1.0), "updates/s")
    out["td3bc_updates_per_s"] = out["td3bc"]["best"]


# ---------------------------------------------------------------- IQL

def iql_part(out):
    """One IQL update as uada's (CORL's settings; value network and twin
    critics with dropout 0.1 as uada's bench learner has them): expectile
    value loss, critics on r + γV(s'), advantage-weighted Gaussian actor
    with a state-independent log σ and cosine learning-rate decay, Polyak
    targets every update. Variants: the critics separate or a `vmap`
    ensemble; threefry or `rbg` keys."""
    s, a, r, s2, nd = batch()
    sched = optax.cosine_decay_schedule(3e-4, 1_000_000)
    opt, aopt = optax.adam(3e-4), optax.adam(sched)

    def init(ensemble):
        ks = jax.random.split(jax.random.key(0), 4)
        pi = {"net": mlp_init(ks[0], [OD, 256, 256, AD]), "log_std": jnp.zeros((AD,))}
        qs = [mlp_init(k, [OD + AD, 256, 256, 1]) for k in ks[1:3]]
        q = jax.tree.map(lambda *x: jnp.stack(x), *qs) if ensemble else tuple(qs)
        v = mlp_init(ks[3], [OD, 256, 256, 1])
        st = {"pi": pi, "q": q, "qt": jax.tree.map(jnp.copy, q), "v": v}
        st.update(popt=aopt.init(pi), qopt=opt.init(q), vopt=opt.init(v))
        return st

    def update(st, key, ensemble):
        kv, kq = jax.random.split(key)
        x = jnp.concatenate([s, a], 1)
        q_hat = twin_critics(st["qt"], x, None, ensemble).min(0)
        next_v = mlp(st["v"], s2)[:, 0]

        def v_loss(v):
            u = q_hat - mlp(v, s, kv, bits=True)[:, 0]
            w = jnp.where(u < 0, 0.3, 0.7)
            return (w * u * u).mean(), u
        (_, adv), gv = jax.value_and_grad(v_loss, has_aux=True)(st["v"])
        upd, vopt = opt.update(gv, st["vopt"], st["v"])
        v = optax.apply_updates(st["v"], upd)
        y = r + GAMMA * nd * next_v
        gq = jax.grad(lambda q: ((twin_critics(q, x, kq, ensemble) - y[None]) ** 2).mean(1).sum())(st["q"])
        upd, qopt = opt.update(gq, st["qopt"], st["q"])
        q = optax.apply_updates(st["q"], upd)
        w = jnp.minimum(jnp.exp(3.0 * lax.stop_gradient(adv)), 100.0)

        def pi_loss(pi):
            mu = jnp.tanh(mlp(pi["net"], s))
            ls = jnp.clip(pi["log_std"], -20.0, 2.0)
            nll = (0.5 * ((a - mu) / jnp.exp(ls)) ** 2 + ls + 0.5 * math.log(2 * math.pi)).sum(1)
            return (w * nll).mean()
        gp = jax.grad(pi_loss)(st["pi"])
        upd, popt = aopt.update(gp, st["popt"], st["pi"])
        pi = optax.apply_updates(st["pi"], upd)
        qt = optax.incremental_update(q, st["qt"], TAU)
        return {"pi": pi, "q": q, "qt": qt, "v": v, "popt": popt, "qopt": qopt, "vopt": vopt}

    variants = {}
    for ensemble in (False, True):
        for impl in ("threefry2x32", "rbg"):
            tag = ("vmap ensemble critics" if ensemble else "two critics") + (", threefry" if impl == "threefry2x32" else ", rbg (Philox)")
            f = jax.jit(lambda st, key, e=ensemble: update(st, key, e), donate_argnums=0)
            state, base = {"st": init(ensemble)}, make_key(impl, 3)

            def step(i, f=f, state=state, base=base):
                state["st"] = f(state["st"], jax.random.fold_in(base, i))
                return state["st"]["q"]
            variants[f"one jit, {tag}"] = step
            if impl == "threefry2x32":
                loop = in_loop(lambda st, key, e=ensemble: update(st, key, e), LOOP_IQL)
                variants[f"lax.fori_loop of {LOOP_IQL} updates per jit, {tag}"] = (
                    looped_step(loop, init(ensemble), make_key(impl, 3), "q"), LOOP_IQL)
    out["iql"] = summary(best_rates(variants, 40, LOOP_IQL, 1.0), "updates/s")
    out["iql_updates_per_s"] = out["iql"]["best"]


# ---------------------------------------------------------------- AWAC

def awac_part(out):
    """One AWAC update as uada's (CORL's settings: 3x256 networks, critics
    with dropout 0.1 as uada's bench learner has them): critics on
    r + γ min Q'(s', a' ~ π), then the actor's Gaussian NLL weighted by
    exp((Q(s, a) − Q(s, ã ~ π)) / λ) clipped at 100 through the updated
    critics, Polyak targets every update. Variants: the critics separate
    or a `vmap` ensemble; threefry or `rbg` keys."""
    s, a, r, s2, nd = batch()
    opt = optax.adam(3e-4)
    lam = 1.0 / 3.0
    h = [256, 256, 256]

    def init(ensemble):
        ks = jax.random.split(jax.random.key(0), 3)
        pi = {"net": mlp_init(ks[0], [OD, *h, AD]), "log_std": jnp.zeros((AD,))}
        qs = [mlp_init(k, [OD + AD, *h, 1]) for k in ks[1:3]]
        q = jax.tree.map(lambda *x: jnp.stack(x), *qs) if ensemble else tuple(qs)
        st = {"pi": pi, "q": q, "qt": jax.tree.map(jnp.copy, q)}
        st.update(popt=opt.init(pi), qopt=opt.init(q))
        return st

    def sample(pi, x, key):
        mu = mlp(pi["net"], x)
        ls = jnp.clip(pi["log_std"], -20.0, 2.0)
        return jnp.clip(mu + jnp.exp(ls) * jax.random.normal(key, mu.shape), -1.0, 1.0)

    def update(st, key, ensemble):
        k2, kq, k1 = jax.random.split(key, 3)
        a2 = sample(st["pi"], s2, k2)
        y = r + GAMMA * nd * twin_critics(st["qt"], jnp.concatenate([s2, a2], 1), None, ensemble).min(0)
        x = jnp.concatenate([s, a], 1)
        gq = jax.grad(lambda q: ((twin_critics(q, x, kq, ensemble) - y[None]) ** 2).mean(1).sum())(st["q"])
        upd, qopt = opt.update(gq, st["qopt"], st["q"])
        q = optax.apply_updates(st["q"], upd)
        v = twin_critics(q, jnp.concatenate([s, sample(st["pi"], s, k1)], 1), None, ensemble).min(0)
        adv = twin_critics(q, x, None, ensemble).min(0) - v
        w = jnp.minimum(jnp.exp(lax.stop_gradient(adv) / lam), 100.0)

        def pi_loss(pi):
            mu = mlp(pi["net"], s)
            ls = jnp.clip(pi["log_std"], -20.0, 2.0)
            nll = (0.5 * ((a - mu) / jnp.exp(ls)) ** 2 + ls + 0.5 * math.log(2 * math.pi)).sum(1)
            return (w * nll).mean()
        gp = jax.grad(pi_loss)(st["pi"])
        upd, popt = opt.update(gp, st["popt"], st["pi"])
        pi = optax.apply_updates(st["pi"], upd)
        qt = optax.incremental_update(q, st["qt"], TAU)
        return {"pi": pi, "q": q, "qt": qt, "popt": popt, "qopt": qopt}

    variants = {}
    for ensemble in (False, True):
        for impl in ("threefry2x32", "rbg"):
            tag = ("vmap ensemble critics" if ensemble else "two critics") + (", threefry" if impl == "threefry2x32" else ", rbg (Philox)")
            f = jax.jit(lambda st, key, e=ensemble: update(st, key, e), donate_argnums=0)
            state, base = {"st": init(ensemble)}, make_key(impl, 5)

            def step(i, f=f, state=state, base=base):
                state["st"] = f(state["st"], jax.random.fold_in(base, i))
                return state["st"]["q"]
            variants[f"one jit, {tag}"] = step
            if impl == "threefry2x32":
                loop = in_loop(lambda st, key, e=ensemble: update(st, key, e), LOOP_AWAC)
                variants[f"lax.fori_loop of {LOOP_AWAC} updates per jit, {tag}"] = (
                    looped_step(loop, init(ensemble), make_key(impl, 5), "q"), LOOP_AWAC)
    out["awac"] = summary(best_rates(variants, 40, LOOP_AWAC, 1.0), "updates/s")
    out["awac_updates_per_s"] = out["awac"]["best"]


# ---------------------------------------------------------------- CQL

def cql_part(out, k=10):
    """CORL's CQL update as torch_ref.py's `cql` (and uada's): SAC tanh-Gaussian
    policy and twin critics of 3 × 256 (critics with dropout 0.1 in their own
    loss, none in the actor's), automatic entropy α, targets without the
    entropy term, the conservative term over 10 uniform, 10 π(s) and 10 π(s')
    actions with their log densities, weight 10, Polyak targets every
    update. Variants: the critics separate or a `vmap` ensemble; threefry or
    `rbg` keys; all in one jitted update over donated state."""
    s, a, r, s2, nd = batch()
    popt, qopt, aopt = optax.adam(1e-4), optax.adam(3e-4), optax.adam(1e-4)
    log_u = -AD * math.log(2.0)
    h = [256, 256, 256]

    def init(ensemble):
        ks = jax.random.split(jax.random.key(0), 3)
        pi = mlp_init(ks[0], [OD, *h, 2 * AD])
        qs = [mlp_init(kk, [OD + AD, *h, 1]) for kk in ks[1:]]
        q = jax.tree.map(lambda *x: jnp.stack(x), *qs) if ensemble else tuple(qs)
        st = {"pi": pi, "q": q, "qt": jax.tree.map(jnp.copy, q), "log_alpha": jnp.zeros(())}
        st.update(popt=popt.init(pi), qopt=qopt.init(q), aopt=aopt.init(st["log_alpha"]))
        return st

    def policy(pi, x, key, reps=1):
        mu, log_std = jnp.split(mlp(pi, x), 2, axis=-1)
        std = jnp.exp(jnp.clip(log_std, -20.0, 2.0))
        if reps > 1:
            mu, std = jnp.repeat(mu, reps, 0), jnp.repeat(std, reps, 0)
        u = mu + std * jax.random.normal(key, mu.shape)
        act = jnp.tanh(u)
        logp = (-0.5 * ((u - mu) / std) ** 2 - jnp.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)
        return act, logp - jnp.log(1 - act ** 2 + 1e-6).sum(-1)

    def update(st, key, ensemble):
        kp, kt, kc, kn, kr, kd = jax.random.split(key, 6)
        alpha = jnp.exp(st["log_alpha"])

        def pi_loss(pi):
            act, logp = policy(pi, s, kp)
            q_new = twin_critics(st["q"], jnp.concatenate([s, act], 1), None, ensemble).min(0)
            return (lax.stop_gradient(alpha) * logp - q_new).mean(), logp
        (_, logp), gp = jax.value_and_grad(pi_loss, has_aux=True)(st["pi"])
        ga = jax.grad(lambda la: -(la * (lax.stop_gradient(logp) - AD)).mean())(st["log_alpha"])
        upd, aopt_st = aopt.update(ga, st["aopt"], st["log_alpha"])
        log_alpha = optax.apply_updates(st["log_alpha"], upd)
        upd, popt_st = popt.update(gp, st["popt"], st["pi"])
        pi = optax.apply_updates(st["pi"], upd)
        # the critic step sees the policy after its step, as torch_ref.py's does
        a2, _ = policy(pi, s2, kt)
        y = lax.stop_gradient(r + GAMMA * nd * twin_critics(st["qt"], jnp.concatenate([s2, a2], 1), None, ensemble).min(0))
        s_rep = jnp.repeat(s, k, 0)
        rand = jax.random.uniform(kr, (B * k, AD), minval=-1.0, maxval=1.0)
        a_cur, lp_cur = policy(pi, s, kc, k)
        a_nxt, lp_nxt = policy(pi, s2, kn, k)
        rows = lax.stop_gradient(jnp.concatenate([jnp.concatenate([s, a], 1), jnp.concatenate([s_rep, rand], 1),
                                                  jnp.concatenate([s_rep, a_cur], 1), jnp.concatenate([s_rep, a_nxt], 1)]))
        dens = lax.stop_gradient(jnp.concatenate([jnp.full((B, k), log_u), lp_cur.reshape(B, k), lp_nxt.reshape(B, k)], 1))

        def q_loss(q):
            qa = twin_critics(q, rows, kd, ensemble)
            qd = qa[:, :B]
            # (critic, kind, state, sample) -> (critic, state, kind × sample), as `dens`
            ood = qa[:, B:].reshape(2, 3, B, k).transpose(0, 2, 1, 3).reshape(2, B, 3 * k) - dens[None]
            return (((qd - y[None]) ** 2).mean(1) + 10.0 * (jax.nn.logsumexp(ood, 2).mean(1) - qd.mean(1))).sum()
        gq = jax.grad(q_loss)(st["q"])
        upd, qopt_st = qopt.update(gq, st["qopt"], st["q"])
        q = optax.apply_updates(st["q"], upd)
        qt = optax.incremental_update(q, st["qt"], TAU)
        return {"pi": pi, "q": q, "qt": qt, "log_alpha": log_alpha, "popt": popt_st, "qopt": qopt_st, "aopt": aopt_st}

    variants = {}
    for ensemble in (False, True):
        for impl in ("threefry2x32", "rbg"):
            tag = ("vmap ensemble critics" if ensemble else "two critics") + (", threefry" if impl == "threefry2x32" else ", rbg (Philox)")
            f = jax.jit(lambda st, key, e=ensemble: update(st, key, e), donate_argnums=0)
            state, base = {"st": init(ensemble)}, make_key(impl, 5)

            def step(i, f=f, state=state, base=base):
                state["st"] = f(state["st"], jax.random.fold_in(base, i))
                return state["st"]["q"]
            variants[f"one jit, {tag}"] = step
            if impl == "threefry2x32":
                loop = in_loop(lambda st, key, e=ensemble: update(st, key, e), LOOP_CQL)
                variants[f"lax.fori_loop of {LOOP_CQL} updates per jit, {tag}"] = (
                    looped_step(loop, init(ensemble), make_key(impl, 5), "q"), LOOP_CQL)
    out["cql"] = summary(best_rates(variants, 6, LOOP_CQL, 1.0), "updates/s")
    out["cql_updates_per_s"] = out["cql"]["best"]


# ---------------------------------------------------------------- ReBRAC

def rebrac_part(out):
    rb, beta1, beta2 = 1024, 0.001, 0.01
    k = jax.random.split(jax.random.key(7), 5)
    s, s2 = jax.random.normal(k[0], (rb, OD)), jax.random.normal(k[1], (rb, OD))
    a, a2_data = jax.random.uniform(k[2], (rb, AD), minval=-1, maxval=1), jax.random.uniform(k[3], (rb, AD), minval=-1, maxval=1)
    r, nd = jax.random.normal(k[4], (rb,)), jnp.ones((rb,))
    opt = optax.adam(1e-3)
    h = [256, 256, 256]

    def critic_init(key):
        return {"dense": mlp_init(key, [OD + AD, *h, 1]), "ln": [(jnp.ones((w,)), jnp.zeros((w,))) for w in h]}

    def critic(p, x, key=None):
        last = len(p["dense"]) - 1
        for i, (w, b) in enumerate(p["dense"]):
            x = x @ w + b
            if i < last:
                x = jax.nn.relu(x)
                g, bb = p["ln"][i]
                mu = x.mean(-1, keepdims=True)
                x = (x - mu) * lax.rsqrt(((x - mu) ** 2).mean(-1, keepdims=True) + 1e-6) * g + bb
                if key is not None:
                    x = dropout(jax.random.fold_in(key, i), x, True)
        return x[:, 0]

    def init(ensemble):
        ks = jax.random.split(jax.random.key(0), 3)
        pi = mlp_init(ks[0], [OD, *h, AD])
        qs = [critic_init(kk) for kk in ks[1:]]
        q = jax.tree.map(lambda *x: jnp.stack(x), *qs) if ensemble else tuple(qs)
        st = {"pi": pi, "pit": jax.tree.map(jnp.copy, pi), "q": q, "qt": jax.tree.map(jnp.copy, q)}
        st.update(qopt=opt.init(st["q"]), popt=opt.init(st["pi"]))
        return st

    def critics(q, x, key, ensemble):
        if ensemble:
            if key is None:
                return jax.vmap(lambda p: critic(p, x))(q)
            return jax.vmap(lambda p, kk: critic(p, x, kk))(q, jax.random.split(key, 2))
        if key is None:
            return jnp.stack([critic(p, x) for p in q])
        k1, k2 = jax.random.split(key)
        return jnp.stack([critic(q[0], x, k1), critic(q[1], x, k2)])

    def critic_step(st, key, ensemble):
        kn, kd = jax.random.split(key)
        noise = jnp.clip(jax.random.normal(kn, a.shape) * 0.2, -0.5, 0.5)
        a2 = jnp.clip(actor(st["pit"], s2) + noise, -1.0, 1.0)
        tq = critics(st["qt"], jnp.concatenate([s2, a2], 1), None, ensemble).min(0) - beta2 * ((a2 - a2_data) ** 2).sum(1)
        y = lax.stop_gradient(r + GAMMA * nd * tq)
        x = jnp.concatenate([s, a], 1)
        g = jax.grad(lambda q: ((critics(q, x, kd, ensemble) - y[None]) ** 2).mean(1).sum())(st["q"])
        upd, qopt = opt.update(g, st["qopt"], st["q"])
        return {**st, "q": optax.apply_updates(st["q"], upd), "qopt": qopt}

    def actor_step(st, ensemble):
        def loss(pi):
            p = actor(pi, s)
            q = critics(st["q"], jnp.concatenate([s, p], 1), None, ensemble).min(0)
            lmbda = 1.0 / lax.stop_gradient(jnp.abs(q).mean())
            return (beta1 * ((p - a) ** 2).sum(1) - lmbda * q).mean()
        g = jax.grad(loss)(st["pi"])
        upd, popt = opt.update(g, st["popt"], st["pi"])
        pi = optax.apply_updates(st["pi"], upd)
        soft = lambda t, o: optax.incremental_update(o, t, TAU)
        return {**st, "pi": pi, "popt": popt, "pit": soft(st["pit"], pi), "qt": soft(st["qt"], st["q"])}

    variants = {}
    for ensemble, impl, how in [(False, "threefry2x32", "cond"), (False, "threefry2x32", "parity"), (True, "threefry2x32", "cond"),
                                (True, "threefry2x32", "parity"), (True, "rbg", "parity")]:
        tag = ("vmap ensemble critics" if ensemble else "two critics") + (", threefry" if impl == "threefry2x32" else ", rbg (Philox)")
        base, state = make_key(impl, 4), {"st": init(ensemble)}
        if how == "cond":
            f = jax.jit(lambda st, key, it, e=ensemble: lax.cond(it % 2 == 0, lambda x: actor_step(x, e), lambda x: x, critic_step(st, key, e)),
                        donate_argnums=0)

            def step(i, f=f, state=state, base=base):
                state["st"] = f(state["st"], jax.random.fold_in(base, i), i)
                return state["st"]["q"]
            variants[f"one jit, lax.cond, {tag}"] = step
        else:
            both = jax.jit(lambda st, key, e=ensemble: actor_step(critic_step(st, key, e), e), donate_argnums=0)
            only = jax.jit(lambda st, key, e=ensemble: critic_step(st, key, e), donate_argnums=0)

            def step(i, both=both, only=only, state=state, base=base):
                state["st"] = (both if i % 2 == 0 else only)(state["st"], jax.random.fold_in(base, i))
                return state["st"]["q"]
            variants[f"two jits by parity, {tag}"] = step
        if impl == "threefry2x32" and how == "parity":
            pair = delayed_pair(lambda st, key, e=ensemble: critic_step(st, key, e), lambda st, e=ensemble: actor_step(st, e))
            variants[f"lax.fori_loop of 4 updates per jit, {tag}"] = (looped_step(in_loop(pair, 2), init(ensemble), base, "q"), 4)
    out["rebrac"] = summary(best_rates(variants, 10, 4, 1.0), "updates/s")
    out["rebrac_updates_per_s"] = out["rebrac"]["best"]


# ---------------------------------------------------------------- every-batch step

def every_batch_part(out, env):
    """The grids' every-batch UADA step as uada bench's row runs it, fused
    into jitted JAX: draw 256 rows from a buffer of 100,000 originals and
    an augmented region as large, one TD3+BC update (256-256 networks,
    critics with dropout 0.1, the actor and targets every second step),
    then UADA on the same rows through the updated target critics (T = 20
    passes over the TD target, a `lax.scan` over chunks of 5 passes with
    the first layer once, relative λ = 1e-2 as the median ε, floor 1e-2,
    ε ≤ 1e-2, the step along the input gradient of Q1) and the records
    written into the augmented region's ring. Variants: one jit a step with
    `lax.cond` for the delayed actor, two steps a jit, and a
    `lax.fori_loop` of 10 steps a jit."""
    od, ad = {"hopper": (11, 3), "halfcheetah": (17, 6)}[env]
    n, t, chunk = 100_000, 20, 5
    opt = optax.adam(3e-4)
    g = jax.random.split(jax.random.key(9), 5)
    buf = {"s": jax.random.normal(g[0], (2 * n, od)), "a": jax.random.uniform(g[1], (2 * n, ad), minval=-1, maxval=1),
           "r": jax.random.normal(g[2], (2 * n,)), "s2": jax.random.normal(g[3], (2 * n, od)), "nd": jnp.ones((2 * n,))}

    def init():
        ks = jax.random.split(jax.random.key(0), 3)
        pi = mlp_init(ks[0], [od, 256, 256, ad])
        q = tuple(mlp_init(k, [od + ad, 256, 256, 1]) for k in ks[1:])
        copy = lambda tree: jax.tree.map(jnp.copy, tree)
        st = {"pi": pi, "pit": copy(pi), "q": q, "qt": copy(q), "buf": copy(buf), "head": jnp.zeros((), jnp.int32)}
        st.update(qopt=opt.init(q), popt=opt.init(pi))
        return st

    def step(st, key, it):
        kb, kn, kd, ku = jax.random.split(key, 4)
        idx = jax.random.randint(kb, (B,), 0, 2 * n)
        s, a, r, s2, nd = (st["buf"][k][idx] for k in ("s", "a", "r", "s2", "nd"))
        # TD3+BC: the critics every step, the actor and targets every second
        noise = jnp.clip(jax.random.normal(kn, a.shape) * 0.2, -0.5, 0.5)
        a2 = jnp.clip(actor(st["pit"], s2) + noise, -1.0, 1.0)
        y = lax.stop_gradient(r + GAMMA * nd * twin_critics(st["qt"], jnp.concatenate([s2, a2], 1), None, False).min(0))
        x = jnp.concatenate([s, a], 1)
        gq = jax.grad(lambda q: ((twin_critics(q, x, kd, False) - y[None]) ** 2).mean(1).sum())(st["q"])
        upd, qopt = opt.update(gq, st["qopt"], st["q"])
        st = {**st, "q": optax.apply_updates(st["q"], upd), "qopt": qopt}

        def actor_step(st):
            def loss(pi):
                p = actor(pi, s)
                q = mlp(st["q"][0], jnp.concatenate([s, p], 1))[:, 0]
                return -2.5 / lax.stop_gradient(jnp.abs(q).mean()) * q.mean() + ((p - a) ** 2).mean()
            upd, popt = opt.update(jax.grad(loss)(st["pi"]), st["popt"], st["pi"])
            pi = optax.apply_updates(st["pi"], upd)
            soft = lambda tt, o: optax.incremental_update(o, tt, TAU)
            return {**st, "pi": pi, "popt": popt, "pit": soft(st["pit"], pi), "qt": soft(st["qt"], st["q"])}
        st = lax.cond(it % 2 == 0, actor_step, lambda x: x, st)
        # UADA on the batch's rows through the snapshot (the updated targets)
        qt1, qt2 = st["qt"]
        xn = jnp.concatenate([s2, actor(st["pit"], s2)], 1)
        h1, h2 = (jax.nn.relu(xn @ p[0][0] + p[0][1]) for p in (qt1, qt2))

        def body(carry, k):
            sm, sq = carry
            k1, k2 = jax.random.split(k)
            d1 = dropout(jax.random.fold_in(k1, 0), jnp.tile(h1, (chunk, 1)), True)
            d2 = dropout(jax.random.fold_in(k2, 0), jnp.tile(h2, (chunk, 1)), True)
            q = jnp.minimum(mlp(qt1, d1, k1, 1, True)[:, 0], mlp(qt2, d2, k2, 1, True)[:, 0])
            yy = r[None] + GAMMA * nd[None] * q.reshape(chunk, B)
            return (sm + yy.sum(0), sq + (yy * yy).sum(0)), None
        zero = jnp.zeros((B,))
        (sm, sq), _ = lax.scan(body, (zero, zero), jax.random.split(ku, t // chunk))
        mean = sm / t
        v = jnp.maximum(jnp.maximum(sq / t - mean * mean, 0.0), 1e-2)
        lam = 1e-2 * jnp.sort(v)[::-1][(B - 1) // 2]
        eps = jnp.clip(lam / v, 0.0, 1e-2)
        grad = jax.grad(lambda z: mlp(st["q"][0], jnp.concatenate([z, a], 1)).sum())(s)
        new_s = s + eps[:, None] * grad
        at = n + (st["head"] + jnp.arange(B)) % n
        b = st["buf"]
        b = {**b, "s": b["s"].at[at].set(new_s), "a": b["a"].at[at].set(a), "r": b["r"].at[at].set(r),
             "s2": b["s2"].at[at].set(s2), "nd": b["nd"].at[at].set(nd)}
        return {**st, "buf": b, "head": (st["head"] + B) % n}

    base = make_key("threefry2x32", 6)
    one = jax.jit(step, donate_argnums=0)
    two = jax.jit(lambda st, key, it: step(step(st, jax.random.fold_in(key, 0), it), jax.random.fold_in(key, 1), it + 1), donate_argnums=0)
    ten = jax.jit(lambda st, key, it: lax.fori_loop(0, 10, lambda j, x: step(x, jax.random.fold_in(key, j), it + j), st), donate_argnums=0)

    def variant(f, k):
        state = {"st": init()}

        def run(i):
            state["st"] = f(state["st"], jax.random.fold_in(base, i), jnp.int32(i * k))
            return state["st"]["q"]
        return (run, k)
    variants = {"one jit a step, lax.cond": variant(one, 1), "two steps a jit": variant(two, 2),
                "lax.fori_loop of 10 steps a jit": variant(ten, 10)}
    key = f"every_batch_{env}"
    out[key] = summary(best_rates(variants, 6, 10, 1.0), "steps/s")
    out[f"{key}_steps_per_s"] = out[key]["best"]


PARTS = {"every_batch": every_batch_part, "uada": uada_part, "td3bc": td3bc_part, "cql": cql_part, "iql": iql_part, "rebrac": rebrac_part, "awac": awac_part}


def main():
    out = {"jax": jax.__version__, "threads": THREADS}
    parts = sys.argv[1:] or ["uada", "td3bc", "cql", "iql", "rebrac"]
    for p in parts:
        name, _, arg = p.partition(":")
        ok_arg = not arg or (name == "uada" and arg in ("10", "100")) or (name == "every_batch" and arg in ("hopper", "halfcheetah"))
        if name not in PARTS or not ok_arg or (name == "every_batch" and not arg):
            print(json.dumps({"error": f"unknown part {p!r}; expected one of {sorted(PARTS)} (uada:10, uada:100 for one T; "
                                       "every_batch:hopper or every_batch:halfcheetah)"}))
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
