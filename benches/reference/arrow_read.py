"""pyarrow reference for `uada bench --reference PYTHON`: reads a transition
file (obs/next_obs/action FixedSizeList<Float32>, scalars) into contiguous
numpy arrays on 2 threads, as uada's "parquet read into the store" row does
into its columns. Prints {"rows_per_s": ...}; {"skipped": ...} without
pyarrow.

usage: arrow_read.py FILE [REPEATS]
"""
import json
import sys
import time

try:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq
except ImportError:
    print(json.dumps({"skipped": "pyarrow is not installed"}))
    sys.exit(3)

pa.set_cpu_count(2)
pa.set_io_thread_count(2)


def columns(table):
    out = {}
    for name in table.column_names:
        col = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(col.type):
            out[name] = np.ascontiguousarray(col.flatten().to_numpy().reshape(len(col), col.type.list_size))
        else:
            out[name] = np.ascontiguousarray(col.to_numpy(zero_copy_only=False))
    return out


def main():
    path = sys.argv[1]
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    best = 0.0
    rows = 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        table = pq.read_table(path, use_threads=True)
        cols = columns(table)
        rows = len(cols["reward"])
        best = max(best, rows / (time.perf_counter() - t0))
    print(json.dumps({"pyarrow": pa.__version__, "rows": rows, "rows_per_s": best}))


main()
