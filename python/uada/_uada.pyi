"""Type stubs of the extension module (see ``uada/__init__.py``)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Tuple, Union

import pyarrow

_Path = Union[str, "PathLike[str]"]

KEY_BLOCK_ROWS: int
"""Rows per key block: row id ``r`` draws from block ``r // KEY_BLOCK_ROWS``'s key."""

class UadaError(Exception):
    """Bad data, a bad pipeline file or a failed run (the CLI's message)."""

def read(path: _Path) -> pyarrow.Table:
    """A uada transition file as a ``pyarrow.Table`` (its own columns and types)."""

def convert(src: _Path, dst: _Path, format: Optional[str] = None, env: Optional[str] = None) -> Dict[str, Any]:
    """Converts ``src`` (format ``d4rl``, ``minari``, ``npz``, ``csv`` or ``parquet-flat``; detected when None) to a transition file; returns the report."""

def inspect(path: _Path) -> Dict[str, Any]:
    """What ``uada inspect`` reports: rows, widths, metadata, per-dimension statistics."""

def kernel() -> str:
    """The matrix kernel this process runs: ``"avx512"``, ``"avx2"``, ``"gemm-crate"`` or ``"dfdx"``."""

class RunHandle:
    """A pipeline running on a thread of its own (``uada.run`` drives it)."""
    total: int
    run_dir: str
    def steps(self) -> int: ...
    def done(self) -> bool: ...
    def stop(self) -> None: ...
    def join(self) -> Dict[str, Any]: ...

def start_run(
    text: str,
    origin: _Path,
    out: Optional[_Path] = None,
    seed: Optional[int] = None,
    resume: bool = False,
    overwrite: bool = False,
    deterministic: bool = False,
) -> RunHandle:
    """Checks a pipeline's TOML (every problem raised at once) and starts it."""

class PolicyCore:
    """A checkpoint's acting policy (``uada.Policy`` wraps it)."""
    obs_dim: int
    act_dim: int
    metadata: Dict[str, str]
    def __init__(self, path: _Path, threads: int = 1) -> None: ...
    def predict(self, obs: pyarrow.Array, rows: int) -> pyarrow.Array: ...
    def reseed(self, seed: int) -> None: ...
    def normalized_score(self, mean_return: float) -> Optional[float]: ...

class CriticCore:
    """A checkpoint's critics (``uada.Critic`` wraps it)."""
    obs_dim: int
    act_dim: int
    metadata: Dict[str, str]
    def __init__(self, path: _Path, threads: int = 1) -> None: ...
    def q(self, obs: pyarrow.Array, act: pyarrow.Array, rows: int) -> Tuple[pyarrow.Array, pyarrow.Array]: ...
    def variance(
        self,
        obs: pyarrow.Array,
        act: pyarrow.Array,
        rows: int,
        mc_samples: int,
        of: str,
        sigma2: float,
        seed: int,
        reward: Optional[pyarrow.Array] = None,
        next_obs: Optional[pyarrow.Array] = None,
        terminal: Optional[pyarrow.Array] = None,
    ) -> pyarrow.Array: ...

def export(
    input: _Path, output: _Path, format: str = "minari", storage: str = "hdf5", dataset_id: Optional[str] = None, force: bool = False
) -> Dict[str, Any]:
    """Exports a transition file as a Minari folder or a D4RL HDF5 file (``uada export``)."""

def run_experiment(spec: _Path, out: Optional[_Path] = None, jobs: Optional[int] = None) -> str:
    """Runs a grid on this machine (``uada experiment``); returns its folder."""

def step_sizes(vars: pyarrow.Array, augment: str) -> pyarrow.Array:
    """ε of Eq. 4 for each variance, with the ``[augment]`` keys of ``augment`` (TOML)."""

def report(folders: List[_Path], out: _Path, reps: int = 50000, seed: int = 0) -> Dict[str, Any]:
    """Aggregate statistics over experiment folders (``uada report``), written to ``out``; returns the report."""

class Augmenter:
    """A trained checkpoint's offline augmenter (``uada augment``).

    Each record depends only on the checkpoint, the parameters, the seed,
    its row id and its copy, so any split of the data into batches gives
    the records of one ``uada augment`` over the whole file.
    """

    def __init__(
        self,
        checkpoint: _Path,
        method: str = "uada",
        mc_samples: int = 100,
        lam: float = 1e-4,
        epsilon_max: float = 1e-3,
        var_floor: float = 1e-2,
        direction: str = "gradient",
        seed: int = 0,
        threads: Optional[int] = None,
        copies: int = 1,
    ) -> None: ...
    @property
    def dims(self) -> Tuple[int, int]:
        """``(obs_dim, act_dim)`` of the checkpoint."""
    def __call__(self, batch: Union[pyarrow.Table, pyarrow.RecordBatch], first_row: int = 0) -> pyarrow.Table:
        """The augmented records (with provenance) of a batch in the transition schema.

        Row ids come from a ``row_id`` column when the batch has one, else
        ``first_row, first_row + 1, ...``; they become the records' ``parent``.
        """

def experiment_cells(spec: _Path, out: Optional[_Path] = None) -> Dict[str, Any]:
    """An experiment's expanded grid: name, out, jobs, cpus_per_cell and the cells (index, id, dir, toml, dataset, finished)."""

def run_cell(toml: str, out: _Path, dataset: Optional[_Path] = None, threads: int = 2, deterministic: bool = False) -> Dict[str, Any]:
    """Runs one cell's pipeline into ``out`` (resuming a checkpoint there); returns its summary."""

def experiment_tables(spec: _Path, out: Optional[_Path] = None) -> str:
    """Writes results.csv, results.md and the plots from the finished cells; returns the folder."""

def request_stop() -> None:
    """Stops the pipelines running in this process at their next step, with a checkpoint."""

def clear_stop() -> None:
    """Clears request_stop()."""
