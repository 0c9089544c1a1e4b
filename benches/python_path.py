"""Throughput of the offline augmenter through each door, in one run:
`uada augment` (the CLI), `uada.Augmenter` from Python, and Ray Data with 1
and 2 actors, at T = 100 on the same rows, checkpoint and seed.

    target/pyenv-uada/bin/python benches/python_path.py [--rows 131072] [--out results/python]

Needs the package installed (`bash tests/run.sh` does it) and the CLI built
(`target/release/uada`, or UADA_BIN). Trains a checkpoint with the paper's
critic widths (256-256, dropout 0.1) on the shipped pendulum-medium first.
Every figure is the best of `--repeats` timed runs. The overhead of a
path is its time per 16,384-row block beyond the CLI's own augmentation
loop (the time `uada augment` reports, start-up and file writing excluded).
"""

import argparse
import json
import os
import pathlib
import platform
import re
import subprocess
import tempfile
import time

import pyarrow as pa
import pyarrow.parquet as pq
import ray

import uada
import uada.ray

ROOT = pathlib.Path(__file__).resolve().parents[1]
BLOCK = 16384


def cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def best(f, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=8 * BLOCK)
    ap.add_argument("--mc-samples", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", type=pathlib.Path, default=None)
    args = ap.parse_args()
    uada_bin = pathlib.Path(os.environ.get("UADA_BIN", ROOT / "target" / "release" / "uada"))
    cores = os.cpu_count()
    work = pathlib.Path(tempfile.mkdtemp(prefix="uada-pypath-"))
    data = work / "rows.parquet"
    source = pq.read_table(ROOT / "data" / "pendulum-medium-v0.parquet")
    source = pa.concat_tables([source] * (args.rows // source.num_rows + 1)).slice(0, args.rows)
    pq.write_table(source, data, row_group_size=BLOCK)
    pipeline = work / "p.toml"
    pipeline.write_text(
        f'name = "pypath"\n[dataset]\npath = "{data}"\n[augment]\nmethod = "uada"\nmc_samples = 10\n'
        "[learner]\nsteps = 200\nhidden = [256, 256]\ndropout = 0.1\n[eval]\nevery = 200\nepisodes = 1\n"
    )
    uada.run(pipeline, out=work / "run")
    ckpt = work / "run" / "checkpoint.safetensors"
    T, rows, reps = args.mc_samples, args.rows, args.repeats
    results = {"cpu": cpu_model(), "cores": cores, "rows": rows, "mc_samples": T}

    # 1. the CLI: whole process, and its own augmentation loop
    loop = []

    def run_cli():
        p = subprocess.run(
            [str(uada_bin), "augment", str(data), "--checkpoint", str(ckpt), "-o", str(work / "cli.parquet"),
             "--mc-samples", str(T), "--threads", str(cores), "--quiet"],
            capture_output=True, text=True, check=True,
        )
        loop.append(rows / float(re.search(r"\(([0-9]+) transitions/s\)", p.stdout).group(1)))

    cli_s = best(run_cli, reps)
    results["cli_process_tr_s"] = rows / cli_s
    results["cli_loop_tr_s"] = rows / min(loop)

    # 2. uada.Augmenter from Python, one call per 16k-row block
    table = uada.read(data)
    aug = uada.Augmenter(ckpt, mc_samples=T, threads=cores)
    blocks = [(table.slice(i, BLOCK), i) for i in range(0, rows, BLOCK)]
    py_s = best(lambda: [aug(b, first_row=i) for b, i in blocks], reps)
    results["python_tr_s"] = rows / py_s

    # 3. Ray Data on a local cluster, 1 actor × all cores and `cores` actors × 1 thread
    first = work / "one-block.parquet"
    pq.write_table(source.slice(0, BLOCK), first, row_group_size=BLOCK)
    ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False)
    for actors in sorted({1, cores}):
        threads = max(1, cores // actors)

        def run_ray(files=(data,), expect=rows):
            ds = uada.ray.read_transitions(list(files))
            out = uada.ray.augment_dataset(ds, ckpt, mc_samples=T, concurrency=actors, threads_per_actor=threads)
            n = sum(len(ray.get(r)) for r in out.to_arrow_refs())
            assert n == expect

        whole = best(run_ray, reps)
        one = best(lambda: run_ray([first], BLOCK), reps)
        results[f"ray_{actors}_actors_tr_s"] = rows / whole
        # a run over one block, less that block's share of the long run:
        # the fixed cost of a run (actors started, checkpoint loaded)
        results[f"ray_{actors}_actors_fixed_s"] = one - whole / (rows / BLOCK)
    ray.shutdown()

    per_block = lambda tr_s: BLOCK / tr_s
    base = per_block(results["cli_loop_tr_s"])
    lines = [
        f"offline augmenter at T = {T}, {rows} rows, 256-256 critics, {cores} cores: {results['cpu']}",
        f"{'path':<40} {'transitions/s':>14} {'s per 16k block':>16} {'overhead/block':>15}",
    ]
    for key, label in [
        ("cli_loop_tr_s", "uada augment, its augmentation loop"),
        ("cli_process_tr_s", "uada augment, whole process"),
        ("python_tr_s", "uada.Augmenter (Python)"),
    ] + [(k, f"Ray Data, {k.split('_')[1]} actor(s)") for k in results if k.startswith("ray_") and k.endswith("_tr_s")]:
        tr = results[key]
        lines.append(f"{label:<40} {tr:>14.0f} {per_block(tr):>16.3f} {per_block(tr) - base:>+15.3f}")
    for k in [k for k in results if k.endswith("_fixed_s")]:
        actors = k.split("_")[1]
        marginal = per_block(results[f"ray_{actors}_actors_tr_s"]) - results[k] / (rows / BLOCK) - base
        lines.append(f"Ray Data, {actors} actor(s): fixed cost of a run {results[k]:.2f} s (actors, checkpoint), beyond it {marginal:+.3f} s per block")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "python-path.txt").write_text(text + "\n")
        (args.out / "python-path.json").write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
