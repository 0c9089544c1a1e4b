//! UADA and the baselines: Eq. 3 variance, Eq. 4 step size, directions, provenance.

use uada::augment::{self, AugmentParams, Augmenter, CriticSnapshot, Direction, Method, UncertaintyOf};
use uada::data::schema::{Origin, Transitions};
use uada::learner::uwac::UwacSpec;
use uada::learner::Learner;
use uada::learner::{Common, Td3Bc, Td3BcParams};
use uada::nn::MaskRng;
use uada::replay::{Batch, Normalizer, ReplayStore};

use crate::support::small_dataset;

/// A briefly trained agent and a batch from its data.
fn setup(dropout: f64, steps: usize) -> (CriticSnapshot, Transitions, Vec<u64>, Td3Bc) {
    let (t, _) = small_dataset(2000);
    let norm = Normalizer::fit(&t);
    let store = ReplayStore::new(t, 100);
    let params =
        Td3BcParams { common: Common { hidden: vec![64, 64], dropout, ..Td3BcParams::default().common }, ..Td3BcParams::default() };
    let mut agent = Td3Bc::new(params, 3, 1, 2.0, 1);
    let mut rng = MaskRng::new(2);
    for _ in 0..steps {
        let (s, _) = store.sample(128, &mut rng, None);
        agent.update(&Batch::from_transitions(&s, &norm));
    }
    let (src, ids) = store.sample(96, &mut rng, None);
    (agent.snapshot(3, norm), src, ids, agent)
}

fn params(method: Method) -> AugmentParams {
    AugmentParams { method, mc_samples: 30, lambda: 1e-3, epsilon_max: 5e-2, var_floor: 1e-6, chunk_rows: 16, ..AugmentParams::default() }
}

#[test]
fn epsilon_follows_eq4_row_by_row_and_shrinks_with_uncertainty() {
    let (snap, src, ids, _) = setup(0.1, 150);
    // a large ε_max so the clamp does not hide the 1/Var law
    let p = AugmentParams { epsilon_max: 1e3, var_floor: 1e-9, ..params(Method::Uada) };
    let out = Augmenter::new(p.clone(), 5).unwrap().augment(&snap, &src, &ids);
    assert_eq!(out.len(), src.len());
    for i in 0..out.len() {
        let var = out.uncertainty[i] as f64;
        let expected = (p.lambda / var.max(p.var_floor)).clamp(0.0, p.epsilon_max);
        let got = out.epsilon[i] as f64;
        assert!((got - expected).abs() <= 1e-6 * expected.max(1e-12) + 1e-12, "row {i}: ε {got} vs {expected} (Var {var})");
    }
    let mut order: Vec<usize> = (0..out.len()).collect();
    order.sort_by(|&a, &b| out.uncertainty[a].total_cmp(&out.uncertainty[b]));
    for w in order.windows(2) {
        assert!(out.epsilon[w[1]] <= out.epsilon[w[0]], "higher uncertainty got a larger ε");
    }
    let (lo, hi) = (order[0], order[order.len() - 1]);
    assert!(out.uncertainty[hi] > out.uncertainty[lo]);
    assert!(out.epsilon[hi] < out.epsilon[lo], "the most uncertain row should get a strictly smaller step");
}

#[test]
fn zero_dropout_gives_variance_sigma2_exactly() {
    let (snap, src, ids, _) = setup(0.0, 20);
    for of in [UncertaintyOf::Target, UncertaintyOf::Q] {
        let p = AugmentParams { sigma2: 0.25, uncertainty_of: of, ..params(Method::Uada) };
        let out = Augmenter::new(p, 1).unwrap().augment(&snap, &src, &ids);
        assert!(out.uncertainty.iter().all(|&v| v == 0.25), "{of:?}: {:?}", &out.uncertainty[..4]);
    }
}

#[test]
fn mc_variance_equals_eq3() {
    let mut r = MaskRng::new(8);
    let (t, rows) = (50, 7);
    let samples: Vec<f64> = (0..t * rows).map(|_| r.normal() * 3.0 + 10.0).collect();
    let v = augment::mc_variance(&samples, t, rows, 0.5);
    for i in 0..rows {
        let ys: Vec<f64> = (0..t).map(|k| samples[k * rows + i]).collect();
        let m2 = ys.iter().map(|y| y * y).sum::<f64>() / t as f64;
        let m = ys.iter().sum::<f64>() / t as f64;
        assert!((v[i] - (0.5 + m2 - m * m)).abs() < 1e-9);
    }
}

#[test]
fn step_is_epsilon_times_direction_in_normalised_space() {
    let (snap, src, ids, _) = setup(0.1, 100);
    let norm = &snap.normalizer;
    let mut obs_n = src.obs.clone();
    norm.normalize(&mut obs_n);
    let g = augment::state_gradient(&snap.critic1, &obs_n, &src.action, src.len());
    for dir in [Direction::Gradient, Direction::Sign, Direction::L2] {
        let p = AugmentParams { direction: dir, ..params(Method::Uada) };
        let out = Augmenter::new(p, 2).unwrap().augment(&snap, &src, &ids);
        let mut new_n = out.obs.clone();
        norm.normalize(&mut new_n);
        for i in 0..src.len() {
            let gi = &g[i * 3..i * 3 + 3];
            let gn = gi.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            for k in 0..3 {
                let d = match dir {
                    Direction::Gradient => gi[k] as f64,
                    Direction::Sign => (gi[k] as f64).signum(),
                    Direction::L2 => gi[k] as f64 / gn,
                };
                let expected = out.epsilon[i] as f64 * d;
                let got = (new_n[i * 3 + k] - obs_n[i * 3 + k]) as f64;
                assert!((got - expected).abs() < 1e-4 + 1e-3 * expected.abs(), "{dir:?} row {i} dim {k}: {got} vs {expected}");
            }
        }
    }
}

#[test]
fn provenance_is_filled_and_the_rest_is_kept() {
    let (snap, mut src, ids, _) = setup(0.1, 10);
    src.generation[0] = 4;
    let out = Augmenter::new(params(Method::Uada), 3).unwrap().augment(&snap, &src, &ids);
    assert_eq!(out.action, src.action);
    assert_eq!(out.reward, src.reward);
    assert_eq!(out.next_obs, src.next_obs);
    assert_eq!(out.terminal, src.terminal);
    assert_eq!(out.timeout, src.timeout);
    assert_eq!(out.parent, ids);
    assert!(out.origin.iter().all(|&o| o == Origin::Uada));
    assert!(out.critic_version.iter().all(|&v| v == 3));
    assert_eq!(out.generation[0], 5);
    assert!(out.generation[1..].iter().all(|&g| g == 1));
    assert_ne!(out.obs, src.obs, "states moved");
}

#[test]
fn results_do_not_depend_on_thread_count() {
    let (snap, src, ids, _) = setup(0.1, 10);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| Augmenter::new(params(Method::Uada), 9).unwrap().augment(&snap, &src, &ids))
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn baselines_gaussian_and_adversarial() {
    let (snap, src, ids, _) = setup(0.1, 10);
    let norm = &snap.normalizer;
    let mut obs_n = src.obs.clone();
    norm.normalize(&mut obs_n);
    let p = AugmentParams { gaussian_std: 0.1, ..params(Method::Gaussian) };
    let mut big = Transitions::new(3, 1);
    let mut big_ids = Vec::new();
    for _ in 0..20 {
        big.extend(&src);
        big_ids.extend(&ids);
    }
    let out = Augmenter::new(p, 4).unwrap().augment(&snap, &big, &big_ids);
    let mut new_n = out.obs.clone();
    norm.normalize(&mut new_n);
    let mut big_n = big.obs.clone();
    norm.normalize(&mut big_n);
    let d: Vec<f64> = new_n.iter().zip(&big_n).map(|(a, b)| (a - b) as f64).collect();
    let std = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    assert!((std - 0.1).abs() < 0.01, "gaussian std {std}");
    assert!(out.origin.iter().all(|&o| o == Origin::Gaussian));

    let p = AugmentParams { adversarial_epsilon: 1e-2, ..params(Method::Adversarial) };
    let out = Augmenter::new(p, 4).unwrap().augment(&snap, &src, &ids);
    assert!(out.epsilon.iter().all(|&e| e == 1e-2));
    assert!(out.origin.iter().all(|&o| o == Origin::Adversarial));
    let none = Augmenter::new(params(Method::None), 4).unwrap().augment(&snap, &src, &ids);
    assert!(none.is_empty());
}

#[test]
fn uwac_weights_are_clamped_inverse_variance() {
    let (_, src, _, mut agent) = setup(0.1, 100);
    agent.params.common.uwac = Some(UwacSpec { beta: 0.5, w_max: 1.5, mc_samples: 20 });
    let norm = Normalizer::fit(&src);
    let b = Batch::from_transitions(&src, &norm);
    let (w, vars) = agent.uwac_weights(&b);
    for (wi, v) in w.iter().zip(&vars) {
        let expected = (0.5 / v).clamp(0.0, 1.5);
        assert!((*wi as f64 - expected).abs() < 1e-6, "w {wi} vs {expected}");
    }
    let lo = (0..vars.len()).min_by(|&a, &b| vars[a].total_cmp(&vars[b])).unwrap();
    let hi = (0..vars.len()).max_by(|&a, &b| vars[a].total_cmp(&vars[b])).unwrap();
    assert!(w[lo] >= w[hi], "low-uncertainty samples get the higher weight");
    assert!(w[lo] > w[hi] || w[hi] == 1.5);
}

#[test]
fn bad_parameters_are_named() {
    let bad = AugmentParams { mc_samples: 0, lambda: -1.0, var_floor: 0.0, ..AugmentParams::default() };
    let msg = Augmenter::new(bad, 0).unwrap_err().to_string();
    for key in ["augment.mc_samples", "augment.lambda", "augment.var_floor", "got -1"] {
        assert!(msg.contains(key), "{msg:?} should name {key}");
    }
}

/// UADA on IQL: the TD target is `r + γ·V(s')`, so Eq. 3's variance is
/// that of the value network's MC-dropout passes on `s'` (not of target
/// critics under a target actor), Eq. 4's step size follows it row by row,
/// and Eq. 2's direction is `∇_s Q_1(s, a)`.
#[test]
fn uada_on_iql_measures_the_value_networks_variance() {
    use uada::augment::uncertainty::{uncertainty, TdRows};
    use uada::learner::{Iql, IqlParams};
    use uada::nn::{Mlp, Pass};
    let (t, _) = small_dataset(2000);
    let norm = Normalizer::fit(&t);
    let store = ReplayStore::new(t, 100);
    let mut agent = Iql::new(
        IqlParams {
            common: Common { hidden: vec![64, 64], dropout: 0.1, ..IqlParams::default().common },
            max_steps: 200,
            ..IqlParams::default()
        },
        3,
        1,
        2.0,
        1,
    );
    let mut rng = MaskRng::new(2);
    for _ in 0..150 {
        let (s, _) = store.sample(128, &mut rng, None);
        agent.update(&Batch::from_transitions(&s, &norm));
    }
    let (src, ids) = store.sample(96, &mut rng, None);
    let snap = agent.snapshot(3, norm.clone());
    let value = snap.target_value.clone().expect("IQL publishes its value network");
    // Eq. 3 by hand: T stochastic passes of V on s', r + γ·not_done·V, their variance.
    let b = Batch::from_transitions(&src, &norm);
    let (tt, n) = (40, b.n);
    let spec = uada::augment::McSpec::target(tt);
    let got = uncertainty(&snap, &spec, TdRows::of(&b), &mut MaskRng::new(9));
    let stacked: Vec<f32> = (0..tt).flat_map(|_| b.next_obs.iter().copied()).collect();
    let v = value.forward(&stacked, n * tt, Pass::Stochastic(&mut MaskRng::new(9)));
    for i in 0..n {
        let ys: Vec<f64> = (0..tt).map(|k| b.reward[i] as f64 + snap.gamma * b.not_done[i] as f64 * v[k * n + i] as f64).collect();
        let m = ys.iter().sum::<f64>() / tt as f64;
        let var = ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / tt as f64;
        assert!((got[i] - var).abs() <= 1e-9 + 1e-6 * var, "row {i}: Var {} vs {var}", got[i]);
    }
    assert!(got.iter().any(|&v| v > 0.0), "a value network with dropout gives some variance");
    // A value network without dropout gives Var = σ² exactly, although the critics keep theirs.
    let mut still = snap.clone();
    let mut s0 = value.spec().clone();
    s0.dropout = 0.0;
    let mut v0 = Mlp::new(s0, 0);
    v0.set_params(&value.params());
    still.target_value = Some(v0);
    let p = AugmentParams { sigma2: 0.25, ..params(Method::Uada) };
    let out = Augmenter::new(p, 1).unwrap().augment(&still, &src, &ids);
    assert!(out.uncertainty.iter().all(|&v| v == 0.25), "{:?}", &out.uncertainty[..4]);
    // Eq. 4 row by row, and Eq. 2: the step is ε · ∇_s Q_1(s, a) in normalised units.
    let p = AugmentParams { epsilon_max: 1e3, var_floor: 1e-9, ..params(Method::Uada) };
    let out = Augmenter::new(p.clone(), 5).unwrap().augment(&snap, &src, &ids);
    let mut obs_n = src.obs.clone();
    norm.normalize(&mut obs_n);
    let g = augment::state_gradient(&snap.critic1, &obs_n, &src.action, src.len());
    let mut new_n = out.obs.clone();
    norm.normalize(&mut new_n);
    for i in 0..out.len() {
        let var = out.uncertainty[i] as f64;
        let eps = (p.lambda / var.max(p.var_floor)).clamp(0.0, p.epsilon_max);
        assert!((out.epsilon[i] as f64 - eps).abs() <= 1e-6 * eps.max(1e-12) + 1e-12, "row {i}: ε {} vs {eps}", out.epsilon[i]);
        for k in 0..3 {
            let want = out.epsilon[i] as f64 * g[i * 3 + k] as f64;
            let step = (new_n[i * 3 + k] - obs_n[i * 3 + k]) as f64;
            assert!((step - want).abs() < 1e-4 + 1e-3 * want.abs(), "row {i} dim {k}: {step} vs {want}");
        }
    }
}
