use uada::*;
use std::time::Instant;
#[test]
fn scratch() {
    let (t, m) = collect::collect("Pendulum-v1", collect::Behavior::Medium, 100000, 0).unwrap();
    let norm = store::Normalizer::fit(&t);
    let st = store::ReplayStore::new(t.clone(), 1000);
    let mut rng = nn::MaskRng::new(1);
    let mut ag = learner::Td3Bc::new(learner::Td3BcParams::default(), 3, 1, 2.0, 0);
    let t0 = Instant::now();
    for step in 1..=10000 {
        let (s, _) = st.sample(256, &mut rng, None);
        let b = store::Batch::from_transitions(&s, &norm);
        let stats = ag.update(&b);
        if step % 1000 == 0 {
            let e = eval::evaluate(&ag.actor, &norm, "Pendulum-v1", 10, 99, &m).unwrap();
            println!("step {step} {:.1}s closs {:.3} q {:.1} ret {:.1} score {:.1}", t0.elapsed().as_secs_f64(), stats.critic_loss, stats.q_mean, e.mean_return, e.normalized_score.unwrap());
        }
    }
    let snap = ag.snapshot(1, norm.clone());
    let mut aug = augment::Augmenter::new(augment::AugmentParams::default(), 0).unwrap();
    let (s, ids) = st.sample(256, &mut rng, None);
    let t0 = Instant::now();
    let out = aug.augment(&snap, &s, &ids);
    println!("augment 256 T=100: {:.3}s", t0.elapsed().as_secs_f64());
    for i in 0..5 { println!("var {} eps {} obs {:?} -> {:?}", out.uncertainty[i], out.epsilon[i], s.obs_row(i), out.obs_row(i)); }
}
