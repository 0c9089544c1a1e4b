"""`[output] tensorboard` (on by default): TensorBoard itself reads the run's event
file, and its scalars are the run's metrics, each step once even after a
resume."""

import json
import signal
import subprocess
import time

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # a test requirement

from conftest import PENDULUM


def pipeline(tmp_path, steps, method="none", every=100):
    p = tmp_path / "tb.toml"
    p.write_text(f"""
name = "tb"
seed = 2
[dataset]
path = "{PENDULUM}"
[augment]
method = "{method}"
batch_size = 64
mc_samples = 4
[learner]
steps = {steps}
batch_size = 64
hidden = [32, 32]
log_every = 50
[eval]
every = {every}
episodes = 2
[output]
checkpoint_every = 100
""")
    return p


def accumulator(run):
    ea = EventAccumulator(str(run / "tb"), size_guidance={"histograms": 0, "scalars": 0})
    ea.Reload()
    return ea


def scalars(run):
    ea = accumulator(run)
    return {t: [(e.step, e.value) for e in ea.Scalars(t)] for t in ea.Tags()["scalars"]}


def test_tensorboard_reads_the_runs_metrics_each_step_once(uada_bin, tmp_path):
    run = tmp_path / "run"
    p = pipeline(tmp_path, 30000, every=10000)
    # interrupted (SIGINT) once it has a checkpoint, then resumed to the end
    child = subprocess.Popen([str(uada_bin), "run", str(p), "--out", str(run), "--quiet"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not any((run / "checkpoints").glob("step-*/manifest.json")):
        assert child.poll() is None and time.time() < deadline, "no checkpoint before the run ended"
        time.sleep(0.01)
    child.send_signal(signal.SIGINT)
    assert child.wait(timeout=120) == 0
    assert not (run / "metrics.jsonl").exists(), "the interrupted run committed no outputs"
    subprocess.run([str(uada_bin), "run", str(p), "--out", str(run), "--quiet", "--resume"], check=True, capture_output=True)
    lines = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
    got = scalars(run)
    evals = [(l["step"], l["normalized_score"]) for l in lines if l["kind"] == "eval"]
    assert [s for s, _ in got["eval/normalized_score"]] == [s for s, _ in evals] == [10000, 20000, 30000]
    for (_, a), (_, b) in zip(got["eval/normalized_score"], evals):
        assert abs(a - b) <= 1e-4 * max(1.0, abs(b))
    train = [(l["step"], l["critic_loss"]) for l in lines if l["kind"] == "train"]
    assert [s for s, _ in got["train/critic_loss"]] == [s for s, _ in train], "each step once, the resumed run's included"
    assert [s for s, _ in train] == list(range(50, 30001, 50))
    assert {"train/actor_loss", "train/q_mean", "eval/mean_return"} <= set(got)


def test_uada_windows_show_as_medians_and_histograms_of_every_augmented_record(uada_bin, tmp_path):
    run = tmp_path / "run"
    p = pipeline(tmp_path, 200, method="uada")
    subprocess.run([str(uada_bin), "run", str(p), "--out", str(run), "--quiet", "--deterministic"], check=True, capture_output=True)
    lines = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
    train = [l for l in lines if l["kind"] == "train"]
    assert [l["step"] for l in train] == [50, 100, 150, 200]
    ea = accumulator(run)
    assert {"train/hist_uncertainty", "train/hist_epsilon", "train/hist_delta"} <= set(ea.Tags()["histograms"])
    got = scalars(run)
    h_var = {e.step: e.histogram_value for e in ea.Histograms("train/hist_uncertainty")}
    h_delta = {e.step: e.histogram_value for e in ea.Histograms("train/hist_delta")}
    med = dict(got["train/median_uncertainty"])
    before = 0
    for l in train:
        made = l["augmented_total"] - before
        before = l["augmented_total"]
        step = l["step"]
        if made == 0:  # before the first critic snapshot nothing is augmented
            assert step not in h_var and "histograms" not in l
            continue
        # every augmented record of the window is counted once, in both
        assert sum(h_var[step].bucket) == h_var[step].num == made
        assert sum(h_delta[step].bucket) == made
        assert list(h_var[step].bucket) == l["histograms"]["uncertainty"]
        assert abs(med[step] - l["median_uncertainty"]) <= 1e-6 * l["median_uncertainty"]
        # the median lies inside the histogram's occupied buckets
        limits = h_var[step].bucket_limit
        used = [i for i, c in enumerate(h_var[step].bucket) if c > 0]
        assert limits[used[0]] / 10 ** 0.5 <= l["median_uncertainty"] <= limits[used[-1]]
    assert len(h_var) == 3


def test_train_online_logs_each_evaluation_once_even_after_a_resume(uada_bin, tmp_path):
    out = tmp_path / "td3"
    def run(steps, *extra):
        subprocess.run([str(uada_bin), "train-online", "--env", "Pendulum-v1", "--steps", str(steps), "--start-steps", "100",
                        "--save-every", "200", "--eval-episodes", "1", "--batch-size", "32", "--quiet", "--out", str(out), *extra],
                       check=True, capture_output=True)
    run(400)
    run(600, "--resume")
    curve = [l.split(",") for l in (out / "curve.csv").read_text().splitlines()[1:]]
    got = scalars(out)
    assert [s for s, _ in got["eval/mean_return"]] == [int(c[0]) for c in curve] == [200, 400, 600]
    for (_, v), c in zip(got["eval/mean_return"], curve):
        assert abs(v - float(c[1])) <= 1e-4 * max(1.0, abs(float(c[1])))
    assert [s for s, _ in got["eval/std_return"]] == [200, 400, 600]
