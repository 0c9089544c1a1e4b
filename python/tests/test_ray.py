"""uada.ray on a real local Ray cluster (ray.init(num_cpus=2))."""

import signal

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import ray  # a test requirement: tests/run.sh installs ray[data]

import uada
import uada.ray
from conftest import PENDULUM, cli


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def parts(tmp_path_factory):
    """16,000 pendulum rows as 8 Parquet files (two row groups each), and
    the same rows as one concatenated file."""
    d = tmp_path_factory.mktemp("parts")
    t = pq.read_table(PENDULUM).slice(0, 16000)
    files = []
    for i in range(8):
        f = d / f"part-{i}.parquet"
        pq.write_table(t.slice(2000 * i, 2000), f, row_group_size=1000)
        files.append(f)
    whole = d / "whole.parquet"
    pq.write_table(t, whole, row_group_size=5000)
    return files, whole


def by_parent(t):
    rows = sorted(zip(t.column("parent").to_pylist(), range(t.num_rows)))
    return t.take(pa.array([i for _, i in rows]))


def test_augment_dataset_equals_uada_augment_on_the_concatenated_file(cluster, parts, checkpoint, uada_bin, tmp_path):
    files, whole = parts
    want = tmp_path / "cli.parquet"
    cli(uada_bin, "augment", whole, "--checkpoint", checkpoint, "-o", want, "--mc-samples", 10, "--seed", 4, "--quiet")
    ds = uada.ray.read_transitions(files)
    aug = uada.ray.augment_dataset(ds, checkpoint, mc_samples=10, seed=4, concurrency=2, batch_size=3000)
    got = aug.to_arrow() if hasattr(aug, "to_arrow") else pa.concat_tables(ray.get(aug.to_arrow_refs()))
    want_t = pq.read_table(want)
    parents = got.column("parent").to_pylist()
    assert len(parents) == len(set(parents)) == 16000, "parent ids must be unique across blocks"
    assert sorted(parents) == list(range(16000))
    g, w = by_parent(got), by_parent(want_t)
    for name in w.schema.names:
        assert g.column(name).to_pylist() == w.column(name).to_pylist(), f"column {name} differs"



def test_augment_dataset_refuses_a_checkpoint_without_dropout_on_the_driver(cluster, parts, baseline_checkpoint):
    files, _ = parts
    ds = uada.ray.read_transitions(files)
    with pytest.raises(uada.UadaError, match=r"dropout 0.*\[learner\] dropout"):
        uada.ray.augment_dataset(ds, baseline_checkpoint, mc_samples=4, concurrency=2)


class _Deadline:
    """Fails the test (instead of hanging CI) if the block takes too long."""

    def __init__(self, seconds):
        self.seconds = seconds

    def _fire(self, *_):
        raise TimeoutError(f"no result after {self.seconds} s: a Ray task waits for CPUs that actors hold")

    def __enter__(self):
        self.old = signal.signal(signal.SIGALRM, self._fire)
        signal.alarm(self.seconds)

    def __exit__(self, *_):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)


def test_written_dataset_reads_back(cluster, parts, checkpoint, tmp_path):
    files, _ = parts
    ds = uada.ray.read_transitions(files[:2])
    out = tmp_path / "aug"
    # one actor holding both CPUs of the cluster: the reads must still run
    aug = uada.ray.augment_dataset(ds, checkpoint, method="adversarial", concurrency=1, threads_per_actor=2)
    with _Deadline(180):
        aug.repartition(1).write_parquet(str(out))
    written = sorted(out.glob("*.parquet"))
    assert len(written) == 1
    info = uada.inspect(written[0])
    assert info["rows"] == 4000
    assert info["metadata"].get("uada.env") == "Pendulum-v1", "the input's metadata travels with the records"
    # and a pipeline trains on it
    p = tmp_path / "p.toml"
    p.write_text(f'[dataset]\npath = "{written[0]}"\n[augment]\nmethod = "none"\n[learner]\nsteps = 50\nbatch_size = 32\nhidden = [16, 16]\n[eval]\nevery = 50\nepisodes = 1\n')
    assert uada.run(p, out=tmp_path / "run", progress=False).summary["steps"] == 50


def test_missing_row_ids_are_named(cluster, small, checkpoint):
    ds = ray.data.from_arrow(uada.read(small).slice(0, 100))
    with pytest.raises(Exception, match="row_id"):
        uada.ray.augment_dataset(ds, checkpoint, mc_samples=4).materialize()
