"""Train, load, act and evaluate from Python, the way a notebook works.

- :func:`run` -- run a pipeline given as a path, a TOML string or a dict of
  its tables, with keys overridden by table; returns a :class:`Run`
- :class:`Policy` -- a checkpoint's acting policy on NumPy observations
- :class:`Critic` -- a checkpoint's critics: Q values and UADA's MC-dropout
  variance and step size for your own states
- :func:`evaluate` -- a policy's episodes in a Gymnasium environment,
  in this process

Rows cross into the Rust core as Arrow arrays over the NumPy buffers (no
copy for contiguous ``float32``), and the outputs come back as NumPy views
of the Rust buffers; every call releases the GIL.

The examples in these docstrings are doctests; they run from the
repository root, on the shipped Pendulum data:

>>> import tempfile, uada
>>> cfg = {"dataset": {"path": "data/pendulum-medium-v0.parquet"},
...        "augment": {"method": "none"},
...        "learner": {"steps": 200, "batch_size": 64, "hidden": [32, 32]},
...        "eval": {"every": 100, "episodes": 1}}
>>> run = uada.run(cfg, out=tempfile.mkdtemp() + "/run", progress=False)
>>> policy = run.policy()
>>> policy.predict([0.0, 1.0, 0.0]).shape
(1,)
>>> round(uada.evaluate(policy, episodes=2)["normalized_score"]) > -50
True
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import pyarrow as pa

from . import _uada
from ._uada import UadaError

PathLike = Union[str, "os.PathLike[str]"]

__all__ = ["Run", "Policy", "Critic", "run", "evaluate"]


# ---------------------------------------------------------------- pipelines

def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, os.PathLike):
        return json.dumps(os.fspath(v))
    raise UadaError(f"a value of type {type(v).__name__} ({v!r}) has no TOML form; use a number, string, bool or list")


def _to_toml(tables: Mapping[str, Any]) -> str:
    """A pipeline file from a dict of its tables (top-level keys first)."""
    top = [f"{k} = {_toml_value(v)}" for k, v in tables.items() if not isinstance(v, Mapping)]
    out = ["\n".join(top)] if top else []
    for name, table in tables.items():
        if isinstance(table, Mapping):
            out.append(f"[{name}]\n" + "\n".join(f"{k} = {_toml_value(v)}" for k, v in table.items()))
    return "\n\n".join(out) + "\n"


def _tables_of(config: Union[PathLike, str, Mapping[str, Any]]) -> Tuple[Dict[str, Any], Path]:
    """The pipeline's tables and the path that names it in errors."""
    try:
        import tomllib
    except ImportError:  # before Python 3.11: the same parser as a package
        import tomli as tomllib  # type: ignore[no-redef]

    if isinstance(config, Mapping):
        return {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in config.items()}, Path("<dict>.toml")
    text_like = isinstance(config, str) and ("\n" in config or "[" in config)
    if text_like:
        origin = Path("<string>.toml")
        text = str(config)
    else:
        origin = Path(os.fspath(config))
        try:
            text = origin.read_text()
        except OSError as e:
            raise UadaError(f"{origin}: {e.strerror}") from None
    try:
        return tomllib.loads(text), origin
    except tomllib.TOMLDecodeError as e:
        raise UadaError(f"{origin}: {e}") from None


class Run:
    """A finished (or interrupted) run: its folder, summary and metrics."""

    def __init__(self, folder: Path, summary: Dict[str, Any]):
        self.folder = Path(folder)
        self.summary = summary

    def __repr__(self) -> str:
        score = self.summary.get("final_score")
        return f"Run({str(self.folder)!r}, steps={self.summary.get('steps')}, final_score={score})"

    @property
    def interrupted(self) -> bool:
        """Whether the run stopped early (Ctrl-C); `run(..., resume=True)` continues it."""
        return self.summary.get("interrupted_at") is not None

    @property
    def metrics(self) -> pa.Table:
        """``metrics.jsonl`` as a table, one row per line (``kind`` is
        ``train`` or ``eval``); a key a line lacks is null there.

        >>> import tempfile, uada
        >>> r = uada.run("pipelines/quickstart.toml", out=tempfile.mkdtemp() + "/run",
        ...              progress=False, learner={"steps": 200, "hidden": [32, 32]},
        ...              eval={"every": 100, "episodes": 1})
        >>> import pyarrow.compute as pc
        >>> evals = r.metrics.filter(pc.equal(r.metrics.column("kind"), "eval"))
        >>> evals.column("step").to_pylist()
        [100, 200]
        """
        path = self.folder / "metrics.jsonl"
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        for r in rows:
            r.pop("histograms", None)
        keys: Dict[str, None] = {}
        for r in rows:
            keys.update(dict.fromkeys(r))
        return pa.table({k: [r.get(k) for r in rows] for k in keys})

    def metrics_polars(self) -> Any:
        """:attr:`metrics` as a ``polars.DataFrame`` (zero-copy from Arrow)."""
        import polars as pl

        return pl.from_arrow(self.metrics)

    def policy(self, threads: int = 1) -> "Policy":
        """The run's trained policy."""
        return Policy.load(self.folder, threads=threads)

    def critic(self, threads: int = 1) -> "Critic":
        """The run's trained critics."""
        return Critic.load(self.folder, threads=threads)


def _progress(total: int, disable: bool):
    """A tqdm bar (terminal or Jupyter, ``tqdm.auto``) when tqdm is
    installed, else a plain line on stderr."""
    if disable:
        return None
    try:
        from tqdm.auto import tqdm

        return tqdm(total=total, unit="step", desc="learner", dynamic_ncols=True)
    except ImportError:
        return None


def run(
    config: Union[PathLike, str, Mapping[str, Any]],
    *,
    out: Optional[PathLike] = None,
    seed: Optional[int] = None,
    progress: bool = True,
    resume: bool = False,
    overwrite: bool = False,
    deterministic: bool = False,
    **overrides: Mapping[str, Any],
) -> Run:
    """Runs a pipeline and returns its :class:`Run`.

    ``config`` is a pipeline file's path, its TOML text, or a dict of its
    tables (``{"dataset": {...}, "learner": {...}}``). Each keyword
    argument overrides keys of one table: ``learner={"steps": 5000}``.
    Every problem with the values is raised at once as :class:`UadaError`,
    one per line, naming its key. ``progress`` draws a bar with the ETA
    (tqdm's, in a terminal and in Jupyter, when tqdm is installed).

    Ctrl-C (``KeyboardInterrupt``) asks the run to stop: it writes a
    checkpoint, then the interrupt is raised again; ``run(..., resume=True)``
    with the same arguments continues from that checkpoint. A folder that
    holds a run is refused unless ``resume`` or ``overwrite`` (which moves
    it aside to ``DIR.old-N``). ``deterministic`` runs it as ``uada run
    --deterministic``: the same seed gives the same weights bit for bit.

    >>> import tempfile, uada
    >>> cfg = {"dataset": {"path": "data/pendulum-medium-v0.parquet"},
    ...        "augment": {"method": "uada", "mc_samples": 10},
    ...        "learner": {"steps": 5000, "batch_size": 64, "hidden": [32, 32]},
    ...        "eval": {"every": 100, "episodes": 1}}
    >>> r = uada.run(cfg, out=tempfile.mkdtemp() + "/run", progress=False,
    ...              seed=3, learner={"steps": 200})
    >>> r.summary["steps"], r.summary["seed"], r.summary["method"]
    (200, 3, 'uada')
    >>> [e["step"] for e in r.summary["evals"]]
    [100, 200]
    >>> uada.run(cfg, out=tempfile.mkdtemp(), progress=False,
    ...          learner={"steps": 0, "gamma": 2.0})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    uada.UadaError: learner.gamma: must be in [0, 1], got 2
    learner.steps: must be at least 1, got 0
    """
    tables, origin = _tables_of(config)
    for table, keys in overrides.items():
        if not isinstance(keys, Mapping):
            raise UadaError(f"{table}: an override is a dict of that table's keys, got {type(keys).__name__}")
        tables.setdefault(table, {})
        if not isinstance(tables[table], dict):
            raise UadaError(f"{table}: is not a table of the pipeline")
        tables[table].update(keys)
    text = _to_toml(tables)
    handle = _uada.start_run(text, str(origin), None if out is None else os.fspath(out), seed, resume, overwrite, deterministic)
    bar = _progress(handle.total, not progress)
    try:
        shown = 0
        while not handle.done():
            time.sleep(0.1)
            now = handle.steps()
            if bar is not None and now > shown:
                bar.update(now - shown)
                shown = now
        summary = handle.join()
    except KeyboardInterrupt:
        handle.stop()
        summary = handle.join()
        if bar is not None:
            bar.close()
        step = summary.get("interrupted_at")
        print(f"uada: stopped at step {step}; a checkpoint is in {handle.run_dir}; run(..., resume=True) continues", file=sys.stderr)
        raise
    if bar is not None:
        bar.update(max(0, handle.total - shown) if summary.get("interrupted_at") is None else 0)
        bar.close()
    return Run(Path(summary["run_dir"]), summary)


# ---------------------------------------------------------------- rows

def _rows(x: Any, width: int, name: str) -> Tuple[pa.Array, int, bool]:
    """``x`` as a flat Arrow float32 array of ``n × width`` values: the
    NumPy buffer itself when it is contiguous ``float32``, else one
    conversion. Returns the array, ``n`` and whether ``x`` was one row."""
    a = np.asarray(x)
    if a.dtype not in (np.float32, np.float64):
        raise UadaError(f"{name}: dtype {a.dtype}; expected float32 or float64")
    single = a.ndim == 1
    if single:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != width:
        raise UadaError(f"{name}: shape {np.shape(x)}; expected (n, {width}) or ({width},)")
    flat = np.ascontiguousarray(a, dtype=np.float32).reshape(-1)
    return pa.array(flat, type=pa.float32()), a.shape[0], single


def _column(x: Any, n: int, name: str) -> pa.Array:
    a = np.asarray(x, dtype=np.float32).reshape(-1)
    if a.shape[0] != n:
        raise UadaError(f"{name}: {a.shape[0]} values; expected {n}, one per row")
    return pa.array(a, type=pa.float32())


def _numpy(arr: pa.Array, n: int, width: int, single: bool) -> np.ndarray:
    out = arr.to_numpy(zero_copy_only=True).reshape(n, width)
    return out[0] if single else out


class _Checkpointed:
    """What a loaded checkpoint's policy and critics both tell: its widths
    and metadata."""

    _core: Union["_uada.PolicyCore", "_uada.CriticCore"]

    @property
    def obs_dim(self) -> int:
        return self._core.obs_dim

    @property
    def act_dim(self) -> int:
        return self._core.act_dim

    @property
    def metadata(self) -> Dict[str, str]:
        """The checkpoint's metadata (learner, env, dataset, shapes, …)."""
        return self._core.metadata

    def _pair(self, obs: Any, act: Any) -> Tuple[pa.Array, pa.Array, int]:
        """``(obs, act)`` rows as Arrow arrays, with their row count."""
        o, n, _ = _rows(obs, self.obs_dim, "obs")
        a, na, _ = _rows(act, self.act_dim, "act")
        if na != n:
            raise UadaError(f"act: {na} rows; obs has {n}")
        return o, a, n


class Policy(_Checkpointed):
    """A checkpoint's acting policy. :meth:`predict` gives the actions
    ``uada eval`` takes on the same observations."""

    def __init__(self, core: "_uada.PolicyCore"):
        self._core: "_uada.PolicyCore" = core

    @classmethod
    def load(cls, path: PathLike, threads: int = 1) -> "Policy":
        """From a run folder (its ``checkpoint.safetensors``) or a checkpoint
        file; ``threads`` is the pool its passes run on."""
        return cls(_uada.PolicyCore(os.fspath(path), threads))

    @property
    def env(self) -> Optional[str]:
        """The environment the run evaluated in."""
        return self.metadata.get("env")

    @property
    def algo(self) -> str:
        """The learner (``td3bc``, ``iql``, …)."""
        return self.metadata["learner"]

    def predict(self, obs: Any) -> np.ndarray:
        """Actions in the environment's units for raw observations of shape
        ``(n, obs_dim)`` or ``(obs_dim,)``, float32 or float64; the
        checkpoint's observation normalisation is applied. Returns float32
        of shape ``(n, act_dim)`` (or ``(act_dim,)``). A policy that draws
        (BCQ's candidate actions) takes the next values of the policy's
        generator, which :meth:`reseed` restarts.

        >>> import tempfile, numpy as np, uada
        >>> r = uada.run("pipelines/quickstart.toml", out=tempfile.mkdtemp() + "/run",
        ...              progress=False, learner={"steps": 100, "hidden": [32, 32]},
        ...              eval={"every": 100, "episodes": 1})
        >>> policy = uada.Policy.load(r.folder)
        >>> policy.algo, policy.env, policy.obs_dim, policy.act_dim
        ('td3bc', 'Pendulum-v1', 3, 1)
        >>> obs = np.random.default_rng(0).normal(size=(100_000, 3))
        >>> actions = policy.predict(obs)
        >>> actions.shape, actions.dtype, bool(np.abs(actions).max() <= 2.0)
        ((100000, 1), dtype('float32'), True)
        >>> bool((policy.predict(obs[7]) == actions[7]).all())
        True
        >>> policy.predict(obs[:, :2])
        Traceback (most recent call last):
        ...
        uada.UadaError: obs: shape (100000, 2); expected (n, 3) or (3,)
        """
        rows, n, single = _rows(obs, self.obs_dim, "obs")
        return _numpy(self._core.predict(rows, n), n, self.act_dim, single)

    def reseed(self, seed: int = 0) -> None:
        """Restarts the generator a drawing policy (BCQ) acts from, as an
        evaluation with ``seed`` starts it; :func:`evaluate` calls it. A
        loaded policy starts as after ``reseed(0)``."""
        self._core.reseed(seed)

    def __repr__(self) -> str:
        return f"Policy(algo={self.algo!r}, env={self.env!r}, obs_dim={self.obs_dim}, act_dim={self.act_dim})"


class Critic(_Checkpointed):
    """A checkpoint's critics as its learner publishes them to the
    augmenter: Q values and UADA's uncertainty for your own transitions."""

    def __init__(self, core: "_uada.CriticCore"):
        self._core: "_uada.CriticCore" = core

    @classmethod
    def load(cls, path: PathLike, threads: int = 1) -> "Critic":
        """From a run folder or a checkpoint file."""
        return cls(_uada.CriticCore(os.fspath(path), threads))

    def q(self, obs: Any, act: Any) -> Tuple[np.ndarray, np.ndarray]:
        """``(Q_1, Q_2)`` of the online critics (no dropout) at raw
        ``(obs, act)`` rows; each of shape ``(n,)``.

        >>> import tempfile, uada
        >>> r = uada.run("pipelines/quickstart.toml", out=tempfile.mkdtemp() + "/run",
        ...              progress=False, learner={"steps": 100, "hidden": [32, 32]},
        ...              eval={"every": 100, "episodes": 1})
        >>> rows = uada.Dataset("data/pendulum-medium-v0.parquet").table.slice(0, 5)
        >>> obs = rows.column("obs").combine_chunks().flatten().to_numpy().reshape(5, 3)
        >>> act = rows.column("action").combine_chunks().flatten().to_numpy().reshape(5, 1)
        >>> q1, q2 = r.critic().q(obs, act)
        >>> q1.shape, q2.shape
        ((5,), (5,))
        """
        o, a, n = self._pair(obs, act)
        q1, q2 = self._core.q(o, a, n)
        return q1.to_numpy(zero_copy_only=True), q2.to_numpy(zero_copy_only=True)

    def uncertainty(
        self,
        obs: Any,
        act: Any,
        *,
        mc_samples: int = 100,
        of: str = "q",
        reward: Any = None,
        next_obs: Any = None,
        terminal: Any = None,
        sigma2: float = 0.0,
        augment: Optional[Mapping[str, Any]] = None,
        seed: int = 0,
    ) -> Tuple[np.ndarray, np.ndarray]:
        """UADA's Var (Eq. 3) and the ε (Eq. 4) the augmenter would use.

        ``of="q"``: the variance of ``min(Q_1, Q_2)(s, a)`` over
        ``mc_samples`` MC-dropout passes of the online critics;
        ``of="target"``: of the TD target, which needs ``reward``,
        ``next_obs`` and ``terminal``. ε is ``clamp(λ / max(Var, var_floor),
        0, ε_max)`` with the ``[augment]`` keys in ``augment`` (its defaults
        where unset; ``lambda_mode = "relative"`` calibrates λ on these
        rows). Returns ``(var, eps)``, float64 of shape ``(n,)``.

        >>> import tempfile, numpy as np, uada
        >>> r = uada.run("pipelines/quickstart.toml", out=tempfile.mkdtemp() + "/run",
        ...              progress=False, learner={"steps": 100, "hidden": [32, 32]},
        ...              eval={"every": 100, "episodes": 1})
        >>> rng = np.random.default_rng(0)
        >>> obs, act = rng.normal(size=(8, 3)), rng.uniform(-2, 2, size=(8, 1))
        >>> var, eps = r.critic().uncertainty(obs, act, mc_samples=20,
        ...                                   augment={"lambda": 1e-3, "epsilon_max": 0.1})
        >>> var.shape, bool((var > 0).all()), bool((eps <= 0.1).all())
        ((8,), True, True)
        """
        o, a, n = self._pair(obs, act)
        r = None if reward is None else _column(reward, n, "reward")
        t = None if terminal is None else _column(terminal, n, "terminal")
        s2 = None if next_obs is None else _rows(next_obs, self.obs_dim, "next_obs")[0]
        var = self._core.variance(o, a, n, mc_samples, of, sigma2, seed, r, s2, t)
        eps = _uada.step_sizes(var, _to_toml(dict(augment or {})).strip())
        return var.to_numpy(zero_copy_only=True), eps.to_numpy(zero_copy_only=True)


# ---------------------------------------------------------------- evaluation

def evaluate(policy: Policy, env: Any = None, episodes: int = 10, seed: int = 0) -> Dict[str, Any]:
    """Runs ``episodes`` episodes of ``policy`` in this process.

    ``env`` is a Gymnasium id (default: the checkpoint's environment) or an
    environment object you made. Episode ``k`` resets with ``seed + k``; with
    an id, every episode has its own environment and the episodes step
    together, as ``uada eval`` steps them, so on a Gymnasium environment the
    returns equal ``uada eval --env gymnasium:ID --json``'s, for BCQ's
    drawn candidates too (the policy is reseeded with ``seed`` first). Returns ``returns``, ``lengths``, ``mean_return``,
    ``std_return`` and ``normalized_score`` (when the reference scores of
    the checkpoint's dataset are known, else ``None``).

    >>> import tempfile, gymnasium as gym, uada
    >>> r = uada.run("pipelines/quickstart.toml", out=tempfile.mkdtemp() + "/run",
    ...              progress=False, learner={"steps": 100, "hidden": [32, 32]},
    ...              eval={"every": 100, "episodes": 1})
    >>> by_id = uada.evaluate(r.policy(), "Pendulum-v1", episodes=3, seed=5)
    >>> by_id["lengths"], by_id["normalized_score"] is not None
    ([200, 200, 200], True)
    >>> mine = uada.evaluate(r.policy(), gym.make("Pendulum-v1"), episodes=3, seed=5)
    >>> mine["returns"] == by_id["returns"]
    True
    """
    import gymnasium as gym

    if episodes < 1:
        raise UadaError(f"episodes: must be at least 1, got {episodes}")
    if env is None:
        env = policy.env
        if env is None:
            raise UadaError("the checkpoint names no environment; pass env=")
    if isinstance(env, str):
        name = env[len("gymnasium:"):] if env.startswith("gymnasium:") else env
        envs = [gym.make(name) for _ in range(episodes)]
        owned = True
    else:
        envs, owned = [env], False
    returns, lengths = [0.0] * episodes, [0] * episodes
    policy.reseed(seed)
    try:
        if owned:
            obs = [e.reset(seed=seed + k)[0] for k, e in enumerate(envs)]
            active = list(range(episodes))
            while active:
                acts = policy.predict(np.stack([obs[k] for k in active]))
                still = []
                for i, k in enumerate(active):
                    o, r, term, trunc, _ = envs[k].step(acts[i])
                    returns[k] += float(r)
                    lengths[k] += 1
                    obs[k] = o
                    if not (term or trunc):
                        still.append(k)
                active = still
        else:
            e = envs[0]
            for k in range(episodes):
                o, _ = e.reset(seed=seed + k)
                done = False
                while not done:
                    o, r, term, trunc, _ = e.step(policy.predict(o))
                    returns[k] += float(r)
                    lengths[k] += 1
                    done = term or trunc
    finally:
        if owned:
            for e in envs:
                e.close()
    mean = float(np.mean(returns))
    std = float(np.std(returns))
    return {
        "returns": returns,
        "lengths": lengths,
        "mean_return": mean,
        "std_return": std,
        "normalized_score": policy._core.normalized_score(mean),
    }
