"""Fixtures of the Python package's tests: the repository's shipped data,
the `uada` CLI built by `cargo test --release`, and a small checkpoint
trained through `uada.run` (TD3+BC with UADA, so its critics have MC
dropout)."""

import os
import pathlib
import subprocess

import pyarrow.parquet as pq
import pytest

import uada

ROOT = pathlib.Path(__file__).resolve().parents[2]
PENDULUM = ROOT / "data" / "pendulum-medium-v0.parquet"


@pytest.fixture(scope="session")
def uada_bin():
    path = pathlib.Path(os.environ.get("UADA_BIN", ROOT / "target" / "release" / "uada"))
    if not path.exists():
        pytest.fail(f"{path}: the uada CLI is not built (cargo build --release, or set UADA_BIN)")
    return path


def cli(uada_bin, *args):
    """Runs the CLI; returns its completed process (raises on failure)."""
    p = subprocess.run([str(uada_bin), *map(str, args)], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    return p


@pytest.fixture(scope="session")
def small(tmp_path_factory):
    """The first 6,000 rows of pendulum-medium in row groups of 2,000."""
    d = tmp_path_factory.mktemp("data")
    t = pq.read_table(PENDULUM).slice(0, 6000)
    path = d / "small.parquet"
    pq.write_table(t, path, row_group_size=2000)
    return path


def _train(tmp_path_factory, small, name, augment, steps):
    """Trains a TD3+BC run on ``small`` through `uada.run` with the
    ``[augment]`` table ``augment``; returns its checkpoint."""
    d = tmp_path_factory.mktemp(name)
    pipeline = d / "p.toml"
    pipeline.write_text(
        f"""
name = "{name}"
seed = 1
[dataset]
path = "{small}"
[augment]
{augment}
[learner]
steps = {steps}
batch_size = 64
hidden = [32, 32]
[eval]
every = {steps}
episodes = 1
"""
    )
    summary = uada.run(pipeline, out=d / "out", progress=False).summary
    assert summary["steps"] == steps
    return d / "out" / "checkpoint.safetensors"


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory, small):
    """TD3+BC with UADA: its critics train with dropout 0.1, the default
    when UADA is on."""
    return _train(tmp_path_factory, small, "pytest", 'method = "uada"\nmc_samples = 10\nlambda = 1e-3', 300)


@pytest.fixture(scope="session")
def baseline_checkpoint(tmp_path_factory, small):
    """A baseline run's checkpoint: no augmentation, so its critics train
    without dropout and carry no MC-dropout variance for UADA to use."""
    return _train(tmp_path_factory, small, "pytest-baseline", 'method = "none"', 100)
