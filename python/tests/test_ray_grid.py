"""`uada experiment --ray` on a real two-node Ray cluster started here
(`ray start --head --num-cpus 1` and a second node with its own temporary
folder, both stopped at the end, also when a test fails)."""

import csv
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest

import ray

import uada
import uada.ray
from conftest import PENDULUM

BIN = pathlib.Path(sys.executable).parent
PORT = 6479


def _ray(*args, env=None):
    return subprocess.run([str(BIN / "ray"), *args], capture_output=True, text=True, env=env, timeout=120)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    base = tmp_path_factory.mktemp("ray")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    head = _ray("start", "--head", "--num-cpus", "1", "--port", str(PORT), "--include-dashboard", "false",
                "--temp-dir", str(base / "head"), env=env)
    assert head.returncode == 0, head.stdout + head.stderr
    try:
        node2 = base / "node2"
        w = _ray("start", "--address", f"127.0.0.1:{PORT}", "--num-cpus", "1", "--temp-dir", str(node2), env=env)
        assert w.returncode == 0, w.stdout + w.stderr
        yield {"address": f"127.0.0.1:{PORT}", "node2": node2, "env": env}
    finally:
        _ray("stop", "--force", env=env)


def spec(tmp, name, steps=200, augmenters='["none"]', seeds="[0, 1]", hidden="[32, 32]", deterministic=True):
    (tmp / "base.toml").write_text(f"""
name = "tiny"
seed = 3
[dataset]
path = "{PENDULUM}"
[store]
augmented_capacity = 600
[augment]
method = "none"
batch_size = 64
[learner]
steps = {steps}
batch_size = 64
hidden = {hidden}
log_every = 50
[eval]
every = {steps}
episodes = 2
[output]
checkpoint_every = 100
""")
    s = tmp / f"{name}.toml"
    s.write_text(f"""
name = "{name}"
base = "base.toml"
datasets = ["{PENDULUM}"]
learners = ["td3bc"]
augmenters = {augmenters}
seeds = {seeds}
out = "{tmp / name}"
cpus_per_cell = 1
deterministic = {str(deterministic).lower()}
""")
    return s


def scores(folder):
    """results.csv without its timing columns, by cell."""
    with open(folder / "results.csv") as f:
        rows = list(csv.DictReader(f))
    return sorted(tuple((k, v) for k, v in r.items() if k not in ("wall_s", "updates_per_s")) for r in rows)


def experiment(uada_bin, s, *args, env=None, **kw):
    return subprocess.run([str(uada_bin), "experiment", str(s), *map(str, args)], capture_output=True, text=True,
                          env=env, **kw)


def test_a_grid_on_ray_equals_the_local_run_cell_for_cell(cluster, uada_bin, tmp_path):
    s = spec(tmp_path, "grid", augmenters='["none", "gaussian"]')
    local = experiment(uada_bin, s, "--out", tmp_path / "local", "--jobs", "1")
    assert local.returncode == 0, local.stderr
    t0 = time.time()
    r = experiment(uada_bin, s, "--ray", cluster["address"], "--python", sys.executable, env=cluster["env"])
    assert r.returncode == 0, r.stdout + r.stderr
    print(f"4 cells on Ray in {time.time() - t0:.1f} s")
    assert scores(tmp_path / "grid") == scores(tmp_path / "local")
    for cell in (tmp_path / "grid" / "cells").iterdir():
        assert {p.name for p in cell.iterdir()} >= {"cell.toml", "summary.json", "metrics.jsonl"}
    # the same from Python, into a folder half filled by a local run: every cell counted once
    half = tmp_path / "half"
    local = experiment(uada_bin, s, "--out", half, "--max-cells", "2")
    assert local.returncode == 0, local.stderr
    ray.init(address=cluster["address"], log_to_driver=False)
    try:
        table = uada.ray.run_experiment(s, out=half, progress=False)
    finally:
        ray.shutdown()
    assert table.num_rows == 4
    assert scores(half) == scores(tmp_path / "local")


def test_a_failing_cell_is_reported_and_the_others_finish(cluster, uada_bin, tmp_path):
    # values are checked before anything runs, so this cell fails at run
    # time: a learning rate that makes its losses infinite
    s = spec(tmp_path, "bad", seeds="[0, 1]")
    text = s.read_text() + '[[extra]]\nseeds = [7]\n[extra.sweep]\n"learner.critic_lr" = [1e30]\n'
    s.write_text(text)
    r = experiment(uada_bin, s, "--ray", cluster["address"], "--python", sys.executable, env=cluster["env"])
    assert r.returncode != 0
    assert "1 of 3 cells failed" in r.stderr and "__s7__critic_lr=" in r.stderr and "diverged" in r.stderr, r.stderr
    assert "retried after" not in r.stderr and "1 failed, 0 retried" in r.stderr, "an error of the pipeline is not retried"
    rows = list(csv.DictReader(open(tmp_path / "bad" / "results.csv")))
    assert sorted(x["seed"] for x in rows) == ["0", "1"], "the other cells finished and are tabled"


def test_ctrl_c_cancels_the_running_cells_at_a_checkpoint_and_a_rerun_continues(cluster, uada_bin, tmp_path):
    # long enough cells that Ray's cancel lands before they end on a fast,
    # quiet machine (8000 steps can end before the cancel lands)
    steps = 30000
    s = spec(tmp_path, "stop", steps=steps, hidden="[128, 128]", deterministic=False)
    storage = tmp_path / "storage"
    cmd = [str(uada_bin), "experiment", str(s), "--ray", cluster["address"], "--python", sys.executable, "--storage", str(storage)]
    # its own process group, as a terminal's Ctrl-C reaches the CLI and its driver together
    driver = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=cluster["env"], start_new_session=True)
    deadline = time.time() + 240
    cells = lambda: list((storage / "cells").glob("*")) if (storage / "cells").exists() else []
    # both cells running their pipelines (each has checkpointed once): under
    # load a second task can take seconds to start, and one stopped before
    # its first step has nothing to checkpoint (the driver says so)
    checkpointed = lambda: [c for c in cells() if (c / "checkpoints").exists() and any((c / "checkpoints").iterdir())]
    while time.time() < deadline and driver.poll() is None and len(checkpointed()) < 2:
        time.sleep(0.2)
    assert driver.poll() is None, "the grid ended before both cells checkpointed"
    assert len(checkpointed()) == 2, "both cells did not start within 240 s"
    os.killpg(driver.pid, signal.SIGINT)
    out, err = driver.communicate(timeout=300)
    assert driver.returncode != 0 and "stopped" in err, err[-2000:]

    assert "cancelled before they checkpointed" not in err, err[-2000:]
    # both cells were running (one CPU each on two nodes): each stopped at its
    # next step and checkpointed there before the driver ended
    stops = dict(re.findall(r"(\S+) stopped at step (\d+) \(checkpointed\)", err))
    assert len(stops) == 2, f"a running cell was stopped, not run to its end: {err[-3000:]}"
    for name, step in stops.items():
        assert 0 < int(step) < steps
        assert not (storage / "cells" / name / "summary.json").exists(), f"{name}: a stopped cell is not finished"
        assert (storage / "cells" / name / "checkpoints" / f"step-{int(step):012d}").is_dir(), f"{name}: no checkpoint at its stop"
    again = subprocess.run(cmd, capture_output=True, text=True, env=cluster["env"], timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    rows = list(csv.DictReader(open(tmp_path / "stop" / "results.csv")))
    assert len(rows) == 2 and all(r["steps"] == str(steps) for r in rows)
    for name, step in stops.items():
        sm = json.loads((tmp_path / "stop" / "cells" / name / "summary.json").read_text())
        # a stopped cell continues from the checkpoint it wrote at its stop
        assert sm["resumed_from"] == int(step), f"{name}: {sm['resumed_from']}"


def raylet_pid(node_dir):
    for p in pathlib.Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if "raylet" in cmd.split(" ")[0] and str(node_dir) in cmd:
                return int(p.name)
    return None


def parent_chain(pid):
    out = []
    while pid > 1:
        try:
            stat = pathlib.Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            break
        pid = int(stat.rsplit(")", 1)[1].split()[1])
        out.append(pid)
    return out


def test_a_lost_node_retries_its_cell_from_the_checkpoint(cluster, uada_bin, tmp_path):
    # last in the module: node 2 stays lost
    # long enough cells that one is caught mid-run on a quiet machine
    s = spec(tmp_path, "lost", steps=8000, hidden="[128, 128]", deterministic=False)
    storage = tmp_path / "storage"
    raylet = raylet_pid(cluster["node2"])
    assert raylet, "node 2's raylet"
    driver = subprocess.Popen([str(uada_bin), "experiment", str(s), "--ray", cluster["address"], "--python", sys.executable,
                               "--storage", storage], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=cluster["env"])
    killed = None
    deadline = time.time() + 240
    while killed is None and time.time() < deadline and driver.poll() is None:
        for cell in (storage / "cells").glob("*") if (storage / "cells").exists() else []:
            ck = cell / "checkpoints"
            pid_file = cell / "attempt-1.pid"
            if ck.exists() and any(ck.iterdir()) and pid_file.exists():
                if raylet in parent_chain(int(pid_file.read_text())):
                    os.kill(raylet, signal.SIGKILL)
                    killed = cell.name
                    break
        time.sleep(0.2)
    try:
        out, err = driver.communicate(timeout=600)
    except subprocess.TimeoutExpired:
        driver.kill()
        out, err = driver.communicate()
        pytest.fail(f"the grid did not finish after node 2 was lost: {err[-3000:]}")
    assert killed, f"no cell ran on node 2 with a checkpoint in time: {err[-2000:]}"
    assert driver.returncode == 0, out + err
    assert f"retried after a lost worker or node: {killed}" in err, err
    sm = json.loads((tmp_path / "lost" / "cells" / killed / "summary.json").read_text())
    assert sm["resumed_from"] and sm["resumed_from"] > 0 and sm["steps"] == 8000, sm
    assert len(list(csv.DictReader(open(tmp_path / "lost" / "results.csv")))) == 2
