"""The notebook API: run from a dict with overrides, load the policy and
the critics, act on NumPy rows, evaluate in Gymnasium in-process, and an
interrupted run that resumes. Real runs, real Gymnasium, real pyarrow."""

import json
import subprocess
import threading
import time

import numpy as np
import pyarrow as pa
import pytest

import uada


def _tables(small, out_steps=300):
    return {
        "seed": 1,
        "dataset": {"path": str(small), "env": "Pendulum-v1"},
        "augment": {"method": "uada", "mc_samples": 10, "lambda": 1e-3},
        "learner": {"steps": out_steps, "batch_size": 64, "hidden": [32, 32]},
        "eval": {"every": out_steps, "episodes": 1},
    }


@pytest.fixture(scope="module")
def trained(tmp_path_factory, small):
    out = tmp_path_factory.mktemp("nb") / "run"
    r = uada.run(_tables(small, 1000), out=out, progress=False, learner={"steps": 200})
    return r


def test_run_takes_a_dict_with_overrides_and_returns_its_run(trained):
    assert trained.summary["steps"] == 200, "learner={'steps': 200} overrides the dict's 1000"
    assert not trained.interrupted
    m = trained.metrics
    assert isinstance(m, pa.Table) and "kind" in m.column_names
    kinds = set(m.column("kind").to_pylist())
    assert {"train", "eval"} <= kinds
    assert trained.folder.joinpath("checkpoint.safetensors").exists()


def test_progress_bar_and_polars_metrics(small, tmp_path, capsys):
    r = uada.run(_tables(small, 150), out=tmp_path / "bar", progress=True)
    err = capsys.readouterr().err
    assert "150/150" in err, "tqdm's bar reaches the run's steps"
    df = r.metrics_polars()
    assert df.height == r.metrics.num_rows and "critic_loss" in df.columns


def test_every_bad_key_is_raised_at_once(small, tmp_path):
    t = _tables(small)
    t["learner"]["stepz"] = 3
    t["augment"]["lambda"] = -1.0
    with pytest.raises(uada.UadaError) as e:
        uada.run(t, out=tmp_path / "never", progress=False)
    msg = str(e.value)
    assert "learner.stepz" in msg and "augment.lambda" in msg, msg
    assert not (tmp_path / "never").exists()
    with pytest.raises(uada.UadaError, match="learner"):
        uada.run(t, out=tmp_path / "never", progress=False, learner=5)


def test_policy_predicts_rows_and_single_observations(trained):
    p = trained.policy()
    assert (p.obs_dim, p.act_dim, p.algo, p.env) == (3, 1, "td3bc", "Pendulum-v1")
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((100_000, 3)).astype(np.float32)
    acts = p.predict(obs)
    assert acts.shape == (100_000, 1) and acts.dtype == np.float32
    assert np.all(np.abs(acts) <= 2.0)
    # one row, float64 and float32 alike, and the same action as in the batch
    one = p.predict(obs[7].astype(np.float64))
    assert one.shape == (1,) and one[0] == acts[7, 0]
    with pytest.raises(uada.UadaError, match=r"obs: shape \(4, 2\)"):
        p.predict(np.zeros((4, 2), np.float32))
    with pytest.raises(uada.UadaError, match="dtype int64"):
        p.predict(np.zeros((4, 3), np.int64))


def test_evaluate_in_process_equals_uada_eval(trained, uada_bin):
    import gymnasium as gym
    import sys

    p = trained.policy()
    mine = uada.evaluate(p, "Pendulum-v1", episodes=3, seed=5)
    ck = trained.folder / "checkpoint.safetensors"
    o = subprocess.run([str(uada_bin), "eval", "--checkpoint", str(ck), "--env", "gymnasium:Pendulum-v1", "--episodes", "3",
                        "--seed", "5", "--json", "--python", sys.executable], capture_output=True, text=True)
    assert o.returncode == 0, o.stderr
    theirs = json.loads(o.stdout)
    assert mine["returns"] == theirs["returns"], "the same actions on the same observations, episode by episode"
    assert mine["normalized_score"] == pytest.approx(theirs["normalized_score"])
    assert mine["lengths"] == [200, 200, 200]
    # an environment object the user made: episodes one after the other, the same returns
    env = gym.make("Pendulum-v1")
    again = uada.evaluate(p, env, episodes=3, seed=5)
    assert again["returns"] == mine["returns"]


def test_a_drawing_policy_evaluates_as_uada_eval(small, tmp_path, uada_bin):
    """BCQ draws its candidate actions: evaluate() reseeds the policy as
    ``uada eval`` seeds its generator, so the draws and returns agree."""
    import sys

    t = _tables(small, 200)
    t["augment"] = {"method": "none"}
    t["learner"].update({"algo": "bcq", "vae_hidden": [32, 32], "eval_candidates": 10})
    run = uada.run(t, out=tmp_path / "bcq", progress=False)
    p = run.policy()
    assert p.algo == "bcq"
    mine = uada.evaluate(p, "Pendulum-v1", episodes=2, seed=9)
    o = subprocess.run([str(uada_bin), "eval", "--checkpoint", str(run.folder / "checkpoint.safetensors"), "--env", "gymnasium:Pendulum-v1", "--episodes", "2",
                        "--seed", "9", "--json", "--python", sys.executable], capture_output=True, text=True)
    assert o.returncode == 0, o.stderr
    assert mine["returns"] == json.loads(o.stdout)["returns"]
    # the draws go on from call to call, and reseed restarts them
    obs = np.random.default_rng(0).standard_normal((64, 3))
    p.reseed(4)
    first, second = p.predict(obs), p.predict(obs)
    assert not np.array_equal(first, second), "a second call draws other candidates"
    p.reseed(4)
    assert np.array_equal(p.predict(obs), first)


def test_critic_q_and_uncertainty_for_my_own_states(trained, small):
    c = trained.critic()
    t = uada.read(small).slice(0, 64)
    obs = np.stack([np.asarray(v, np.float32) for v in t.column("obs").to_pylist()])
    act = np.stack([np.asarray(v, np.float32) for v in t.column("action").to_pylist()])
    q1, q2 = c.q(obs, act)
    assert q1.shape == (64,) and np.all(np.isfinite(q1)) and not np.array_equal(q1, q2)
    var, eps = c.uncertainty(obs, act, mc_samples=20, of="q", augment={"lambda": 1e-3, "epsilon_max": 0.05, "var_floor": 1e-4})
    assert var.shape == (64,) and np.all(var > 0), "the critics train with dropout 0.1: passes differ"
    assert np.allclose(eps, np.clip(1e-3 / np.maximum(var, 1e-4), 0, 0.05))
    # the same seed gives the same variance; of="target" needs the transition
    again, _ = c.uncertainty(obs, act, mc_samples=20, of="q")
    assert np.array_equal(var, again)
    with pytest.raises(uada.UadaError, match="reward: required"):
        c.uncertainty(obs, act, of="target")
    nxt = np.stack([np.asarray(v, np.float32) for v in t.column("next_obs").to_pylist()])
    rew = np.asarray(t.column("reward").to_pylist(), np.float32)
    term = np.asarray(t.column("terminal").to_pylist(), np.float32)
    tv, _ = c.uncertainty(obs, act, of="target", reward=rew, next_obs=nxt, terminal=term, mc_samples=20)
    assert tv.shape == (64,) and np.all(tv > 0)


def test_an_interrupted_run_resumes_to_the_steps_asked(small, tmp_path):
    out = tmp_path / "long"
    t = _tables(small, 20000)
    t["output"] = {"checkpoint_every": 500}
    # a KeyboardInterrupt in the waiting loop, as Ctrl-C raises it
    def interrupt_after_a_checkpoint():
        while not (out / "checkpoints").exists():
            time.sleep(0.05)
        __import__("_thread").interrupt_main()

    threading.Thread(target=interrupt_after_a_checkpoint, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        uada.run(t, out=out, progress=False)
    assert any((out / "checkpoints").iterdir()), "a checkpoint was written before stopping"
    t["learner"]["steps"] = 20000
    done = uada.run(t, out=out, progress=False, resume=True)
    assert done.summary["steps"] == 20000 and done.summary["resumed_from"] is not None


def test_dataset_from_numpy_round_trips_and_refuses_bad_shapes(small, tmp_path):
    src = uada.Dataset.from_file(small)
    t = src.table
    obs = np.stack(t.column("obs").to_numpy(zero_copy_only=False))
    act = np.stack(t.column("action").to_numpy(zero_copy_only=False))
    nxt = np.stack(t.column("next_obs").to_numpy(zero_copy_only=False))
    rew = t.column("reward").to_numpy()
    term = t.column("terminal").to_numpy(zero_copy_only=False)
    tout = t.column("timeout").to_numpy(zero_copy_only=False)
    d = uada.Dataset.from_numpy(obs, act, rew, nxt, term, tout, env="Pendulum-v1", path=tmp_path / "np.parquet")
    back = d.table
    assert back.num_rows == t.num_rows
    assert np.array_equal(np.stack(back.column("obs").to_numpy(zero_copy_only=False)), obs)
    assert np.array_equal(back.column("reward").to_numpy(), rew)
    assert d.inspect()["metadata"]["uada.env"] == "Pendulum-v1"
    eps = d.episodes()
    assert sum(e.num_rows for e in eps) == t.num_rows and len(eps) == len(src.episodes())
    with pytest.raises(uada.UadaError, match="next_obs: width 2"):
        uada.Dataset.from_numpy(obs, act, rew, nxt[:, :2], term, tout, path=tmp_path / "bad.parquet")
    with pytest.raises(uada.UadaError, match="rewards: 3 rows"):
        uada.Dataset.from_numpy(obs, act, rew[:3], nxt, term, tout, path=tmp_path / "bad.parquet")
    # and out again, as Minari (HDF5), back in through Minari's reader
    info = d.export(tmp_path / "minari-ds", "minari", dataset_id="pendulum/np-v0")
    assert info["steps"] == t.num_rows
    again = uada.Dataset.from_minari(tmp_path / "minari-ds", tmp_path / "again.parquet")
    assert again.table.num_rows == t.num_rows
    with pytest.raises(uada.UadaError, match="force"):
        d.export(tmp_path / "minari-ds", "minari")


def test_experiment_runs_a_grid_and_returns_results(small, tmp_path):
    base = tmp_path / "base.toml"
    base.write_text(f'seed = 0\n[dataset]\npath = "{small}"\n[augment]\nmethod = "none"\n[learner]\nsteps = 60\nbatch_size = 32\n'
                    'hidden = [16, 16]\n[eval]\nevery = 60\nepisodes = 1\n')
    spec = tmp_path / "grid.toml"
    spec.write_text(f'name = "g"\nout = "{tmp_path / "grid"}"\nbase = "{base}"\ndatasets = ["{small}"]\n'
                    'learners = ["td3bc", "awac"]\naugmenters = ["none"]\nseeds = [0, 1]\n')
    res = uada.experiment(spec, jobs=1)
    assert isinstance(res, pa.Table) and res.num_rows == 4
    assert sorted(set(res.column("learner").to_pylist())) == ["awac", "td3bc"]


def test_a_policy_trained_from_python_acts_as_the_same_cli_run(small, tmp_path, uada_bin):
    t = _tables(small, 150)
    p = tmp_path / "same.toml"
    p.write_text(uada.training._to_toml(t))
    py = uada.run(p, out=tmp_path / "py", progress=False, deterministic=True)
    o = subprocess.run([str(uada_bin), "run", str(p), "--out", str(tmp_path / "cli"), "--quiet", "--deterministic"], capture_output=True, text=True)
    assert o.returncode == 0, o.stderr
    obs = np.random.default_rng(3).standard_normal((500, 3)).astype(np.float32)
    a_py = py.policy().predict(obs)
    a_cli = uada.Policy.load(tmp_path / "cli").predict(obs)
    assert np.array_equal(a_py, a_cli), "the same weights, bit for bit"
