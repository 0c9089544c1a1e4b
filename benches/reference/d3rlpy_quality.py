"""d3rlpy's TD3+BC, CQL, IQL or ReBRAC trained on a uada Parquet dataset and scored the way
uada's pipeline scores: the quality reference for our learners.

    python benches/reference/d3rlpy_quality.py DATASET.parquet --algo td3bc \
        --steps 20000 --seeds 0,1,2 --episodes 100

Reads the transitions with pyarrow, trains d3rlpy (CORL's settings; states
standardised, actions min-max scaled to the environment's bounds, as
d3rlpy users run it), and evaluates the greedy policy in Gymnasium on
`--episodes` episodes whose reset seeds are uada's pipeline evaluation
seeds for the same run seed (`1_000_000 + 1000·seed + k`), so both libraries
are scored on the same episodes. Scores are normalised with the reference
returns stored in the file's metadata. Prints one JSON object.
"""
import argparse
import contextlib
import io
import json
import sys
import time

with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    try:
        import d3rlpy
        import gymnasium as gym
        import numpy as np
        import pyarrow.parquet as pq
    except ImportError as e:
        print(json.dumps({"skipped": f"missing: {e.name}"}))
        sys.exit(3)


def load(path):
    t = pq.read_table(path)
    meta = {k.decode(): v.decode() for k, v in (t.schema.metadata or {}).items()}
    col = lambda name: np.asarray(t.column(name).combine_chunks().flatten() if t.schema.field(name).type.num_fields else t.column(name), dtype=np.float32)
    od, ad = int(meta["uada.obs_dim"]), int(meta["uada.act_dim"])
    obs = col("obs").reshape(-1, od)
    act = col("action").reshape(-1, ad)
    rew = np.asarray(t.column("reward"), dtype=np.float32)
    term = np.asarray(t.column("terminal"), dtype=np.float32)
    tout = np.asarray(t.column("timeout"), dtype=np.float32)
    return obs, act, rew, term, tout, meta


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("--algo", choices=["td3bc", "cql", "iql", "rebrac", "awac"], default="td3bc")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1, as uada's learner; several threads of small networks on a shared machine wait on each other)")
    ap.add_argument("--hidden", default=None, help="widths of every network, e.g. 64,64 (default: d3rlpy's for TD3+BC, CORL's 256-256-256 for CQL, ReBRAC's 256-256-256)")
    ap.add_argument("--actor-beta", type=float, default=0.001, help="ReBRAC's beta1 (uada's default where its table has no entry)")
    ap.add_argument("--critic-beta", type=float, default=0.01, help="ReBRAC's beta2")
    a = ap.parse_args()
    import torch
    torch.set_num_threads(a.threads)
    obs, act, rew, term, tout, meta = load(a.dataset)
    env_id = meta["uada.env"]
    lo, hi = float(meta["uada.ref_min_score"]), float(meta["uada.ref_max_score"])
    env = gym.make(env_id)
    low, high = env.action_space.low.astype(np.float32), env.action_space.high.astype(np.float32)
    # the last row of a file ends its episode
    tout = tout.copy()
    if term[-1] == 0:
        tout[-1] = 1
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        dataset = d3rlpy.dataset.MDPDataset(obs, act, rew, term, timeouts=tout)
    enc = d3rlpy.models.VectorEncoderFactory
    scores, returns, times = [], [], []
    for seed in [int(s) for s in a.seeds.split(",")]:
        d3rlpy.seed(seed)
        common = dict(
            batch_size=1024 if a.algo == "rebrac" else 256,
            observation_scaler=d3rlpy.preprocessing.StandardObservationScaler(),
            action_scaler=d3rlpy.preprocessing.MinMaxActionScaler(minimum=low, maximum=high),
        )
        hidden = [int(h) for h in a.hidden.split(",")] if a.hidden else ([256, 256] if a.algo in ("td3bc", "iql") else [256, 256, 256])
        # ReBRAC's critics: Linear -> ReLU -> LayerNorm per hidden layer, as uada's
        critic_enc = enc(hidden, use_layer_norm=True) if a.algo == "rebrac" else enc(hidden)
        common.update(actor_encoder_factory=enc(hidden), critic_encoder_factory=critic_enc)
        if a.algo == "td3bc":
            cfg = d3rlpy.algos.TD3PlusBCConfig(actor_learning_rate=3e-4, critic_learning_rate=3e-4, alpha=2.5, **common)
        elif a.algo == "iql":
            # uada's IQL settings (CORL's): expectile 0.7, temperature 3, weights
            # clipped at 100, Adam 3e-4 everywhere, the actor's learning rate
            # cosine-decayed over the run, rewards scaled by 1000 / return range.
            # (d3rlpy 2.x names its optimiser factories in d3rlpy.optimizers, earlier ones in d3rlpy.models)
            opt = getattr(d3rlpy, "optimizers", None) or d3rlpy.models
            cosine = opt.CosineAnnealingLRFactory(T_max=a.steps)
            cfg = d3rlpy.algos.IQLConfig(
                actor_learning_rate=3e-4, critic_learning_rate=3e-4, expectile=0.7, weight_temp=3.0, max_weight=100.0,
                value_encoder_factory=enc(hidden),
                actor_optim_factory=opt.AdamFactory(lr_scheduler_factory=cosine),
                reward_scaler=d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=1000.0), **common)
        elif a.algo == "rebrac":
            # uada's ReBRAC settings (the reference code's): Adam 1e-3, batch 1024,
            # policy noise 0.2 clipped at 0.5, actor delay 2, tau 0.005, gamma 0.99.
            cfg = d3rlpy.algos.ReBRACConfig(
                actor_learning_rate=1e-3, critic_learning_rate=1e-3, gamma=0.99, tau=0.005, target_smoothing_sigma=0.2,
                target_smoothing_clip=0.5, update_actor_interval=2, actor_beta=a.actor_beta, critic_beta=a.critic_beta, **common)
        elif a.algo == "awac":
            # uada's AWAC settings (CORL's): Adam 3e-4 for both, batch 256,
            # lambda 1/3, one policy sample for the advantage's V(s).
            cfg = d3rlpy.algos.AWACConfig(
                actor_learning_rate=3e-4, critic_learning_rate=3e-4, gamma=0.99, tau=0.005, lam=1.0 / 3.0,
                n_action_samples=1, **common)
        else:
            cfg = d3rlpy.algos.CQLConfig(
                actor_learning_rate=1e-4, critic_learning_rate=3e-4, conservative_weight=10.0, n_action_samples=10, **common)
        algo = cfg.create(device="cpu:0")
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            algo.fit(dataset, n_steps=a.steps, n_steps_per_epoch=a.steps, show_progress=False,
                     logger_adapter=d3rlpy.logging.NoopAdapterFactory(), save_interval=10**9)
        times.append(time.perf_counter() - t0)
        rets = []
        base = 1_000_000 + 1000 * seed
        for k in range(a.episodes):
            o, _ = env.reset(seed=base + k)
            total, done = 0.0, False
            while not done:
                act_k = algo.predict(np.asarray(o, dtype=np.float32)[None])[0]
                o, r, terminated, truncated, _ = env.step(act_k)
                total += float(r)
                done = terminated or truncated
            rets.append(total)
        mean = float(np.mean(rets))
        returns.append(mean)
        scores.append(100.0 * (mean - lo) / (hi - lo))
    print(json.dumps({
        "library": f"d3rlpy {d3rlpy.__version__}", "algo": a.algo, "dataset": a.dataset, "env": env_id,
        "steps": a.steps, "episodes": a.episodes, "seeds": a.seeds, "final_scores": scores, "final_returns": returns,
        "mean": float(np.mean(scores)), "std": float(np.std(scores)), "train_s": times,
    }))


if __name__ == "__main__":
    main()
