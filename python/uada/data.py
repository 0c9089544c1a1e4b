"""Datasets and experiment grids from Python.

- :class:`Dataset` -- a transition file: from a file, from NumPy arrays,
  from a Minari dataset or a D4RL file; its table, episodes, report and
  export
- :func:`experiment` -- an experiment grid run on this machine, its
  ``results.csv`` as a table

The examples in these docstrings are doctests; they run from the
repository root, on the shipped Pendulum data.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Union

import numpy as np
import pyarrow as pa

from . import _uada
from ._uada import UadaError

PathLike = Union[str, "os.PathLike[str]"]

__all__ = ["Dataset", "experiment"]


def _array(x: Any, name: str, ndim: int, rows: Optional[int] = None, width: Optional[int] = None) -> np.ndarray:
    a = np.asarray(x)
    if a.dtype.kind not in "fiub":
        raise UadaError(f"{name}: dtype {a.dtype}; expected numbers or booleans")
    if a.ndim == 2 and ndim == 1 and a.shape[1] == 1:
        a = a[:, 0]
    if a.ndim != ndim:
        raise UadaError(f"{name}: {a.ndim} dimensions (shape {a.shape}); expected {ndim}")
    if rows is not None and a.shape[0] != rows:
        raise UadaError(f"{name}: {a.shape[0]} rows; expected {rows}, as many as obs")
    if width is not None and a.shape[1] != width:
        raise UadaError(f"{name}: width {a.shape[1]}; expected {width}, obs's")
    return a


class Dataset:
    """A uada transition file (the schema ``uada convert`` writes)."""

    def __init__(self, path: PathLike):
        self.path = Path(os.fspath(path))
        self._table: Optional[pa.Table] = None

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r})"

    @classmethod
    def from_file(cls, path: PathLike) -> "Dataset":
        """An existing transition file, checked as ``uada inspect`` checks it.

        >>> import uada
        >>> uada.Dataset.from_file("data/pendulum-medium-v0.parquet")
        Dataset('data/pendulum-medium-v0.parquet')
        >>> uada.Dataset.from_file("data/README.md")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        uada.UadaError: data/README.md: not a readable Parquet file: ...
        """
        _uada.inspect(os.fspath(path))
        return cls(path)

    @classmethod
    def from_numpy(
        cls,
        obs: Any,
        actions: Any,
        rewards: Any,
        next_obs: Any,
        terminals: Any,
        timeouts: Any,
        *,
        env: Optional[str] = None,
        path: Optional[PathLike] = None,
    ) -> "Dataset":
        """Writes NumPy arrays (D4RL's layout: one row per transition, in
        episode order) as a transition file at ``path`` (default: a new
        file in a temporary folder) through ``uada convert``'s ``npz``
        reader. ``env`` names the environment. Bad shapes or dtypes are
        refused naming the argument.

        >>> import numpy as np, uada
        >>> rng = np.random.default_rng(0)
        >>> obs = rng.normal(size=(400, 3)).astype(np.float32)
        >>> done = np.zeros(400, dtype=bool)
        >>> timeouts = (np.arange(400) % 200 == 199)
        >>> ds = uada.Dataset.from_numpy(obs[:-1], rng.uniform(-2, 2, (399, 1)),
        ...                              rng.normal(size=399), obs[1:], done[:-1],
        ...                              timeouts[:-1], env="Pendulum-v1")
        >>> ds.table.num_rows, len(ds.episodes())
        (399, 2)
        >>> uada.Dataset.from_numpy(obs, obs[:, :1], done[:10], obs, done, done)
        Traceback (most recent call last):
        ...
        uada.UadaError: rewards: 10 rows; expected 400, as many as obs
        """
        o = _array(obs, "obs", 2)
        n, od = o.shape
        a = _array(actions, "actions", 2, n)
        r = _array(rewards, "rewards", 1, n)
        s2 = _array(next_obs, "next_obs", 2, n, od)
        d = _array(terminals, "terminals", 1, n)
        t = _array(timeouts, "timeouts", 1, n)
        out = Path(os.fspath(path)) if path is not None else Path(tempfile.mkdtemp(prefix="uada-dataset-")) / "dataset.parquet"
        with tempfile.TemporaryDirectory(prefix="uada-npz-") as tmp:
            npz = Path(tmp) / "arrays.npz"
            np.savez(
                npz,
                observations=o.astype(np.float32),
                actions=a.astype(np.float32),
                rewards=r.astype(np.float32),
                next_observations=s2.astype(np.float32),
                terminals=d.astype(bool),
                timeouts=t.astype(bool),
            )
            _uada.convert(os.fspath(npz), os.fspath(out), "npz", env)
        return cls(out)

    @classmethod
    def from_minari(cls, src: PathLike, path: PathLike) -> "Dataset":
        """A Minari dataset folder converted to a transition file at ``path``."""
        _uada.convert(os.fspath(src), os.fspath(path), "minari", None)
        return cls(path)

    @classmethod
    def from_d4rl(cls, src: PathLike, path: PathLike, env: Optional[str] = None) -> "Dataset":
        """A D4RL HDF5 file converted to a transition file at ``path``."""
        _uada.convert(os.fspath(src), os.fspath(path), "d4rl", env)
        return cls(path)

    @property
    def table(self) -> pa.Table:
        """The file as a ``pyarrow.Table`` (read once, over uada's buffers).

        >>> import uada
        >>> t = uada.Dataset("data/pendulum-medium-v0.parquet").table
        >>> t.num_rows, t.column_names[:4]
        (100000, ['obs', 'action', 'reward', 'next_obs'])
        """
        if self._table is None:
            self._table = _uada.read(os.fspath(self.path))
        return self._table

    def episodes(self) -> List[pa.Table]:
        """The table cut into its episodes (by the ``episode`` column, in
        file order), each a zero-copy slice.

        >>> import uada
        >>> eps = uada.Dataset("data/pendulum-medium-v0.parquet").episodes()
        >>> len(eps), eps[0].num_rows
        (500, 200)
        """
        ep = self.table.column("episode").to_numpy()
        if len(ep) == 0:
            return []
        cuts = np.flatnonzero(ep[1:] != ep[:-1]) + 1
        starts = np.concatenate([[0], cuts])
        ends = np.concatenate([cuts, [len(ep)]])
        return [self.table.slice(int(s), int(e - s)) for s, e in zip(starts, ends)]

    def inspect(self) -> Dict[str, Any]:
        """What ``uada inspect`` reports.

        >>> import uada
        >>> report = uada.Dataset("data/pendulum-medium-v0.parquet").inspect()
        >>> report["rows"], report["obs_dim"], report["act_dim"]
        (100000, 3, 1)
        """
        return _uada.inspect(os.fspath(self.path))

    def export(
        self,
        output: PathLike,
        format: str = "minari",
        *,
        storage: str = "hdf5",
        dataset_id: Optional[str] = None,
        force: bool = False,
    ) -> Dict[str, Any]:
        """Writes the dataset as a Minari folder (``format="minari"``,
        ``storage`` hdf5, arrow or parquet) or a D4RL HDF5 file (``"d4rl"``),
        as ``uada export``; an existing output is replaced only with
        ``force``. Returns the episodes and steps written.

        >>> import tempfile, uada
        >>> ds = uada.Dataset("data/pendulum-medium-v0.parquet")
        >>> out = tempfile.mkdtemp() + "/pendulum-medium-v0"
        >>> written = ds.export(out, storage="arrow")
        >>> written["episodes"], written["steps"]
        (500, 100000)
        >>> ds.export(out)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        uada.UadaError: /tmp/.../pendulum-medium-v0: exists; pass --force to replace it ...
        """
        return _uada.export(os.fspath(self.path), os.fspath(output), format, storage, dataset_id, force)


def experiment(spec: PathLike, jobs: Optional[int] = None, out: Optional[PathLike] = None) -> pa.Table:
    """Runs an experiment grid on this machine (as ``uada experiment``:
    ``jobs`` cells at a time, finished cells kept) and returns its
    ``results.csv`` as a ``pyarrow.Table``. ``uada.ray.run_experiment``
    runs the same grid on a Ray cluster.

    >>> import os, tempfile, uada
    >>> d = tempfile.mkdtemp()
    >>> spec = os.path.join(d, "grid.toml")
    >>> with open(spec, "w") as f:
    ...     _ = f.write(f'''
    ... name = "tiny-grid"
    ... base = "{os.path.abspath("pipelines/quickstart.toml")}"
    ... datasets = ["{os.path.abspath("data/pendulum-medium-v0.parquet")}"]
    ... learners = ["td3bc"]
    ... augmenters = ["none", "gaussian"]
    ... seeds = [0, 1]
    ... [overrides.learner]
    ... steps = 100
    ... hidden = [32, 32]
    ... [overrides.eval]
    ... every = 100
    ... episodes = 1
    ... ''')
    >>> results = uada.experiment(spec, out=os.path.join(d, "grid"))
    >>> results.num_rows, sorted(set(results.column("augmenter").to_pylist()))
    (4, ['gaussian', 'none'])
    """
    import pyarrow.csv as csv

    _uada.clear_stop()  # a stop asked of an earlier run does not stop this grid
    folder = _uada.run_experiment(os.fspath(spec), None if out is None else os.fspath(out), jobs)
    return csv.read_csv(Path(folder) / "results.csv")
