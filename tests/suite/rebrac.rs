//! ReBRAC: its reference settings, both BC penalties, the next actions the
//! store finds, the βs a pipeline picks by dataset name, bad values and
//! keys of other learners, and the same update on both network paths.

use std::path::Path;

use uada::data::schema::Transitions;
use uada::learner::rebrac::{betas_for, DEFAULT_BETAS};
use uada::learner::Config as LearnerConfig;
use uada::learner::Learner;
use uada::learner::{Rebrac, RebracParams};
use uada::nn::Pass;
use uada::pipeline::config::PipelineConfig;
use uada::pipeline::{self, RunOptions};
use uada::replay::ReplayStore;

use crate::learners::{learner_toml, narrow_batch};
use crate::support::*;

fn small(actor_beta: f64, critic_beta: f64) -> RebracParams {
    let mut p = RebracParams { actor_beta, critic_beta, ..RebracParams::default() };
    p.common.hidden = vec![32, 32];
    p
}

/// The reference code's settings: 3 × 256 networks, Adam 1e-3, batch 1024,
/// LayerNorm in the critics only, checkpointed under PyTorch's names.
#[test]
fn rebrac_follows_its_reference_settings() {
    let lc: LearnerConfig = toml::from_str("algo = \"rebrac\"").unwrap();
    assert_eq!(lc.resolved_shared(), (1e-3, 1e-3, vec![256, 256, 256]));
    assert_eq!(lc.batch(), 1024);
    let td3: LearnerConfig = toml::from_str("algo = \"td3bc\"").unwrap();
    assert_eq!(td3.batch(), 256, "other learners keep 256");
    let p = uada::learner::RebracParams::from_config(&lc, &Default::default());
    assert_eq!((p.actor_beta, p.critic_beta), DEFAULT_BETAS);
    assert_eq!(
        (p.delayed.policy_noise, p.delayed.noise_clip, p.delayed.policy_delay, p.common.tau, p.common.gamma),
        (0.2, 0.5, 2, 0.005, 0.99)
    );
    let agent = Rebrac::new(small(0.01, 0.01), 1, 1, 1.0, 1);
    assert!(agent.critics.critic1.spec().layer_norm && agent.critics.target2.spec().layer_norm);
    assert!(!agent.actor.spec().layer_norm, "the reference actor has no LayerNorm");
    let names: Vec<String> = agent.critics.critic1.named_tensors("critic1").into_iter().map(|t| t.0).collect();
    assert!(names.contains(&"critic1.norms.1.weight".to_string()) && names.contains(&"critic1.norms.0.bias".to_string()), "{names:?}");
    // the actor trains every second update
    let mut agent = agent;
    let trained: Vec<bool> = (0..4).map(|k| agent.update(&narrow_batch(32, k)).actor_loss.is_some()).collect();
    assert_eq!(trained, [false, true, false, true]);
}

/// β₁ pulls the actor to the dataset's actions; β₂ lowers the TD target by
/// the distance of the smoothed next action from the dataset's.
#[test]
fn both_bc_penalties_act() {
    // actor: with a large β₁ the policy ends near the behaviour (a ≈ 0.3 s), with β₁ = 0 it does not
    let gap = |beta1: f64| {
        let mut a = Rebrac::new(small(beta1, 0.0), 1, 1, 1.0, 2);
        for k in 0..300 {
            a.update(&narrow_batch(64, k));
        }
        let b = narrow_batch(256, 999);
        let pi = a.actor.forward(&b.obs, b.n, Pass::Mean);
        pi.iter().zip(&b.obs).map(|(p, s)| ((p - 0.3 * s) as f64).powi(2)).sum::<f64>() / b.n as f64
    };
    let (tight, free) = (gap(10.0), gap(0.0));
    assert!(tight < 0.01 && tight < free / 4.0, "squared distance to the behaviour: β₁ = 10 → {tight}, β₁ = 0 → {free}");
    // critic: next actions far from the policy's, a large β₂ → lower Q
    let q_after = |beta2: f64| {
        let mut a = Rebrac::new(small(0.0, beta2), 1, 1, 1.0, 3);
        let mut q = 0.0;
        for k in 0..200 {
            let mut b = narrow_batch(64, k);
            b.next_action.iter_mut().for_each(|v| *v = if *v > 0.0 { -1.0 } else { 1.0 });
            q = a.update(&b).q_mean;
        }
        q
    };
    let (penalised, plain) = (q_after(1.0), q_after(0.0));
    assert!(penalised < plain - 1.0, "mean Q with β₂ = 1: {penalised}, with β₂ = 0: {plain}");
}

/// ReBRAC's update goes through the network paths' vector-Jacobian
/// products only, so it is the same on the fast path and on dfdx's tape
/// (LayerNorm's backward pass included) to float rounding.
#[test]
fn rebrac_updates_agree_between_the_fast_path_and_dfdx() {
    use uada::nn::{with_backend, Backend};
    let run = |backend: Backend| {
        with_backend(backend, || {
            let mut agent = Rebrac::new(small(0.05, 0.1), 1, 1, 1.0, 8);
            let stats: Vec<_> = (0..4).map(|k| agent.update(&narrow_batch(64, k))).collect();
            (agent, stats)
        })
    };
    let (fast, sf) = run(Backend::Fast);
    let (dfdx, sd) = run(Backend::Dfdx);
    for (a, b) in sf.iter().zip(&sd) {
        assert!((a.critic_loss - b.critic_loss).abs() <= 1e-3 * (1.0 + b.critic_loss.abs()), "{a:?} vs {b:?}");
        if let (Some(x), Some(y)) = (a.actor_loss, b.actor_loss) {
            assert!((x - y).abs() <= 1e-3 * (1.0 + y.abs()), "actor loss {x} vs {y}");
        }
    }
    for (f, d) in
        [(&fast.actor, &dfdx.actor), (&fast.critics.critic1, &dfdx.critics.critic1), (&fast.critics.target2, &dfdx.critics.target2)]
    {
        for (pf, pd) in f.params().iter().zip(d.params()) {
            for (x, y) in pf.iter().zip(&pd) {
                assert!((x - y).abs() <= 1e-4, "parameter {x} vs {y}");
            }
        }
    }
}

/// The store's next action of a record is the action of the original with
/// its episode and the next step; an augmented record (same episode and
/// step, moved state) has its source's; an episode's last step has its own.
#[test]
fn the_store_finds_each_records_next_action() {
    let mut t = Transitions::new(1, 1);
    // two episodes of three steps, stored out of order
    for (ep, step) in [(1u64, 2u32), (0, 0), (1, 0), (0, 1), (0, 2), (1, 1)] {
        let mut row = Transitions::new(1, 1);
        row.obs = vec![step as f32];
        row.next_obs = vec![step as f32 + 1.0];
        row.action = vec![(10 * ep + step as u64) as f32];
        row.reward = vec![0.0];
        row.terminal = vec![false];
        row.timeout = vec![step == 2];
        row.episode = vec![ep];
        row.step = vec![step];
        row.origin = vec![uada::data::schema::Origin::Dataset];
        row.parent = vec![0];
        row.uncertainty = vec![0.0];
        row.epsilon = vec![0.0];
        row.generation = vec![0];
        row.critic_version = vec![0];
        t.push_from(&row, 0);
    }
    let mut store = ReplayStore::new(t.clone(), 4);
    store.track_next_actions();
    // an augmented copy of (episode 0, step 0) with a moved state
    let mut aug = Transitions::new(1, 1);
    aug.push_from(&t, 1);
    aug.obs[0] = 0.5;
    aug.generation[0] = 1;
    let ids = store.insert_augmented(&aug);
    let mut next = Vec::new();
    store.next_actions_into(&[0, 1, 2, 3, 4, 5, ids[0]], &mut next);
    // rows: (1,2) last → own 12; (0,0) → (0,1) = 1; (1,0) → (1,1) = 11; (0,1) → 2; (0,2) last → own 2; (1,1) → 12; augmented (0,0) → 1
    assert_eq!(next, [12.0, 1.0, 11.0, 2.0, 2.0, 12.0, 1.0]);
}

/// Unset βs come from the paper's table by the dataset's name (else
/// ReBRAC's defaults), and the run's summary says which and why.
#[test]
fn the_betas_follow_the_dataset_name_and_the_run_says_so() {
    assert_eq!(betas_for("hopper-medium-v0").0, 0.01);
    assert_eq!(betas_for("hopper-medium-v0").1, 0.001);
    let w = betas_for("Walker2d-Medium-Replay-v2");
    assert_eq!((w.0, w.1), (0.05, 0.01));
    let (b1, b2, why) = betas_for("halfcheetah-medium-expert-v0");
    assert_eq!((b1, b2), DEFAULT_BETAS, "no prefix matching: medium-expert is not medium");
    assert!(why.contains("no entry") && why.contains("halfcheetah-medium-expert-v0"), "{why}");

    let dir = temp_dir("rebrac_betas");
    let data = write_small(&dir, "hopper-medium-v0.parquet", 1500, 500);
    let cfg = PipelineConfig::from_toml(&learner_toml(&data, "rebrac", "none", 20), Path::new("r.toml")).unwrap();
    let out = dir.join("run");
    let s = pipeline::run(&cfg, &RunOptions { out: Some(out.clone()), ..RunOptions::default() }).unwrap();
    let name = uada::data::io::read::TransitionReader::open(&data).unwrap().meta().dataset.clone();
    let (want1, want2, _) = betas_for(if name.is_empty() { "hopper-medium-v0" } else { &name });
    let got: Vec<(String, f64)> = s.learner_resolved.iter().map(|r| (r.key.clone(), r.value)).collect();
    assert_eq!(got, [("actor_beta".to_string(), want1), ("critic_beta".to_string(), want2)]);
    assert!(s.learner_resolved.iter().all(|r| r.why.contains("dataset")), "{:?}", s.learner_resolved);
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(text.contains("learner_resolved") && text.contains("actor_beta"), "{text}");
    // set in the file: nothing resolved
    let set = learner_toml(&data, "rebrac", "none", 20)
        .replace("algo = \"rebrac\"\n", "algo = \"rebrac\"\nactor_beta = 0.2\ncritic_beta = 0.0\n");
    let cfg = PipelineConfig::from_toml(&set, Path::new("r.toml")).unwrap();
    let s = pipeline::run(&cfg, &RunOptions { out: Some(dir.join("set")), ..RunOptions::default() }).unwrap();
    assert!(s.learner_resolved.is_empty());
}

/// A negative β is refused with its range; a key only another learner
/// reads is refused by name, for ReBRAC and IQL alike.
#[test]
fn bad_rebrac_values_and_other_learners_keys_are_refused() {
    let base = crate::pipeline::tiny_toml(Path::new("data/pendulum-medium-v0.parquet"), "none");
    let neg = base.replace("[learner]\n", "[learner]\nalgo = \"rebrac\"\nactor_beta = -0.1\n");
    let err = PipelineConfig::from_toml(&neg, Path::new("n.toml")).unwrap().validate().unwrap_err().to_string();
    for part in ["learner.actor_beta", "≥ 0", "got -0.1"] {
        assert!(err.contains(part), "{err:?} should mention {part:?}");
    }
    for (algo, key, owner) in
        [("rebrac", "iql_expectile = 0.8", "iql"), ("iql", "actor_beta = 0.1", "rebrac"), ("iql", "alpha = 2.0", "td3bc")]
    {
        let text = base.replace("[learner]\n", &format!("[learner]\nalgo = \"{algo}\"\n{key}\n"));
        let err = PipelineConfig::from_toml(&text, Path::new("k.toml")).unwrap_err().to_string();
        let name = key.split(' ').next().unwrap();
        assert!(err.contains(&format!("learner.{name}")) && err.contains(owner) && err.contains("k.toml"), "{err}");
    }
    // the learner's own keys and the shared ones are fine
    let ok = base.replace("[learner]\n", "[learner]\nalgo = \"rebrac\"\nactor_beta = 0.1\npolicy_noise = 0.1\ngamma = 0.98\n");
    PipelineConfig::from_toml(&ok, Path::new("ok.toml")).unwrap().validate().unwrap();
}
