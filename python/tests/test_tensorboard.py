"""`[output] tensorboard` (on by default): TensorBoard itself reads the run's event
file, and its scalars are the run's metrics, each step once even after a
resume."""

import json
import subprocess

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # a test requirement

from conftest import PENDULUM


def pipeline(tmp_path, steps):
    p = tmp_path / "tb.toml"
    p.write_text(f"""
name = "tb"
seed = 2
[dataset]
path = "{PENDULUM}"
[augment]
method = "none"
[learner]
steps = {steps}
batch_size = 64
hidden = [32, 32]
log_every = 50
[eval]
every = 100
episodes = 2
[output]
checkpoint_every = 100
""")
    return p


def scalars(run):
    ea = EventAccumulator(str(run / "tb"))
    ea.Reload()
    return {t: [(e.step, e.value) for e in ea.Scalars(t)] for t in ea.Tags()["scalars"]}


def test_tensorboard_reads_the_runs_metrics_each_step_once(uada_bin, tmp_path):
    run = tmp_path / "run"
    p = pipeline(tmp_path, 200)
    subprocess.run([str(uada_bin), "run", str(p), "--out", str(run), "--quiet"], check=True, capture_output=True)
    # a longer run continues it from its checkpoint
    p = pipeline(tmp_path, 300)
    subprocess.run([str(uada_bin), "run", str(p), "--out", str(run), "--quiet", "--resume"], check=True, capture_output=True)
    lines = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
    got = scalars(run)
    evals = [(l["step"], l["normalized_score"]) for l in lines if l["kind"] == "eval"]
    assert [s for s, _ in got["eval/normalized_score"]] == [s for s, _ in evals] == [100, 200, 300]
    for (_, a), (_, b) in zip(got["eval/normalized_score"], evals):
        assert abs(a - b) <= 1e-4 * max(1.0, abs(b))
    train = [(l["step"], l["critic_loss"]) for l in lines if l["kind"] == "train"]
    assert [s for s, _ in got["train/critic_loss"]] == [s for s, _ in train], "each step once, the resumed run's included"
    assert {"train/actor_loss", "train/q_mean", "eval/mean_return"} <= set(got)
