"""uada from Python: uncertainty-aware data augmentation (UADA) for offline RL.

The data path and the offline augmenter of the ``uada`` Rust crate, over
Arrow: tables go in and out through the Arrow C Data Interface without
copying their columns.

- :func:`read` -- a uada transition file as a ``pyarrow.Table``
- :func:`convert` -- D4RL/Minari HDF5, ``.npz``, CSV or flat Parquet to a
  transition file
- :func:`inspect` -- what ``uada inspect`` reports, as a ``dict``
- :class:`Augmenter` -- a trained checkpoint's augmenter for Arrow batches
  (what ``uada augment`` runs)
- :func:`run` -- run a pipeline (a file, TOML text or a dict, keys
  overridden by table), returning a :class:`Run`
- :class:`Policy`, :class:`Critic` -- a trained checkpoint's policy and
  critics on NumPy rows; :func:`evaluate` -- its episodes in Gymnasium
- :class:`Dataset` -- a transition file from a file, NumPy arrays, Minari
  or D4RL; its table, episodes, report and export
- :func:`experiment` -- an experiment grid on this machine, its results
  as a table
- :mod:`uada.ray` -- the augmenter on a Ray cluster (Ray Data)

Errors are raised as :class:`UadaError` with the CLI's message, which names
the file, column, row or key at fault.
"""

from ._uada import KEY_BLOCK_ROWS, Augmenter, UadaError, convert, inspect, kernel, read, report
from .data import Dataset, experiment
from .training import Critic, Policy, Run, evaluate, run

__all__ = [
    "Augmenter",
    "Critic",
    "Dataset",
    "KEY_BLOCK_ROWS",
    "Policy",
    "Run",
    "UadaError",
    "convert",
    "evaluate",
    "experiment",
    "inspect",
    "kernel",
    "read",
    "report",
    "run",
]
