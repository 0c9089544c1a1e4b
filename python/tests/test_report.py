"""`uada.report` against `rliable` itself (installed from PyPI into the test
environment): on the committed score matrices of the TD3+BC grids, the
point estimates (IQM, mean, median, optimality gap, probability of
improvement) equal rliable's to 1e-9, and the stratified bootstrap
intervals from the same number of replicates agree within the Monte Carlo
error of two independent bootstrap runs."""

import numpy as np
from rliable import library as rly
from rliable import metrics

import uada
from conftest import ROOT

GRIDS = [ROOT / "results" / g for g in ("hopper-grid", "halfcheetah-grid", "walker2d-grid")]
REPS = 4000


def rectangular(scores, method, tasks):
    """method's runs × tasks matrix (the first k runs of each task, k the fewest any task has)."""
    k = min(len(scores[t][method]) for t in tasks)
    return np.array([scores[t][method][:k] for t in tasks]).T, k


def seeds_0_to_2(tmp_path):
    """The grids' results.csv rows of seeds 0, 1 and 2 (every committed column has them), so every
    method has a rectangular score matrix, as rliable needs."""
    out = []
    for g in GRIDS:
        lines = (g / "results.csv").read_text().splitlines()
        seed = lines[0].split(",").index("seed")
        keep = [lines[0]] + [l for l in lines[1:] if int(l.split(",")[seed]) < 3]
        d = tmp_path / "grids" / g.name
        d.mkdir(parents=True)
        (d / "results.csv").write_text("\n".join(keep) + "\n")
        out.append(str(d))
    return out


def test_point_estimates_and_intervals_agree_with_rliable(tmp_path):
    r = uada.report(seeds_0_to_2(tmp_path), str(tmp_path), reps=REPS, seed=0)
    (td3,) = [l for l in r["learners"] if l["learner"] == "td3bc"]
    tasks, scores = td3["tasks"], td3["scores"]
    assert len(tasks) == 6
    methods = [a["method"] for a in td3["aggregates"]]
    assert len(methods) == 4
    # rectangular matrices (rliable needs as many runs on every task)
    for name in methods:
        m, k = rectangular(scores, name, tasks)
        assert k >= 3
        want = {
            "iqm": metrics.aggregate_iqm(m),
            "mean": metrics.aggregate_mean(m),
            "median": metrics.aggregate_median(m),
            "optimality_gap": metrics.aggregate_optimality_gap(m, gamma=100),
        }
        if all(len(scores[t][name]) == k for t in tasks):
            (agg,) = [a for a in td3["aggregates"] if a["method"] == name]
            for key, value in want.items():
                assert abs(agg[key]["point"] - value) <= 1e-9, (name, key, agg[key]["point"], value)
            # rliable's intervals from the same number of replicates
            fns = lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x), metrics.aggregate_median(x),
                                      metrics.aggregate_optimality_gap(x, 100)])
            _, cis = rly.get_interval_estimates({name: m}, fns, reps=REPS)
            lo, hi = cis[name]
            for i, key in enumerate(want):
                width = agg[key]["hi"] - agg[key]["lo"]
                # two independent bootstraps (ours, rliable's) of 4000 replicates each: a percentile
                # end's Monte Carlo error is a few per cent of the interval's width; 15% is the bound
                assert abs(agg[key]["lo"] - lo[i]) <= 0.15 * width + 1e-9, (name, key, agg[key]["lo"], lo[i])
                assert abs(agg[key]["hi"] - hi[i]) <= 0.15 * width + 1e-9, (name, key, agg[key]["hi"], hi[i])
    # the probability of improvement, every pair the report gives
    checked = 0
    for imp in td3["improvements"]:
        x, kx = rectangular(scores, imp["x"], tasks)
        y, ky = rectangular(scores, imp["y"], tasks)
        if all(len(scores[t][imp["x"]]) == kx and len(scores[t][imp["y"]]) == ky for t in tasks):
            want = metrics.probability_of_improvement(x, y)
            assert abs(imp["probability"]["point"] - want) <= 1e-9, (imp, want)
            checked += 1
    # each augmenter over the learner alone (3), each pair of augmenters both ways round (6)
    assert checked == len(td3["improvements"]) == 9
    for f in ("report.md", "report.json", "intervals_td3bc.png", "improvement_td3bc.svg", "profiles_td3bc.png"):
        assert (tmp_path / f).exists(), f


def test_a_folder_without_results_is_refused_by_name(tmp_path):
    try:
        uada.report([str(tmp_path)], str(tmp_path / "out"), reps=10)
    except uada.UadaError as e:
        assert "results.csv" in str(e)
    else:
        raise AssertionError("an empty folder was accepted")
