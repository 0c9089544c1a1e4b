"""Minari both ways, with the real `minari` package (and `h5py`) on the other side:
`uada export --format minari` in each of Minari's storages loads with
`minari.load_dataset`, `--format d4rl` reads with h5py, datasets Minari's own
DataCollector wrote convert with `uada convert`, and what uada cannot
represent (Dict or Discrete spaces, a damaged metadata.json, an episode whose
observations are not one longer than its actions) is refused by name with
no output left."""

import json
import os
import subprocess

import gymnasium as gym
import h5py  # a test requirement (minari[hdf5])
import minari  # a test requirement
import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import PENDULUM, ROOT, cli

HOPPER = ROOT / "data" / "mujoco" / "hopper-medium-v0.parquet"
COLUMNS = ["obs", "action", "reward", "next_obs", "terminal", "timeout", "episode", "step"]


def columns(path):
    t = pq.read_table(path)
    out = {}
    for c in COLUMNS:
        v = t[c].to_numpy(zero_copy_only=False)
        out[c] = np.stack(v) if c in ("obs", "action", "next_obs") else v
    return out


def load(root, dataset_id, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return minari.load_dataset(dataset_id)


@pytest.mark.parametrize("storage", ["hdf5", "arrow", "parquet"])
def test_exported_hopper_loads_in_minari_and_converts_back_to_the_same_transitions(uada_bin, tmp_path, monkeypatch, storage):
    out = tmp_path / "minari" / "uada" / "hopper-medium-v0"
    cli(uada_bin, "export", HOPPER, "--format", "minari", "--storage", storage, "--dataset-id", "uada/hopper-medium-v0", "-o", out)
    ours = columns(HOPPER)
    d = load(tmp_path / "minari", "uada/hopper-medium-v0", monkeypatch)
    assert d.total_steps == len(ours["reward"]) == 200_000
    assert d.total_episodes == len(np.unique(ours["episode"])) == 600
    assert d.spec.env_spec.id == "Hopper-v5"
    assert d.observation_space.shape == (11,) and d.action_space.shape == (3,)
    assert np.all(d.action_space.low == -1.0) and np.all(d.action_space.high == 1.0)
    assert d.spec.data_path.endswith("data")
    episodes = list(d.iterate_episodes())
    # episode boundaries: one Minari episode per uada episode, same lengths
    lengths = [len(e.actions) for e in episodes]
    assert lengths == list(np.bincount(ours["episode"]))
    for e in episodes:
        assert len(e.observations) == len(e.actions) + 1
    assert np.array_equal(np.concatenate([e.observations[:-1] for e in episodes]), ours["obs"])
    assert np.array_equal(np.concatenate([e.observations[1:] for e in episodes]), ours["next_obs"])
    assert np.array_equal(np.concatenate([e.actions for e in episodes]), ours["action"])
    assert np.array_equal(np.concatenate([e.rewards for e in episodes]), ours["reward"])
    assert np.array_equal(np.concatenate([e.terminations for e in episodes]), ours["terminal"])
    assert np.array_equal(np.concatenate([e.truncations for e in episodes]), ours["timeout"])
    # and back: the same transitions, episodes and steps
    back = tmp_path / "back.parquet"
    cli(uada_bin, "convert", out, "-o", back)
    again = columns(back)
    for c in COLUMNS:
        assert np.array_equal(again[c], ours[c]), c


def test_pendulum_export_recovers_its_environment_and_d4rl_reads_with_h5py(uada_bin, tmp_path, monkeypatch):
    out = tmp_path / "root" / "pendulum-medium-v0"
    p = cli(uada_bin, "export", PENDULUM, "--format", "minari", "-o", out)
    assert "500 episodes, 100000 steps" in p.stdout, p.stdout
    d = load(tmp_path / "root", "pendulum-medium-v0", monkeypatch)
    env = d.recover_environment()
    assert env.spec.id == "Pendulum-v1" and env.spec.max_episode_steps == 200
    env.close()
    meta = pq.read_schema(PENDULUM).metadata
    assert d.storage.metadata["ref_min_score"] == pytest.approx(float(meta[b"uada.ref_min_score"]))
    h5 = tmp_path / "pendulum.hdf5"
    cli(uada_bin, "export", PENDULUM, "--format", "d4rl", "-o", h5)
    ours = columns(PENDULUM)
    with h5py.File(h5, "r") as f:
        assert f["terminals"].dtype == np.bool_ and f["timeouts"].dtype == np.bool_
        assert np.array_equal(f["observations"][:], ours["obs"])
        assert np.array_equal(f["next_observations"][:], ours["next_obs"])
        assert np.array_equal(f["actions"][:], ours["action"])
        assert np.array_equal(f["rewards"][:], ours["reward"])
        assert np.array_equal(f["terminals"][:], ours["terminal"])
        assert np.array_equal(f["timeouts"][:], ours["timeout"])


def collect(tmp_path, env_id, data_format, episodes=4, seed=0):
    """A dataset Minari writes (`create_dataset_from_buffers`) from random
    episodes of a real Gymnasium environment. (Minari's DataCollector does
    the same but needs jax.)"""
    root = tmp_path / "collected"
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    env = gym.make(env_id)
    env.action_space.seed(seed)
    buffers = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        o, a, r, te, tr = [obs], [], [], [], []
        done = False
        while not done:
            act = env.action_space.sample()
            obs, rew, term, trunc, _ = env.step(act)
            o.append(obs), a.append(act), r.append(rew), te.append(term), tr.append(trunc)
            done = term or trunc
        buffers.append(minari.data_collector.EpisodeBuffer(
            observations=np.array(o), actions=np.array(a), rewards=np.array(r),
            terminations=np.array(te), truncations=np.array(tr)))
    name = f"test/{env_id.lower().split('-')[0]}-{data_format}-v0"
    d = minari.create_dataset_from_buffers(name, buffers, env=env_id, eval_env=env_id, algorithm_name="random",
                                         description="random episodes", data_format=data_format)
    env.close()
    return d, root / name


@pytest.mark.parametrize("data_format", ["hdf5", "arrow", "parquet"])
def test_a_dataset_minari_wrote_converts_with_its_episodes(uada_bin, tmp_path, monkeypatch, data_format):
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    d, folder = collect(tmp_path, "Pendulum-v1", data_format)
    out = tmp_path / "converted.parquet"
    p = cli(uada_bin, "convert", folder, "-o", out)
    assert "(Minari)" in p.stdout, p.stdout
    ours = columns(out)
    episodes = list(d.iterate_episodes())
    assert len(np.unique(ours["episode"])) == len(episodes) == 4
    assert np.allclose(np.concatenate([e.observations[:-1] for e in episodes]), ours["obs"])
    assert np.allclose(np.concatenate([e.observations[1:] for e in episodes]), ours["next_obs"])
    assert np.allclose(np.concatenate([e.actions for e in episodes]), ours["action"])
    assert np.allclose(np.concatenate([e.rewards for e in episodes]), ours["reward"])
    assert np.array_equal(np.concatenate([e.truncations for e in episodes]), ours["timeout"])
    assert list(ours["step"][:3]) == [0, 1, 2]
    meta = pq.read_schema(out).metadata
    assert meta[b"uada.env"] == b"Pendulum-v1"
    assert meta[b"minari.data_format"] == data_format.encode()


def refused(uada_bin, folder, out):
    p = subprocess.run([str(uada_bin), "convert", str(folder), "-o", str(out)], capture_output=True, text=True)
    assert p.returncode != 0, p.stdout
    assert not out.exists(), "a refused conversion left its output"
    assert not any(out.parent.glob(f".{out.name}*")), "a temporary file was left"
    return p.stderr


def test_unsupported_spaces_and_damaged_folders_are_refused_by_name(uada_bin, tmp_path, monkeypatch):
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    out = tmp_path / "out" / "x.parquet"
    out.parent.mkdir()
    # Discrete actions (CartPole), from Minari's own collector
    _, cartpole = collect(tmp_path, "CartPole-v1", "arrow", episodes=2)
    err = refused(uada_bin, cartpole, out)
    assert "action_space" in err and "Discrete" in err, err
    # a Dict observation space
    space = gym.spaces.Dict({"a": gym.spaces.Box(-1, 1, (2,), np.float32)})
    buf = [minari.data_collector.EpisodeBuffer(
        observations={"a": np.zeros((3, 2), np.float32)}, actions=np.zeros((2, 1), np.float32),
        rewards=np.zeros(2), terminations=np.zeros(2, bool), truncations=np.array([False, True]))]
    os.environ["MINARI_DATASETS_PATH"] = str(tmp_path / "dict")
    minari.create_dataset_from_buffers("test/dict-v0", buf, observation_space=space,
                                       action_space=gym.spaces.Box(-1, 1, (1,), np.float32), data_format="parquet",
                                       algorithm_name="none", description="a Dict space")
    err = refused(uada_bin, tmp_path / "dict" / "test" / "dict-v0", out)
    assert "observation_space" in err and "Dict" in err, err
    # an exported folder, then damaged three ways
    good = tmp_path / "good" / "pendulum-medium-v0"
    cli(uada_bin, "export", PENDULUM, "--format", "minari", "--storage", "arrow", "-o", good)
    meta = good / "data" / "metadata.json"
    text = meta.read_text()
    meta.write_text(text[: len(text) // 2])
    err = refused(uada_bin, good, out)
    assert "metadata.json" in err and "not valid JSON" in err, err
    meta.unlink()
    err = refused(uada_bin, good, out)
    assert "metadata.json" in err, err
    meta.write_text(text)
    ep = good / "data" / "3" / "metadata.json"
    ep.write_text(json.dumps({"id": 3, "total_steps": 150}))
    err = refused(uada_bin, good, out)
    assert "data/3/metadata.json" in err and "total_steps" in err and "is 150" in err, err
    # and an HDF5 episode whose observations are not one longer than its actions
    h5dir = tmp_path / "h5" / "pendulum-medium-v0"
    cli(uada_bin, "export", PENDULUM, "--format", "minari", "-o", h5dir)
    with h5py.File(h5dir / "data" / "main_data.hdf5", "a") as f:
        obs = f["episode_2/observations"][:]
        del f["episode_2/observations"]
        f["episode_2/observations"] = obs[:-1]
    err = refused(uada_bin, h5dir, out)
    assert "episode_2/observations" in err and "one more than `actions`" in err, err
