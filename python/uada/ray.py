"""uada's offline augmenter on a Ray cluster, through Ray Data.

The shape is RLlib's offline API: Parquet read by Ray Data, batches
transformed by a callable class in ``map_batches``; here the class holds a
:class:`uada.Augmenter`, so each actor loads the checkpoint once.

    import ray, uada.ray
    ray.init()                                   # or ray.init(address="auto")
    ds = uada.ray.read_transitions(["part-0.parquet", "part-1.parquet"])
    aug = uada.ray.augment_dataset(ds, "run/checkpoint.safetensors", mc_samples=100, concurrency=4)
    aug.write_parquet("augmented/")              # `uada run` reads it back

Row ids: a record's ``parent`` is its source row's id, which must be unique
across the whole dataset, so it cannot come from a block-local counter.
:func:`read_transitions` gives every row a ``row_id`` column: its position
in the concatenation of the files, in the order given (the files' row group
sizes come from their footers, read on the driver). :func:`augment_dataset`
requires that column. Because each record depends only on the checkpoint,
the parameters, the seed, its row id and its copy (see ``uada.Augmenter``),
the augmented dataset holds exactly the records ``uada augment`` writes for
the concatenated file with the same seed, whatever the blocks, batches,
actors or nodes: only their order differs.

Grids: :func:`run_experiment` runs ``uada experiment``'s cells as Ray tasks
(see :mod:`uada.ray_grid`).

Ray is an optional dependency (``pip install "uada[ray]"``); importing this
module without it raises ImportError with that advice.
"""

from __future__ import annotations

import os
from typing import Any, Dict, Iterable, List, Optional, Union

import pyarrow as pa
import pyarrow.parquet as pq

try:
    import ray
    import ray.data
except ImportError as e:  # pragma: no cover - exercised only without ray
    raise ImportError('uada.ray needs Ray Data: pip install "uada[ray]" (or "ray[data]")') from e

import uada

ROW_ID = "row_id"
"""The column that carries each row's global id."""

_Paths = Union[str, "os.PathLike[str]", Iterable[Union[str, "os.PathLike[str]"]]]


def _files(paths: _Paths) -> List[str]:
    """Parquet files of ``paths`` (files, or folders whose ``*.parquet`` are taken in name order)."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: List[str] = []
    for p in paths:
        p = os.fspath(p)
        if os.path.isdir(p):
            out.extend(os.path.join(p, f) for f in sorted(os.listdir(p)) if f.endswith(".parquet"))
        else:
            out.append(p)
    if not out:
        raise uada.UadaError(f"{paths!r}: no Parquet files; expected files or folders of *.parquet")
    return out


def _row_groups(files: List[str]) -> List[Dict[str, Any]]:
    """One work item per row group: its file, index and first global row id."""
    items, first = [], 0
    for f in files:
        try:
            md = pq.ParquetFile(f).metadata
        except (OSError, pa.ArrowException) as e:
            raise uada.UadaError(f"{f}: not a readable Parquet file ({e})") from e
        for g in range(md.num_row_groups):
            items.append({"path": f, "row_group": g, "first_row": first})
            first += md.row_group(g).num_rows
    return items


def _read_row_groups(items: pa.Table) -> pa.Table:
    """The transitions of a batch of work items, each row with its ``row_id``."""
    parts = []
    for path, g, first in zip(items["path"].to_pylist(), items["row_group"].to_pylist(), items["first_row"].to_pylist()):
        t = pq.ParquetFile(path).read_row_group(g)
        parts.append(t.append_column(ROW_ID, pa.array(range(first, first + t.num_rows), type=pa.uint64())))
    return pa.concat_tables(parts)


def read_transitions(paths: _Paths) -> "ray.data.Dataset":
    """A Ray dataset of uada transition files with a global ``row_id`` column.

    One read task per row group (run by Ray wherever it schedules them, and
    reserving no CPU), so the files are read in parallel and rows keep their
    ids on any block.
    """
    items = _row_groups(_files(paths))
    ds = ray.data.from_items(items, override_num_blocks=max(1, len(items)))
    # The read tasks reserve no CPU: augmenting actors may hold every CPU
    # of the cluster (one actor with all cores is a natural setting), and a
    # read that waited for a CPU would then never run. Reads are short
    # next to the augmentation they feed.
    return ds.map_batches(_read_row_groups, batch_format="pyarrow", batch_size=1, num_cpus=0)


class _AugmentBatches:
    """The callable class of ``map_batches``: one checkpoint load per actor."""

    def __init__(self, checkpoint: str, threads: Optional[int], params: Dict[str, Any]):
        self.augmenter = uada.Augmenter(checkpoint, threads=threads, **params)

    def __call__(self, batch: pa.Table) -> pa.Table:
        if ROW_ID not in batch.column_names:
            raise uada.UadaError(
                f"column `{ROW_ID}`: missing; augment_dataset needs every row's global id "
                "(read the data with uada.ray.read_transitions, or add a uint64 row_id column)"
            )
        return self.augmenter(batch)


def augment_dataset(
    ds: "ray.data.Dataset",
    checkpoint: Union[str, "os.PathLike[str]"],
    *,
    concurrency: int = 1,
    threads_per_actor: Optional[int] = None,
    batch_size: Optional[int] = None,
    **params: Any,
) -> "ray.data.Dataset":
    """The augmented records of ``ds`` (transitions with a ``row_id`` column).

    ``params`` are :class:`uada.Augmenter`'s (``method``, ``mc_samples``,
    ``lam``, ``epsilon_max``, ``var_floor``, ``direction``, ``seed``,
    ``copies``). ``concurrency`` actors each reserve ``threads_per_actor``
    CPUs (default 1) and run the augmenter on that many threads;
    ``batch_size`` rows per call (default: uada's key block, 16384).
    The checkpoint path must be readable on every node (a shared file
    system or object store mount).
    """
    threads = threads_per_actor or 1
    path = os.fspath(checkpoint)
    # fail on the driver, with uada's message, before any actor starts
    uada.Augmenter(path, threads=1, **params)
    return ds.map_batches(
        _AugmentBatches,
        fn_constructor_kwargs={"checkpoint": path, "threads": threads, "params": params},
        batch_format="pyarrow",
        batch_size=batch_size or uada.KEY_BLOCK_ROWS,
        concurrency=concurrency,
        num_cpus=threads,
    )


from .ray_grid import run_experiment  # noqa: E402  (needs ray, imported above)
