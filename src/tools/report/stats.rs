//! The aggregate statistics of Agarwal et al. (2021), "Deep RL at the Edge
//! of the Statistical Precipice", as the `rliable` library defines them,
//! over a score matrix of tasks × runs (a task may have its own number of
//! runs):
//!
//! - IQM: the mean of the middle half of all runs' scores pooled (the
//!   lowest and highest `floor(n/4)` dropped, as `scipy.stats.trim_mean(…,
//!   0.25)`);
//! - mean: the mean over tasks of each task's mean;
//! - median: the median over tasks of each task's mean;
//! - optimality gap: γ minus the mean over all runs of min(score, γ);
//! - probability of improvement P(X > Y): per task, the Mann–Whitney
//!   statistic (pairs with x > y, ties counting one half) over the number
//!   of pairs, averaged over tasks;
//! - score distributions (performance profiles): per threshold τ, the
//!   mean over tasks of the fraction of that task's runs above τ.
//!
//! Intervals are stratified bootstrap percentile intervals: each replicate
//! draws every task's runs with replacement from that task's runs.

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Scores per task (each task's runs).
pub type Matrix = Vec<Vec<f64>>;

/// A point estimate and its 95% interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Estimate {
    pub point: f64,
    pub lo: f64,
    pub hi: f64,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn task_means(m: &Matrix) -> Vec<f64> {
    m.iter().map(|t| mean(t)).collect()
}

/// The interquartile mean of every run pooled.
pub fn iqm(m: &Matrix) -> f64 {
    let mut all: Vec<f64> = m.iter().flatten().copied().collect();
    all.sort_by(f64::total_cmp);
    let cut = all.len() / 4;
    mean(&all[cut..all.len() - cut])
}

/// The mean over tasks of the task means.
pub fn mean_of_means(m: &Matrix) -> f64 {
    mean(&task_means(m))
}

/// The median over tasks of the task means.
pub fn median_of_means(m: &Matrix) -> f64 {
    let mut v = task_means(m);
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// γ minus the mean of min(score, γ) over every run.
pub fn optimality_gap(m: &Matrix, gamma: f64) -> f64 {
    let all: Vec<f64> = m.iter().flatten().map(|&s| s.min(gamma)).collect();
    gamma - mean(&all)
}

/// P(X > Y): per task the share of (x, y) pairs with x > y (ties one
/// half), averaged over the tasks both have.
pub fn probability_of_improvement(x: &Matrix, y: &Matrix) -> f64 {
    let per_task: Vec<f64> = x
        .iter()
        .zip(y)
        .map(|(xs, ys)| {
            let wins: f64 = xs
                .iter()
                .flat_map(|a| {
                    ys.iter().map(move |b| {
                        if a > b {
                            1.0
                        } else if a == b {
                            0.5
                        } else {
                            0.0
                        }
                    })
                })
                .sum();
            wins / (xs.len() * ys.len()).max(1) as f64
        })
        .collect();
    mean(&per_task)
}

/// The mean over tasks of the fraction of runs above each `tau`.
pub fn score_distribution(m: &Matrix, taus: &[f64]) -> Vec<f64> {
    taus.iter()
        .map(|&tau| mean(&m.iter().map(|t| t.iter().filter(|&&s| s > tau).count() as f64 / t.len().max(1) as f64).collect::<Vec<_>>()))
        .collect()
}

/// One stratified bootstrap replicate of `m`: each task's runs drawn with
/// replacement, as many as it has.
fn resample(m: &Matrix, rng: &mut Xoshiro256PlusPlus, into: &mut Matrix) {
    into.resize(m.len(), Vec::new());
    for (t, out) in m.iter().zip(into.iter_mut()) {
        out.clear();
        out.extend((0..t.len()).map(|_| t[rng.gen_range(0..t.len())]));
    }
}

/// The `q`-quantile (0–1) of sorted `v`, linearly interpolated (NumPy's
/// default, as `arch`'s percentile intervals use).
fn quantile(v: &[f64], q: f64) -> f64 {
    let pos = q * (v.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos - pos.floor());
    if i + 1 < v.len() {
        v[i] + frac * (v[i + 1] - v[i])
    } else {
        v[i]
    }
}

fn interval(point: f64, mut reps: Vec<f64>) -> Estimate {
    reps.sort_by(f64::total_cmp);
    Estimate { point, lo: quantile(&reps, 0.025), hi: quantile(&reps, 0.975) }
}

/// `stat` of `m` with its stratified bootstrap 95% percentile interval over
/// `reps` replicates drawn from `seed`.
pub fn estimate(m: &Matrix, stat: impl Fn(&Matrix) -> f64, reps: usize, seed: u64) -> Estimate {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut draw = Matrix::new();
    let values = (0..reps.max(1))
        .map(|_| {
            resample(m, &mut rng, &mut draw);
            stat(&draw)
        })
        .collect();
    interval(stat(m), values)
}

/// P(X > Y) with its interval: each replicate resamples X and Y, each
/// stratified by task.
pub fn improvement(x: &Matrix, y: &Matrix, reps: usize, seed: u64) -> Estimate {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let (mut dx, mut dy) = (Matrix::new(), Matrix::new());
    let values = (0..reps.max(1))
        .map(|_| {
            resample(x, &mut rng, &mut dx);
            resample(y, &mut rng, &mut dy);
            probability_of_improvement(&dx, &dy)
        })
        .collect();
    interval(probability_of_improvement(x, y), values)
}

/// Score distributions at `taus` with a pointwise 95% band.
pub fn profile(m: &Matrix, taus: &[f64], reps: usize, seed: u64) -> Vec<Estimate> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut draw = Matrix::new();
    let mut per_tau: Vec<Vec<f64>> = vec![Vec::with_capacity(reps); taus.len()];
    for _ in 0..reps.max(1) {
        resample(m, &mut rng, &mut draw);
        for (slot, v) in per_tau.iter_mut().zip(score_distribution(&draw, taus)) {
            slot.push(v);
        }
    }
    score_distribution(m, taus).into_iter().zip(per_tau).map(|(p, r)| interval(p, r)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_estimates_on_a_hand_made_matrix() {
        // 3 tasks × 4 runs; pooled and sorted: 1 2 3 4 5 6 7 8 9 10 11 12
        let m: Matrix = vec![vec![1.0, 5.0, 9.0, 12.0], vec![2.0, 6.0, 10.0, 3.0], vec![4.0, 7.0, 8.0, 11.0]];
        assert_eq!(iqm(&m), (4.0 + 5.0 + 6.0 + 7.0 + 8.0 + 9.0) / 6.0);
        assert_eq!(mean_of_means(&m), 6.5);
        // task means 6.75, 5.25, 7.5
        assert_eq!(median_of_means(&m), 6.75);
        assert_eq!(optimality_gap(&m, 10.0), 10.0 - (1.0 + 5.0 + 9.0 + 10.0 + 2.0 + 6.0 + 10.0 + 3.0 + 4.0 + 7.0 + 8.0 + 10.0) / 12.0);
    }

    #[test]
    fn ties_count_one_half_and_equal_runs_give_one_half() {
        let x: Matrix = vec![vec![1.0, 2.0], vec![5.0, 5.0]];
        let y: Matrix = vec![vec![1.0, 0.0], vec![5.0, 5.0]];
        // task 1: pairs (1>1 ½, 1>0 1, 2>1 1, 2>0 1) = 3.5/4; task 2: all ties ½
        assert_eq!(probability_of_improvement(&x, &y), (3.5 / 4.0 + 0.5) / 2.0);
        assert_eq!(probability_of_improvement(&x, &x), 0.5);
    }

    #[test]
    fn one_run_per_task_and_a_constant_task_have_degenerate_intervals() {
        let one: Matrix = vec![vec![3.0], vec![7.0]];
        let e = estimate(&one, mean_of_means, 200, 1);
        assert_eq!((e.point, e.lo, e.hi), (5.0, 5.0, 5.0), "a single run resamples to itself");
        let constant: Matrix = vec![vec![4.0; 5]];
        let e = estimate(&constant, iqm, 200, 1);
        assert_eq!((e.lo, e.hi), (4.0, 4.0));
        let p = improvement(&constant, &constant, 200, 1);
        assert_eq!((p.point, p.lo, p.hi), (0.5, 0.5, 0.5));
    }

    #[test]
    fn intervals_hold_the_point_and_repeat_for_a_seed() {
        let m: Matrix = vec![vec![1.0, 4.0, 2.0, 8.0, 5.0], vec![3.0, 9.0, 6.0], vec![2.0, 2.5, 7.0, 1.0]];
        let a = estimate(&m, iqm, 2000, 7);
        assert!(a.lo <= a.point && a.point <= a.hi && a.lo < a.hi, "{a:?}");
        assert_eq!(a, estimate(&m, iqm, 2000, 7));
        let prof = profile(&m, &[0.0, 3.0, 100.0], 500, 3);
        assert_eq!(prof[0].point, 1.0);
        assert_eq!(prof[2].point, 0.0);
        assert!(prof[1].lo <= prof[1].point && prof[1].point <= prof[1].hi);
    }
}
