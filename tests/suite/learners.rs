//! CQL, BCQ and BEAR: hand-derived gradients against finite differences,
//! the properties each method promises, checkpoints and pipeline runs.

use std::path::Path;

use uada::augment::uncertainty::TdRows;
use uada::learner::cql::cql_term;
use uada::learner::delayed::DelayedActor;
use uada::learner::mmd::{mmd, Kernel};
use uada::learner::policy::Policy;
use uada::learner::tanh_gaussian::tanh_gaussian_sample;
use uada::learner::uwac::{uwac_weights, UwacSpec};
use uada::learner::vae::{perturb, BehaviourVae, Vae, VaeSpec};
use uada::learner::Config as LearnerConfig;
use uada::learner::Learner;
use uada::learner::{Agent, Bcq, BcqParams, Bear, BearParams, Common, Cql, CqlParams};
use uada::nn::{Activation, MaskRng, Mlp, MlpSpec};
use uada::pipeline::config::PipelineConfig;
use uada::pipeline::{self, RunOptions};
use uada::replay::Batch;

use crate::support::*;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn tanh_gaussian_backward_matches_finite_differences() {
    let (n, ad, k, m) = (3, 2, 4, 2.0f32);
    let mut rng = MaskRng::new(5);
    let raw: Vec<f32> = (0..n * 2 * ad).map(|_| (rng.uniform() as f32 - 0.5) * 1.5).collect();
    // L = Σ c_e a_e + Σ d_r log π_r with fixed coefficients.
    let c: Vec<f32> = (0..n * k * ad).map(|e| ((e * 7 % 5) as f32 - 2.0) * 0.3).collect();
    let d: Vec<f32> = (0..n * k).map(|r| ((r * 3 % 4) as f32 - 1.5) * 0.2).collect();
    let loss = |raw: &[f32]| -> f64 {
        let s = tanh_gaussian_sample(raw, n, ad, k, m, &mut MaskRng::new(9));
        let a: f64 = s.action.iter().zip(&c).map(|(x, y)| (*x as f64) * *y as f64).sum();
        let l: f64 = s.log_prob.iter().zip(&d).map(|(x, y)| (*x as f64) * *y as f64).sum();
        a + l
    };
    let s = tanh_gaussian_sample(&raw, n, ad, k, m, &mut MaskRng::new(9));
    assert!(s.action.iter().all(|a| a.abs() <= m));
    let g = s.backward(&c, Some(&d));
    for e in 0..raw.len() {
        let h = 1e-2f32;
        let mut up = raw.clone();
        up[e] += h;
        let mut dn = raw.clone();
        dn[e] -= h;
        let fd = (loss(&up) - loss(&dn)) / (2.0 * h as f64);
        assert!(close(g[e] as f64, fd, 2e-2), "raw[{e}]: analytic {} vs fd {fd}", g[e]);
    }
}

#[test]
fn cql_term_gradient_matches_finite_differences() {
    let (n, k) = (4, 3);
    let total = n + 3 * n * k;
    let mut rng = MaskRng::new(2);
    let q: Vec<f32> = (0..total).map(|_| (rng.uniform() as f32 - 0.5) * 4.0).collect();
    let dens: Vec<f32> = (0..3 * n * k).map(|_| (rng.uniform() as f32 - 0.5) * 2.0).collect();
    for temp in [1.0, 0.5] {
        let (v, g) = cql_term(&q, &dens, n, k, temp);
        // direct value: mean_i (τ logsumexp((q_ood − dens)/τ) − q_data)
        let mut direct = 0.0;
        for i in 0..n {
            let xs: Vec<f64> =
                (0..3).flat_map(|b| (0..k).map(move |j| b * n * k + i * k + j)).map(|r| (q[n + r] - dens[r]) as f64 / temp).collect();
            let lse = xs.iter().map(|x| x.exp()).sum::<f64>().ln() * temp;
            direct += (lse - q[i] as f64) / n as f64;
        }
        assert!(close(v, direct, 1e-9), "{v} vs {direct}");
        for e in 0..total {
            let h = 1e-3f32;
            let mut up = q.clone();
            up[e] += h;
            let mut dn = q.clone();
            dn[e] -= h;
            let fd = (cql_term(&up, &dens, n, k, temp).0 - cql_term(&dn, &dens, n, k, temp).0) / (2.0 * h as f64);
            assert!(close(g[e] as f64, fd, 1e-2), "q[{e}]: {} vs {fd}", g[e]);
        }
    }
}

#[test]
fn mmd_is_zero_for_identical_samples_and_grows_with_distance() {
    let (k, d) = (10, 2);
    let mut rng = MaskRng::new(4);
    let x: Vec<f32> = (0..k * d).map(|_| rng.normal() as f32 * 0.3).collect();
    for kernel in [Kernel::Laplacian, Kernel::Gaussian] {
        let (same, _) = mmd(&x, &x, k, k, d, kernel, 0.5);
        assert!(same < 2e-3, "{kernel:?}: MMD of identical samples {same}");
        let mut last = same;
        for shift in [0.1f32, 0.3, 0.8, 2.0] {
            let y: Vec<f32> = x.iter().map(|v| v + shift).collect();
            let (v, _) = mmd(&x, &y, k, k, d, kernel, 0.5);
            assert!(v > last, "{kernel:?}: MMD {v} at shift {shift} not above {last}");
            last = v;
        }
        // gradient against finite differences, away from the identical case
        let y: Vec<f32> = x.iter().map(|v| v * 0.5 + 0.4).collect();
        let (_, g) = mmd(&x, &y, k, k, d, kernel, 0.5);
        for e in 0..x.len() {
            let h = 1e-3f32;
            let mut up = x.clone();
            up[e] += h;
            let mut dn = x.clone();
            dn[e] -= h;
            let fd = (mmd(&up, &y, k, k, d, kernel, 0.5).0 - mmd(&dn, &y, k, k, d, kernel, 0.5).0) / (2.0 * h as f64);
            assert!(close(g[e] as f64, fd, 3e-2), "{kernel:?} x[{e}]: {} vs {fd}", g[e]);
        }
    }
}

/// A batch of 1-D states and 1-D actions in a narrow band around 0.3·s
/// (next actions the same band's at the next states).
pub(crate) fn narrow_batch(n: usize, seed: u64) -> Batch {
    let mut rng = MaskRng::new(seed);
    let obs: Vec<f32> = (0..n).map(|_| (rng.uniform() as f32 - 0.5) * 2.0).collect();
    let action: Vec<f32> = obs.iter().map(|s| 0.3 * s + 0.05 * rng.normal() as f32).collect();
    let next_obs: Vec<f32> = obs.iter().map(|s| 0.9 * s).collect();
    let reward: Vec<f32> = obs.iter().map(|s| -s * s).collect();
    let next_action = next_obs.iter().map(|s| 0.3 * s).collect();
    Batch { n, obs_dim: 1, act_dim: 1, obs, action, reward, next_obs, not_done: vec![1.0; n], next_action, augmented_rows: 0, source: None }
}

fn cql_q_gap(cql_alpha: f64) -> f64 {
    let params = CqlParams {
        common: Common { hidden: vec![32, 32], dropout: 0.0, critic_lr: 1e-3, ..CqlParams::default().common },
        cql_alpha,
        ..CqlParams::default()
    };
    let mut agent = Cql::new(params, 1, 1, 1.0, 3);
    for step in 0..300 {
        agent.update(&narrow_batch(64, step));
    }
    // Q on dataset actions minus Q on far-away actions (±1 at the same states).
    let b = narrow_batch(200, 999);
    let q = |a: &[f32]| -> f64 {
        let x: Vec<f32> = b.obs.iter().zip(a).flat_map(|(s, a)| [*s, *a]).collect();
        agent.critics.critic1.forward(&x, b.n, uada::nn::Pass::Mean).iter().map(|&v| v as f64).sum::<f64>() / b.n as f64
    };
    let data = q(&b.action);
    let ood = 0.5 * (q(&vec![1.0; b.n]) + q(&vec![-1.0; b.n]));
    data - ood
}

#[test]
fn cql_conservative_term_lowers_q_on_out_of_distribution_actions() {
    let with = cql_q_gap(5.0);
    let without = cql_q_gap(0.0);
    eprintln!("Q(data) − Q(ood): {with:.3} with the term, {without:.3} without");
    assert!(with > 0.5, "CQL: Q(data) − Q(ood) = {with}; expected clearly positive");
    assert!(with > without + 0.5, "gap with the term {with} vs without {without}");
}

#[test]
fn bcq_actions_stay_within_the_perturbation_bound() {
    let params = BcqParams {
        common: Common { hidden: vec![32, 32], ..BcqParams::default().common },
        behaviour: BehaviourVae { hidden: vec![32, 32], ..BehaviourVae::default() },
        phi: 0.05,
        ..BcqParams::default()
    };
    let m = 2.0f32;
    let mut agent = Bcq::new(params, 1, 1, m, 1);
    for step in 0..100 {
        let mut b = narrow_batch(64, step);
        b.action.iter_mut().for_each(|a| *a *= m);
        agent.update(&b);
    }
    let mut rng = MaskRng::new(8);
    let obs: Vec<f32> = (0..500).map(|_| (rng.uniform() as f32 - 0.5) * 6.0).collect();
    // any action in range, including the bounds
    let a: Vec<f32> = (0..500).map(|i| -m + 2.0 * m * (i as f32 / 499.0)).collect();
    let out = perturb(&agent.actor, &obs, 1, &a, 1, 500, m);
    for (o, a) in out.iter().zip(&a) {
        assert!((o - a).abs() <= 0.05 * m + 1e-6, "perturbed {o} from {a}: beyond φ·M");
        assert!(o.abs() <= m);
    }
    // the acting policy returns a perturbed decoded candidate, inside ±M
    let acts = agent.policy().act(&obs, 500, &mut rng);
    assert!(acts.iter().all(|v| v.abs() <= m));
}

#[test]
fn vae_learns_the_behaviour_actions() {
    let spec = VaeSpec { obs_dim: 1, act_dim: 1, latent: 2, hidden: vec![32, 32], activation: Activation::Relu, max_action: 1.0, lr: 1e-3 };
    let mut vae = Vae::new(&spec, 0);
    let mut rng = MaskRng::new(1);
    let first = vae.train(&narrow_batch(128, 0).obs, &narrow_batch(128, 0).action, 128, &mut rng);
    let mut last = first;
    for step in 1..400 {
        let b = narrow_batch(128, step);
        last = vae.train(&b.obs, &b.action, 128, &mut rng);
    }
    assert!(last < 0.5 * first, "VAE loss {first} → {last}");
    let b = narrow_batch(200, 77);
    let dec = vae.sample(&b.obs, b.n, &mut rng);
    let err = dec.iter().zip(&b.obs).map(|(a, s)| ((a - 0.3 * s) as f64).abs()).sum::<f64>() / b.n as f64;
    assert!(err < 0.15, "decoded actions are {err} from the behaviour on average");
}

#[test]
fn uwac_weights_favour_low_uncertainty_for_every_learner() {
    let spec = MlpSpec {
        input: 2,
        hidden: vec![32, 32],
        output: 1,
        activation: Activation::Relu,
        tanh_output_scale: None,
        dropout: 0.2,
        dropout_on_input: false,
        layer_norm: false,
    };
    let c: Vec<Mlp> = (0..4).map(|i| Mlp::new(spec.clone(), i)).collect();
    let policy = Policy::Deterministic(Mlp::new(uada::learner::specs::plain_spec(1, &[8], 1, Activation::Relu, Some(1.0)), 9));
    let mut b = narrow_batch(64, 3);
    // spread the next states so the variance differs across rows
    b.next_obs.iter_mut().enumerate().for_each(|(i, s)| *s *= 1.0 + i as f32 * 0.3);
    let snap = uada::augment::CriticSnapshot {
        version: 0,
        critic1: c[0].clone(),
        critic2: c[1].clone(),
        target_critic1: c[2].clone(),
        target_critic2: c[3].clone(),
        next_policy: policy,
        target_value: None,
        normalizer: uada::replay::Normalizer::identity(1),
        gamma: 0.99,
    };
    let uwac = UwacSpec { mc_samples: 50, beta: 0.05, w_max: 1.5 };
    let w = uwac_weights(&snap, &b, &uwac, &mut MaskRng::new(1));
    let p = uada::augment::AugmentParams { mc_samples: 50, ..Default::default() };
    let vars = uada::augment::uncertainty::uncertainty(&snap, &p.mc_spec(), TdRows::of(&b), &mut MaskRng::new(1));
    for (wi, v) in w.iter().zip(&vars) {
        assert!(close(*wi as f64, (0.05 / v).clamp(0.0, 1.5), 1e-5), "w {wi} for Var {v}");
    }
    let lo = (0..b.n).min_by(|&x, &y| vars[x].total_cmp(&vars[y])).unwrap();
    let hi = (0..b.n).max_by(|&x, &y| vars[x].total_cmp(&vars[y])).unwrap();
    assert!(w[lo] > w[hi], "low-variance weight {} vs high-variance {}", w[lo], w[hi]);
}

#[test]
fn bear_dual_raises_the_multiplier_while_mmd_exceeds_the_threshold() {
    let params = BearParams {
        common: Common { hidden: vec![32, 32], ..BearParams::default().common },
        behaviour: BehaviourVae { hidden: vec![32, 32], ..BehaviourVae::default() },
        kernel_sigma: 0.5,
        mmd_threshold: 1e-4,
        warmup_steps: 1000,
        ..BearParams::default()
    };
    let mut agent = Bear::new(params, 1, 1, 1.0, 2);
    let mut mmds = Vec::new();
    for step in 0..150 {
        let s = agent.update(&narrow_batch(64, step));
        mmds.push(s.extra.iter().find(|(k, _)| *k == "mmd").unwrap().1);
    }
    assert!(agent.log_lagrange > 0.05, "log λ = {}", agent.log_lagrange);
    let early: f64 = mmds[..20].iter().sum::<f64>() / 20.0;
    let late: f64 = mmds[130..].iter().sum::<f64>() / 20.0;
    assert!(late < early, "MMD during warm-up {early} → {late}: the actor should move to the behaviour");
}

/// A small pipeline of learner `algo` ([`uada::learner::Define::SMALL`]'s
/// settings, which narrow its networks) on `dataset`.
pub(crate) fn learner_toml(dataset: &Path, algo: &str, method: &str, steps: u64) -> String {
    let learner = uada::learner::Algo::from_name(algo).expect("a registered learner");
    let own = format!("{}\n", uada::learner::kind(learner).small());
    crate::pipeline::tiny_toml(dataset, method)
        .replace("[learner]\n", &format!("[learner]\nalgo = \"{algo}\"\n{own}"))
        .replace("steps = 400", &format!("steps = {steps}"))
        .replace("every = 200", "every = 0")
}

#[test]
fn every_learner_runs_in_the_pipeline_with_uada_and_reloads() {
    let dir = temp_dir("learners_pipeline");
    let data = write_small(&dir, "d.parquet", 1500, 500);
    for algo in uada::learner::Algo::names() {
        let cfg = PipelineConfig::from_toml(&learner_toml(&data, algo, "uada", 60), Path::new("l.toml")).unwrap();
        let out = dir.join(algo);
        let s = pipeline::run(&cfg, &RunOptions { out: Some(out.clone()), ..RunOptions::default() }).unwrap();
        assert_eq!(s.steps, 60, "{algo}");
        assert!(s.final_score.is_some(), "{algo}: evaluated at the end");
        let (agent, norm, ck) = Agent::load(&out.join("checkpoint.safetensors")).unwrap();
        assert_eq!(agent.name(), algo);
        assert_eq!(ck.meta("learner").unwrap(), algo);
        assert_eq!(agent.steps(), 60);
        // reloaded policy acts like the saved one would: deterministic ones exactly
        let mut x = vec![0.1f32, -0.2, 0.3, 0.5, 0.0, -1.0];
        norm.normalize(&mut x);
        let a1 = agent.policy().act(&x, 2, &mut MaskRng::new(0));
        let a2 = agent.policy().act(&x, 2, &mut MaskRng::new(0));
        assert_eq!(a1, a2);
        assert!(a1.iter().all(|v| v.is_finite() && v.abs() <= 2.0));
    }
}

#[test]
fn bad_learner_values_are_named_before_anything_runs() {
    let base = crate::pipeline::tiny_toml(Path::new("data/pendulum-medium-v0.parquet"), "uada");
    let unknown = base.replace("[learner]\n", "[learner]\nalgo = \"sac\"\n");
    let err = PipelineConfig::from_toml(&unknown, Path::new("a.toml")).unwrap_err().to_string();
    assert!(err.contains("sac") && err.contains("td3bc") && err.contains("cql"), "{err}");
    let bad_aug = base.replace("method = \"uada\"", "method = \"mixup\"");
    let err = PipelineConfig::from_toml(&bad_aug, Path::new("a.toml")).unwrap_err().to_string();
    assert!(err.contains("mixup") && err.contains("gaussian"), "{err}");

    let cql = base.replace("[learner]\n", "[learner]\nalgo = \"cql\"\ncql_alpha = -1.0\ncql_n_actions = 0\n");
    let err = PipelineConfig::from_toml(&cql, Path::new("c.toml")).unwrap().validate().unwrap_err().to_string();
    for part in ["learner.cql_alpha", "got -1", "learner.cql_n_actions"] {
        assert!(err.contains(part), "{err:?} should mention {part:?}");
    }
    let bear = base.replace("[learner]\n", "[learner]\nalgo = \"bear\"\nmmd_sigma = 0.0\nmmd_kernel = \"gaussian\"\n");
    let err = PipelineConfig::from_toml(&bear, Path::new("b.toml")).unwrap().validate().unwrap_err().to_string();
    assert!(err.contains("learner.mmd_sigma") && err.contains("σ"), "{err}");
    let bcq = base.replace("[learner]\n", "[learner]\nalgo = \"bcq\"\nbcq_phi = 0.0\n");
    let err = PipelineConfig::from_toml(&bcq, Path::new("b.toml")).unwrap().validate().unwrap_err().to_string();
    assert!(err.contains("learner.bcq_phi"), "{err}");
    let iql = base.replace("[learner]\n", "[learner]\nalgo = \"iql\"\niql_expectile = 1.5\nreward_scale = -2.0\n");
    let err = PipelineConfig::from_toml(&iql, Path::new("i.toml")).unwrap().validate().unwrap_err().to_string();
    for part in ["learner.iql_expectile", "(0, 1)", "got 1.5", "learner.reward_scale", "got -2"] {
        assert!(err.contains(part), "{err:?} should mention {part:?}");
    }
    let kernel = base.replace("[learner]\n", "[learner]\nalgo = \"bear\"\nmmd_kernel = \"cosine\"\n");
    let err = PipelineConfig::from_toml(&kernel, Path::new("k.toml")).unwrap_err().to_string();
    assert!(err.contains("cosine") && err.contains("laplacian"), "{err}");
    // defaults differ per learner
    let mut lc: LearnerConfig = toml::from_str("algo = \"bcq\"").unwrap();
    assert_eq!(lc.resolved_shared(), (1e-3, 1e-3, vec![400, 300]));
    lc.algo = uada::learner::Algo::Cql;
    assert_eq!(lc.resolved_shared().2, vec![256, 256, 256]);
}

#[test]
fn a_restored_training_state_continues_bit_for_bit() {
    for &learner in uada::learner::Algo::ALL {
        let algo = learner.name();
        let small = uada::learner::kind(learner).small();
        let lc: LearnerConfig =
            toml::from_str(&format!("algo = \"{algo}\"\nhidden = [16, 16]\n{small}\nuncertainty_weighting = true\nuwac_mc_samples = 4"))
                .unwrap();
        let mut a = Agent::new(&lc, 1, 1, 1.0, 4);
        for step in 0..5 {
            a.update(&narrow_batch(32, step));
        }
        let bytes = a.state_bytes().unwrap();
        let mut b = Agent::new(&lc, 1, 1, 1.0, 999);
        b.restore_state(&bytes, Path::new("state.safetensors")).unwrap();
        assert_eq!(b.steps(), 5);
        for step in 5..10 {
            let sa = a.update(&narrow_batch(32, step));
            let sb = b.update(&narrow_batch(32, step));
            assert_eq!(sa, sb, "{algo}: update {step} differs after restoring");
        }
        // every tensor (networks, targets, optimiser moments) and every metadata value agree
        let (ca, cb) = (
            uada::nn::Checkpoint::from_bytes(&a.state_bytes().unwrap(), Path::new("a")).unwrap(),
            uada::nn::Checkpoint::from_bytes(&b.state_bytes().unwrap(), Path::new("b")).unwrap(),
        );
        assert!(ca.metadata == cb.metadata, "{algo}: metadata differ");
        let mut names = ca.names();
        names.sort();
        let mut names_b = cb.names();
        names_b.sort();
        assert_eq!(names, names_b);
        assert!(names.iter().any(|n| n.starts_with("opt.critic1.m.")));
        for n in names {
            assert!(ca.tensor_any(n).unwrap() == cb.tensor_any(n).unwrap(), "{algo}: tensor {n} differs");
        }
        // a state of another learner is refused by name
        let other = Agent::new(&toml::from_str::<LearnerConfig>("algo = \"td3bc\"\nhidden = [16, 16]").unwrap(), 1, 1, 1.0, 0);
        if algo != "td3bc" {
            let err = b.restore_state(&other.state_bytes().unwrap(), Path::new("x.safetensors")).unwrap_err().to_string();
            assert!(err.contains("td3bc") && err.contains(algo) && err.contains("x.safetensors"), "{err}");
        }
    }
}

/// Every learner gives the same networks on one thread and on two: the
/// networks that train at once (the twin critics; IQL's value and actor
/// beside its critics) draw what they would draw one after the other, and
/// the parallel loops (BEAR's MMD per state) sum in order. Each learner
/// runs with and without MC dropout, and the policy's actions are compared
/// as well as the critics.
#[test]
fn updates_do_not_depend_on_the_thread_count() {
    for (algo, dropout) in uada::learner::Algo::ALL.iter().flat_map(|a| [(*a, 0.0), (*a, 0.1)]) {
        let small = uada::learner::kind(algo).small();
        let lc: LearnerConfig =
            toml::from_str(&format!("algo = \"{}\"\nhidden = [32, 32]\n{small}\ndropout = {dropout}", algo.name())).unwrap();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut agent = Agent::new(&lc, 1, 1, 1.0, 7);
                for k in 0..4 {
                    agent.update(&narrow_batch(64, k));
                }
                let snap = agent.snapshot(1, uada::replay::Normalizer { mean: vec![0.0], std: vec![1.0] });
                let states: Vec<f32> = (0..16).map(|i| i as f32 / 8.0 - 1.0).collect();
                let actions = agent.policy().act(&states, 16, &mut uada::nn::MaskRng::new(3));
                (snap.critic1.params(), snap.critic2.params(), snap.target_critic1.params(), actions)
            })
        };
        assert!(run(1) == run(2), "{algo} (dropout {dropout}): one thread and two threads differ");
    }
}

/// TD3+BC's BC term is in normalised action units, `mean((π(s) − a)/M)²`,
/// on both paths, so α means the same on Pendulum's ±2 as on MuJoCo's ±1
/// (the reference code's meaning).
#[test]
fn td3bc_behaviour_cloning_is_in_normalised_action_units() {
    use uada::learner::{Td3Bc, Td3BcParams};
    use uada::nn::{with_backend, Backend, Pass};
    for backend in [Backend::Fast, Backend::Dfdx] {
        let m = 2.0f32;
        let params = Td3BcParams {
            alpha: 0.0,
            delayed: DelayedActor { policy_delay: 1, ..DelayedActor::default() },
            common: Common { hidden: vec![16, 16], ..Td3BcParams::default().common },
            ..Td3BcParams::default()
        };
        let mut agent = Td3Bc::new(params, 1, 1, m, 3);
        let mut b = narrow_batch(32, 4);
        b.action.iter_mut().for_each(|a| *a *= m);
        let pi = agent.actor.forward(&b.obs, b.n, Pass::Mean);
        let want: f64 = pi.iter().zip(&b.action).map(|(p, a)| (((p - a) / m) as f64).powi(2)).sum::<f64>() / b.n as f64;
        let got = with_backend(backend, || agent.update(&b)).actor_loss.unwrap();
        assert!((got - want).abs() <= 1e-5 * want.max(1e-9), "{backend:?}: actor loss {got}, BC in normalised units {want}");
    }
}

/// A pipeline's critics train without dropout unless something needs MC
/// dropout (the UADA augmenter, UWAC weighting); a value set is kept.
#[test]
fn baselines_train_critics_without_dropout() {
    let cfg = |augment: &str, learner: &str| {
        let text = format!("[dataset]\npath = \"x.parquet\"\n[augment]\nmethod = \"{augment}\"\n[learner]\n{learner}\n");
        PipelineConfig::from_toml(&text, Path::new("p.toml")).unwrap().learner.dropout
    };
    assert_eq!(cfg("none", ""), Some(0.0));
    assert_eq!(cfg("gaussian", ""), Some(0.0));
    assert_eq!(cfg("adversarial", ""), Some(0.0));
    assert_eq!(cfg("uada", ""), Some(0.1));
    assert_eq!(cfg("none", "uncertainty_weighting = true"), Some(0.1));
    assert_eq!(cfg("none", "dropout = 0.3"), Some(0.3));
    assert_eq!(cfg("uada", "dropout = 0.0"), Some(0.0));
}

/// Every learner's `algo` name parses to its own variant, builds a learner
/// that reports that name, and has a table label.
#[test]
fn every_learner_is_named_once_and_builds_from_its_name() {
    for &algo in uada::learner::Algo::ALL {
        let lc: LearnerConfig = toml::from_str(&format!("algo = \"{}\"", algo.name())).unwrap();
        assert_eq!(lc.algo, algo);
        assert_eq!(Agent::new(&lc, 3, 1, 2.0, 0).name(), algo.name());
        assert!(!uada::learner::kind(algo).label().is_empty());
    }
}

/// IQL as the reference code trains it: the actor's learning rate decays
/// by a cosine to 0 over `learner.steps`, the value loss is the expectile
/// one, and a pipeline scales rewards by `1000 / (max − min episode
/// return)` of its dataset when `reward_scale` is unset (kept in the
/// checkpoint's learner table).
#[test]
fn iql_follows_its_reference_settings() {
    use uada::learner::{Iql, IqlParams};
    let mut agent = Iql::new(
        IqlParams { common: Common { hidden: vec![16, 16], ..IqlParams::default().common }, max_steps: 8, ..IqlParams::default() },
        1,
        1,
        1.0,
        3,
    );
    for k in 0..8u64 {
        let s = agent.update(&narrow_batch(32, k));
        let lr = s.extra.iter().find(|(n, _)| *n == "actor_lr").unwrap().1;
        let want = 3e-4 * 0.5 * (1.0 + (std::f64::consts::PI * k as f64 / 8.0).cos());
        assert!((lr - want).abs() < 1e-9, "update {k}: actor lr {lr} vs {want}");
        assert!(s.extra.iter().any(|(n, v)| *n == "value_loss" && v.is_finite() && *v >= 0.0));
    }
    // the expectile loss: with τ near 1, V is pushed above the critics' values
    let mut up = Iql::new(
        IqlParams { common: Common { hidden: vec![16, 16], ..IqlParams::default().common }, expectile: 0.95, ..IqlParams::default() },
        1,
        1,
        1.0,
        3,
    );
    let mut down = Iql::new(
        IqlParams { common: Common { hidden: vec![16, 16], ..IqlParams::default().common }, expectile: 0.05, ..IqlParams::default() },
        1,
        1,
        1.0,
        3,
    );
    let (mut a_up, mut a_down) = (0.0, 0.0);
    for k in 0..300u64 {
        let b = narrow_batch(64, k);
        a_up = up.update(&b).extra.iter().find(|(n, _)| *n == "advantage").unwrap().1;
        a_down = down.update(&b).extra.iter().find(|(n, _)| *n == "advantage").unwrap().1;
    }
    assert!(a_up < 0.0 && a_down > 0.0, "mean advantage with τ 0.95: {a_up}, with τ 0.05: {a_down}");
    // the pipeline's reward scale
    let dir = temp_dir("iql_reward_scale");
    let data = write_small(&dir, "d.parquet", 1500, 500);
    let (c, lo, hi) = uada::learner::iql::reward_scale_of(&data).unwrap();
    let r = uada::data::inspect::inspect(&data).unwrap().episode_return;
    assert_eq!((lo, hi), (r.min, r.max));
    assert!((c - 1000.0 / (r.max - r.min)).abs() < 1e-12 * c);
    let cfg = PipelineConfig::from_toml(&learner_toml(&data, "iql", "none", 20), Path::new("l.toml")).unwrap();
    let out = dir.join("run");
    pipeline::run(&cfg, &RunOptions { out: Some(out.clone()), ..RunOptions::default() }).unwrap();
    let ck = uada::nn::Checkpoint::load(&out.join("checkpoint.safetensors")).unwrap();
    let table: serde_json::Value = serde_json::from_str(ck.meta("learner_config").unwrap()).unwrap();
    assert!((table["reward_scale"].as_f64().unwrap() - c).abs() < 1e-12 * c, "{table}");
}

/// IQL's actor loss is the advantage-weighted Gaussian negative
/// log-likelihood in normalised action units: with β = 0 every weight is 1
/// and the loss of the first update is the mean NLL of the batch's actions
/// under mean `π(s)/M` and `σ = 1` (log σ starts at 0); with the
/// deterministic policy it is `mean ‖(π(s) − a)/M‖²`.
#[test]
fn iql_actor_loss_is_the_weighted_gaussian_nll() {
    use uada::learner::{Iql, IqlParams};
    use uada::nn::Pass;
    let m = 2.0f32;
    for deterministic in [false, true] {
        let params = IqlParams {
            common: Common { hidden: vec![16, 16], ..IqlParams::default().common },
            temperature: 0.0,
            deterministic,
            ..IqlParams::default()
        };
        let mut agent = Iql::new(params, 1, 1, m, 5);
        let mut b = narrow_batch(32, 6);
        b.action.iter_mut().for_each(|a| *a *= m);
        let pi = agent.actor.forward(&b.obs, b.n, Pass::Mean);
        let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let want: f64 = pi
            .iter()
            .zip(&b.action)
            .map(|(p, a)| {
                let d = ((a - p) / m) as f64;
                if deterministic {
                    d * d
                } else {
                    0.5 * d * d + half_ln_2pi
                }
            })
            .sum::<f64>()
            / b.n as f64;
        let got = agent.update(&b).actor_loss.unwrap();
        assert!((got - want).abs() <= 1e-5 * want.abs().max(1e-9), "deterministic {deterministic}: actor loss {got} vs {want}");
    }
}

/// The registry's bookkeeping holds for every registered learner: the
/// shared keys listed are exactly `Config`'s fields; no learner's own key
/// is shared or another learner's; every restricted shared key is read by
/// some learner and only restricted keys are named in `READS`; each
/// learner's small settings are its own or shared keys.
#[test]
fn every_key_is_shared_or_one_learners_own() {
    use std::collections::BTreeSet;
    use uada::learner::config::{RESTRICTED_KEYS, SHARED_KEYS};
    use uada::learner::{kind, Algo};
    let full = LearnerConfig {
        batch_size: Some(8),
        dropout: Some(0.1),
        actor_lr: Some(1e-3),
        critic_lr: Some(1e-3),
        hidden: Some(vec![8]),
        latent_dim: Some(2),
        ..LearnerConfig::default()
    };
    let serde_json::Value::Object(fields) = serde_json::to_value(&full).unwrap() else { panic!("a table") };
    let fields: BTreeSet<&str> = fields.keys().map(String::as_str).collect();
    assert_eq!(fields, SHARED_KEYS.iter().copied().collect::<BTreeSet<_>>(), "SHARED_KEYS must list Config's fields");
    let mut owner: std::collections::BTreeMap<&str, &str> = Default::default();
    for &algo in Algo::ALL {
        let k = kind(algo);
        for key in k.own_keys() {
            assert!(!SHARED_KEYS.contains(key), "{}: own key `{key}` is also shared", algo.name());
            if let Some(other) = owner.insert(key, algo.name()) {
                panic!("`{key}` is an own key of both {other} and {}: declare it shared", algo.name());
            }
        }
        for key in k.reads() {
            assert!(RESTRICTED_KEYS.contains(key), "{}: READS names `{key}`, which is not a restricted shared key", algo.name());
        }
        let small: toml::Table = toml::from_str(k.small()).unwrap();
        assert!(uada::learner::key_problems(algo, small.keys().map(String::as_str)).is_empty(), "{}: SMALL sets foreign keys", algo.name());
        let lc: LearnerConfig = toml::from_str(&format!("algo = \"{}\"\n{}", algo.name(), k.small())).unwrap();
        assert!(lc.problems().is_empty(), "{}: {:?}", algo.name(), lc.problems());
    }
    for key in RESTRICTED_KEYS {
        assert!(Algo::ALL.iter().any(|a| kind(*a).reads().contains(key)), "restricted key `{key}` is read by no learner");
    }
}

/// A key no learner reads, and another learner's own key, are refused by
/// name when a pipeline file is parsed, for every registered learner.
#[test]
fn unknown_and_foreign_learner_keys_are_refused_for_every_learner() {
    use uada::learner::{kind, Algo};
    let base = crate::pipeline::tiny_toml(Path::new("data/pendulum-medium-v0.parquet"), "none");
    for &algo in Algo::ALL {
        let typo = base.replace("[learner]\n", &format!("[learner]\nalgo = \"{}\"\nstepz = 3\n", algo.name()));
        let err = PipelineConfig::from_toml(&typo, Path::new("t.toml")).unwrap_err().to_string();
        assert!(err.contains("learner.stepz") && err.contains("unknown key") && err.contains("t.toml"), "{err}");
        for &other in Algo::ALL.iter().filter(|o| **o != algo) {
            let Some(key) = kind(other).own_keys().iter().find(|k| !kind(algo).own_keys().contains(k)) else { continue };
            let value = serde_json::to_value(kind(other).own_resolved(&toml::from_str(&format!("algo = \"{}\"", other.name())).unwrap()))
                .unwrap()
                .get(key)
                .cloned();
            let Some(value) = value.filter(|v| !v.is_null()) else { continue };
            let text = base.replace("[learner]\n", &format!("[learner]\nalgo = \"{}\"\n{key} = {value}\n", algo.name()));
            let err = PipelineConfig::from_toml(&text, Path::new("f.toml")).unwrap_err().to_string();
            assert!(err.contains(&format!("learner.{key}")) && err.contains(other.name()), "{err}");
        }
    }
}
