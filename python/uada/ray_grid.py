"""``uada experiment`` on a Ray cluster: each unfinished cell of a grid as a
Ray task (``uada experiment SPEC --ray ADDRESS``, or
:func:`uada.ray.run_experiment`).

The driver expands the grid in Rust exactly as a local run does, submits
every unfinished cell as a task asking for the cell's CPUs, and writes
``cells/<id>/``, ``results.csv``, ``results.md`` and the plots into the
experiment's folder as cells finish: the same spec gives the same folder
whichever way it ran, and a grid half run locally and half on Ray counts
every finished cell once.

Where a cell's files live: by default a worker runs the cell in a
temporary folder of its node and sends the finished cell's small files
(``cell.toml``, ``summary.json``, ``metrics.jsonl``, the learning curve,
the TensorBoard events)
back with the task's result, so no shared file system is needed; the
dataset then comes from the driver through Ray's object store when the
worker's node does not have the file at the driver's path. With
``storage`` (a folder every node sees: NFS, a mounted bucket) a cell runs
in ``storage/cells/<id>/`` and keeps its checkpoints there, so a cell
whose worker or node is lost resumes from its newest checkpoint wherever
Ray runs it again.

Faults: a lost worker process or node is retried by Ray (``max_retries``
times); an error of the pipeline itself (a bad value, a NaN) is not
retried: the cell is reported with its error, the other cells go on, and
the driver raises at the end naming the failed cells.

Ctrl-C on the driver stops the grid: the driver raises a stop flag held by
a small actor on its node, which every running task polls twice a second;
a task that sees it stops its pipeline at the next learner step, which
writes a checkpoint (into ``storage``, where there is one) and a summary
with ``interrupted_at``, and a task not yet started returns at once. The
driver waits for the running tasks to end that way (at most
``STOP_WAIT_S``; a cell that finished meanwhile is written as finished),
then force-cancels whatever is left; a second Ctrl-C force-cancels at
once. Running the same command again continues from the checkpoints. The
flag is ours rather than ``ray.cancel``'s KeyboardInterrupt alone: under
load that interrupt sometimes never reached a running task, which then ran
to its end, and ``ray.get`` of a cancelled task returns before the task has
written its checkpoint.

Cost: each cell pays the task's scheduling and, without ``storage``, the
return of its files, and the driver pays once for connecting: a fraction
of a second a cell, so a cluster pays off for cells of minutes on more
cores than one machine has, not for short cells that ``--jobs`` runs as
well locally.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import pyarrow as pa
import pyarrow.csv as pacsv
import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from . import _uada

# The small files of a finished cell (its checkpoints stay behind).
CELL_FILES = ("cell.toml", "summary.json", "metrics.jsonl", "learning_curve.svg", "learning_curve.png", "tb/events.out.tfevents.uada")


# How long the driver waits after Ctrl-C for running cells to checkpoint.
STOP_WAIT_S = 120.0


@ray.remote(num_cpus=0)
class _Attempts:
    """Counts each cell's attempts (tasks started) and holds the grid's stop
    flag, on the driver's node."""

    def __init__(self) -> None:
        self.counts: Dict[str, int] = {}
        self.stopping = False

    def start(self, cell_id: str) -> Tuple[int, bool]:
        self.counts[cell_id] = self.counts.get(cell_id, 0) + 1
        return self.counts[cell_id], self.stopping

    def stop(self) -> None:
        self.stopping = True

    def stopped(self) -> bool:
        return self.stopping

    def all(self) -> Dict[str, int]:
        return dict(self.counts)


def _stop_requested(attempts: Any) -> bool:
    """The driver's stop flag; a flag actor that is gone (its driver ended)
    counts as a stop, a slow answer (a loaded node) as none."""
    try:
        return bool(ray.get(attempts.stopped.remote(), timeout=10))
    except ray.exceptions.GetTimeoutError:
        return False
    except ray.exceptions.RayActorError:
        return True


def _run_cell(cell: Dict[str, Any], storage: Optional[str], data: Dict[str, Any], attempts: Any, cwd: str, threads: int,
              deterministic: bool) -> Dict[str, Any]:
    """A Ray task: one cell's pipeline, its small files returned."""
    attempt, stopping = ray.get(attempts.start.remote(cell["id"]))
    if stopping:  # started after Ctrl-C: nothing to run
        return {"stopped": True, "attempt": attempt}
    if os.path.isdir(cwd):
        os.chdir(cwd)  # the datasets' paths are the driver's, relative to its folder
    scratch = tempfile.mkdtemp(prefix="uada-cell-")
    dataset = None
    if not os.path.exists(cell["dataset"]) and cell["dataset"] in data:
        dataset = os.path.join(scratch, os.path.basename(cell["dataset"]))
        with open(dataset, "wb") as f:
            f.write(ray.get(data[cell["dataset"]][0]))
    out = os.path.join(storage, "cells", cell["id"]) if storage else os.path.join(scratch, "cell")
    if storage:
        os.makedirs(out, exist_ok=True)
        # which attempt ran where, for the driver's report and for tests
        with open(os.path.join(out, f"attempt-{attempt}.node"), "w") as f:
            f.write(ray.get_runtime_context().get_node_id())
        with open(os.path.join(out, f"attempt-{attempt}.pid"), "w") as f:
            f.write(str(os.getpid()))
    _uada.clear_stop()
    result: Dict[str, Any] = {}

    def work() -> None:
        try:
            result["summary"] = _uada.run_cell(cell["toml"], out, dataset, threads, deterministic)
        except BaseException as e:  # handed to the task's thread below
            result["error"] = e

    t = threading.Thread(target=work, daemon=True)
    t.start()
    stopped = False
    try:
        while t.is_alive():
            t.join(0.5)
            if t.is_alive() and not stopped and _stop_requested(attempts):
                # the driver's Ctrl-C: stop at the next step, which checkpoints
                stopped = True
                _uada.request_stop()
    except KeyboardInterrupt:
        # ray.cancel: stop at a checkpoint, then end the task
        _uada.request_stop()
        t.join()
        raise
    try:
        if "error" in result:
            raise result["error"]
        if result["summary"].get("interrupted_at") is not None:
            return {"stopped": True, "attempt": attempt, "step": result["summary"]["interrupted_at"]}
        files = {}
        for name in CELL_FILES:
            p = os.path.join(out, name)
            if os.path.exists(p):
                with open(p, "rb") as f:
                    files[name] = f.read()
        return {"files": files, "attempt": attempt, "node": ray.get_runtime_context().get_node_id()}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _write_cell(dir_: Path, files: Dict[str, bytes]) -> None:
    """A finished cell's files into its folder; summary.json last, so a
    cell is finished only once the rest is there."""
    dir_.mkdir(parents=True, exist_ok=True)
    for name in sorted(files, key=lambda n: n == "summary.json"):
        dst = dir_ / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = dst.parent / f".{dst.name}.tmp"
        tmp.write_bytes(files[name])
        os.replace(tmp, dst)


def _eta(done: List[float], left: int, running: int, slots: int) -> str:
    if not done or left + running == 0:
        return "-"
    per = sum(done) / len(done)
    rounds = (left + running) / max(1, slots)
    s = int(per * rounds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _stop_grid(name: str, pending: Dict[Any, Any], attempts: Any, collect: Any, stops: Dict[str, Optional[int]]) -> None:
    """Ctrl-C: raises the stop flag, waits up to ``STOP_WAIT_S`` for the
    running tasks to checkpoint and end (a second Ctrl-C stops waiting),
    then force-cancels what is left; names the step each running cell
    stopped at (its checkpoint's)."""
    n = len(pending)
    print(f"\n{name}: stopping: the running cells write a checkpoint (Ctrl-C again to stop at once)", file=sys.stderr, flush=True)
    done = 0
    try:
        ray.get(attempts.stop.remote(), timeout=30)
        deadline = time.time() + STOP_WAIT_S
        while pending and time.time() < deadline:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            done += sum(collect(ref) for ref in ready)
    except KeyboardInterrupt:
        pass
    except ray.exceptions.RayError as e:  # the flag's actor is gone: cancel below
        print(f"{name}: could not raise the stop flag ({type(e).__name__}); cancelling", file=sys.stderr)
    for ref in list(pending):
        ray.cancel(ref, force=True)
    for cell_id, step in sorted(stops.items()):
        if step is not None:
            print(f"{name}: {cell_id} stopped at step {step} (checkpointed)", file=sys.stderr)
        else:
            print(f"{name}: {cell_id} stopped before its first step (nothing to checkpoint)", file=sys.stderr)
    forced = f", {len(pending)} cancelled before they checkpointed" if pending else ""
    print(f"{name}: stopped; {n - done} cells left{forced} (run the same command again to continue)", file=sys.stderr)


def run_experiment(
    spec: "os.PathLike[str] | str",
    address: Optional[str] = None,
    *,
    out: "os.PathLike[str] | str | None" = None,
    cpus_per_cell: Optional[int] = None,
    max_retries: int = 3,
    storage: "os.PathLike[str] | str | None" = None,
    progress: bool = True,
) -> pa.Table:
    """Runs the unfinished cells of experiment ``spec`` as Ray tasks on the
    cluster at ``address`` (``None`` or ``"auto"``: ``RAY_ADDRESS`` or a
    local ``ray start``; an already initialised Ray is used as it is) and
    returns ``results.csv`` as a ``pyarrow.Table``. Raises
    :class:`uada.UadaError` naming the cells that failed (after the others
    finished and the tables were written)."""
    grid = _uada.experiment_cells(os.fspath(spec), None if out is None else os.fspath(out))
    out_dir = Path(grid["out"])
    (out_dir / "cells").mkdir(parents=True, exist_ok=True)
    cpus = int(cpus_per_cell or grid["cpus_per_cell"])
    if not ray.is_initialized():
        env = {k: os.environ[k] for k in ("UADA_PYTHON", "UADA_NO_AVX512", "UADA_NO_AVX2") if k in os.environ}
        ray.init(address=address or "auto", log_to_driver=False, runtime_env={"env_vars": env} if env else None)
    todo = [c for c in grid["cells"] if not c["finished"]]
    store = None if storage is None else os.path.abspath(os.fspath(storage))
    # the datasets through the object store, for nodes that lack the files
    data = {} if store else {d: [ray.put(Path(d).read_bytes())] for d in sorted({c["dataset"] for c in todo})}
    here = ray.get_runtime_context().get_node_id()
    attempts = _Attempts.options(
        scheduling_strategy=NodeAffinitySchedulingStrategy(node_id=here, soft=False)
    ).remote()
    task = ray.remote(_run_cell).options(num_cpus=cpus, max_retries=max_retries, retry_exceptions=False)
    cwd = os.getcwd()
    pending = {task.remote(c, store, data, attempts, cwd, cpus, grid["deterministic"]): (c, time.time()) for c in todo}
    slots = max(1, int(ray.cluster_resources().get("CPU", cpus)) // cpus)
    failed: Dict[str, str] = {}
    times: List[float] = []
    n_done, total = 0, len(todo)
    started = time.time()
    stops: Dict[str, Optional[int]] = {}

    def collect(ref: Any) -> bool:
        """One ended task's result: True where its cell finished."""
        nonlocal n_done
        cell, t0 = pending.pop(ref)
        try:
            r = ray.get(ref)
            if r.get("stopped"):
                stops[cell["id"]] = r.get("step")
                return False
            _write_cell(Path(cell["dir"]), r["files"])
            times.append(time.time() - t0)
            n_done += 1
            _uada.experiment_tables(os.fspath(spec), os.fspath(out_dir))
            return True
        except ray.exceptions.TaskCancelledError:
            return False
        except ray.exceptions.RayTaskError as e:
            failed[cell["id"]] = str(getattr(e, "cause", e)).strip().splitlines()[-1]
        except ray.exceptions.RayError as e:  # lost more often than max_retries
            failed[cell["id"]] = f"{type(e).__name__}: {str(e).strip().splitlines()[0]}"
        return False

    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                collect(ref)
            if progress:
                retries = sum(n - 1 for n in ray.get(attempts.all.remote()).values())
                left = len(pending)
                print(
                    f"\r{grid['name']}: {n_done}/{total} done, {min(left, slots)} running, {len(failed)} failed, "
                    f"{retries} retried | {time.time() - started:.0f} s, ETA {_eta(times, max(0, left - slots), min(left, slots), slots)}",
                    end="", file=sys.stderr, flush=True,
                )
    except KeyboardInterrupt:
        _stop_grid(grid["name"], pending, attempts, collect, stops)
        raise
    if progress:
        print(file=sys.stderr)
    _uada.experiment_tables(os.fspath(spec), os.fspath(out_dir))
    counts = ray.get(attempts.all.remote())
    retried = sorted(k for k, n in counts.items() if n > 1)
    if retried:
        print(f"{grid['name']}: retried after a lost worker or node: " + ", ".join(f"{k} ({counts[k]} attempts)" for k in retried), file=sys.stderr)
    if failed:
        raise _uada.UadaError(
            f"{len(failed)} of {total} cells failed (the others finished; tables written): "
            + "; ".join(f"{k}: {v}" for k, v in sorted(failed.items()))
        )
    csv = out_dir / "results.csv"
    return pacsv.read_csv(csv) if csv.exists() else pa.table({})


def main(argv: Optional[List[str]] = None) -> int:
    """``uada experiment SPEC --ray ADDRESS``'s driver (the CLI runs it)."""
    ap = argparse.ArgumentParser(prog="uada experiment --ray")
    ap.add_argument("spec")
    ap.add_argument("--address", default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--cpus-per-cell", type=int, default=None)
    ap.add_argument("--max-retries", type=int, default=3)
    ap.add_argument("--storage", default=None)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        t = run_experiment(a.spec, a.address, out=a.out, cpus_per_cell=a.cpus_per_cell, max_retries=a.max_retries,
                           storage=a.storage, progress=not a.quiet)
    except _uada.UadaError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    print(f"{t.num_rows} finished cells in the tables")
    return 0


if __name__ == "__main__":
    sys.exit(main())
