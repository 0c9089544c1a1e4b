"""The Python package against pyarrow and against the uada CLI."""

import os

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

import uada
from conftest import PENDULUM, ROOT, cli

SHIPPED = sorted((ROOT / "data").glob("*.parquet")) + [ROOT / "data" / "mujoco" / "hopper-medium-v0.parquet"]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_read_equals_pyarrow(path):
    ours, theirs = uada.read(path), pq.read_table(path)
    assert ours.num_rows == theirs.num_rows > 0
    assert ours.schema.names == theirs.schema.names
    assert ours.equals(theirs), f"{path.name}: uada.read differs from pyarrow.parquet.read_table"


def test_read_names_the_file_and_the_problem(tmp_path):
    bad = tmp_path / "not-parquet.parquet"
    bad.write_bytes(b"this is not a parquet file")
    with pytest.raises(uada.UadaError, match="not-parquet.parquet"):
        uada.read(bad)
    with pytest.raises(uada.UadaError, match="missing.parquet"):
        uada.read(tmp_path / "missing.parquet")


def columns(t):
    """A table's columns as Python lists (dictionary columns as their values)."""
    return {n: t.column(n).to_pylist() for n in t.schema.names}


def test_augmenter_equals_uada_augment_row_for_row(tmp_path, small, checkpoint, uada_bin):
    out = tmp_path / "cli.parquet"
    cli(uada_bin, "augment", small, "--checkpoint", checkpoint, "-o", out, "--mc-samples", 10, "--seed", 7, "--copies", 2, "--quiet")
    want = pq.read_table(out)
    aug = uada.Augmenter(checkpoint, mc_samples=10, seed=7, copies=2)
    assert aug.dims == (3, 1)
    # the file's own row groups as the batches: the same order as the CLI's
    batches = pq.ParquetFile(small)
    got = pa.concat_tables(
        aug(batches.read_row_group(g), first_row=2000 * g) for g in range(batches.num_row_groups)
    )
    assert got.num_rows == want.num_rows == 12000
    assert columns(got) == columns(want)
    assert set(got.column("origin").to_pylist()) == {"uada"}
    assert pc.min(got.column("uncertainty")).as_py() > 0
    # other batches (one table of every row) give the same records
    whole = aug(uada.read(small))
    key = lambda t: sorted(zip(t.column("parent").to_pylist(), t.column("obs").to_pylist()))
    assert key(whole) == key(want)


def test_unchanged_columns_cross_without_a_copy(small, checkpoint):
    table = uada.read(small)
    batch = table.to_batches()[0]
    out = uada.Augmenter(checkpoint, mc_samples=10)(batch)
    assert out.num_rows == batch.num_rows

    def address(col):
        arr = col.chunk(0) if isinstance(col, pa.ChunkedArray) else col
        if isinstance(arr, pa.FixedSizeListArray):
            arr = arr.values
        return arr.buffers()[1].address

    for name in ["action", "reward", "next_obs", "episode", "step"]:
        assert address(out.column(name)) == address(batch.column(name)), f"{name} was copied"
    assert address(out.column("obs")) != address(batch.column("obs")), "obs holds the new states"


def test_bad_input_raises_naming_the_column(small, checkpoint):
    aug = uada.Augmenter(checkpoint, mc_samples=4)
    t = uada.read(small).slice(0, 100)
    with pytest.raises(uada.UadaError, match="reward"):
        aug(t.drop_columns(["reward"]))
    with pytest.raises(uada.UadaError, match="row_id"):
        aug(t.append_column("row_id", pa.array(range(-1, 99), type=pa.int64())))
    wide = t.set_column(0, "obs", pa.array([[0.0] * 5] * 100, type=pa.list_(pa.float32(), 5)))
    wide = wide.set_column(3, "next_obs", wide.column("obs"))
    with pytest.raises(uada.UadaError, match="checkpoint"):
        aug(wide)
    with pytest.raises(uada.UadaError, match="method"):
        uada.Augmenter(checkpoint, method="mixup")
    with pytest.raises(uada.UadaError, match="mc_samples"):
        uada.Augmenter(checkpoint, mc_samples=0)


def test_uada_refuses_a_checkpoint_whose_critics_have_no_dropout(small, baseline_checkpoint):
    with pytest.raises(uada.UadaError, match=r"dropout 0.*\[learner\] dropout") as e:
        uada.Augmenter(baseline_checkpoint, method="uada", mc_samples=4)
    assert "checkpoint.safetensors" in str(e.value)
    # S4RL's augmenters need no dropout and run on the same checkpoint.
    out = uada.Augmenter(baseline_checkpoint, method="gaussian", seed=3)(uada.read(small).slice(0, 200))
    assert out.num_rows == 200


def test_row_ids_come_from_the_row_id_column(small, checkpoint):
    aug = uada.Augmenter(checkpoint, mc_samples=10, seed=2)
    t = uada.read(small)
    sequential = aug(t.slice(1000, 500), first_row=1000)
    ids = pa.array(range(1000, 1500), type=pa.uint64())
    by_column = aug(t.slice(1000, 500).append_column("row_id", ids))
    assert columns(sequential) == columns(by_column)
    assert by_column.column("parent").to_pylist() == list(range(1000, 1500))


def test_convert_and_inspect(tmp_path):
    out = tmp_path / "flat.parquet"
    report = uada.convert(ROOT / "data" / "fixtures" / "flat-small.csv", out, env="Pendulum-v1")
    assert report["rows_out"] > 0 and report["format"] == "csv"
    info = uada.inspect(out)
    assert info["rows"] == report["rows_out"]
    assert uada.read(out).num_rows == report["rows_out"]
    with pytest.raises(uada.UadaError, match="bad-missing-column.csv"):
        uada.convert(ROOT / "data" / "fixtures" / "bad-missing-column.csv", tmp_path / "x.parquet")
    assert not (tmp_path / "x.parquet").exists()
    with pytest.raises(uada.UadaError, match="format"):
        uada.convert(ROOT / "data" / "fixtures" / "flat-small.csv", tmp_path / "y.parquet", format="xlsx")


def test_run_returns_the_summary_and_names_bad_keys(tmp_path, small):
    p = tmp_path / "bad.toml"
    p.write_text(f'[dataset]\npath = "{small}"\n[learner]\nstepz = 5\n')
    with pytest.raises(uada.UadaError, match="stepz"):
        uada.run(p, out=tmp_path / "never")


def test_kernel_names_the_matrix_kernel():
    # AVX-512 where the CPU has it, else AVX2 + FMA, else the gemm crate.
    flags = open("/proc/cpuinfo").read().split()
    want = "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags and "fma" in flags else "gemm-crate"
    if os.environ.get("UADA_NO_AVX512") or os.environ.get("UADA_NO_AVX2"):
        pytest.skip("a UADA_NO_* variable changes the choice")
    assert uada.kernel() == want
