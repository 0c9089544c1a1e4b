//! MountainCarContinuous-v0 against values computed from Gymnasium's
//! published equations (power 0.0015, max speed 0.07, positions [−1.2, 0.6],
//! goal 0.45, reward 100·goal − 0.1·a², state kept in float32).

use uada::env::mountain_car::MountainCar;
use uada::env::{self, Env};

fn check(start: (f32, f32), actions: &[f32], expected: &[(f64, [f64; 2], bool)]) {
    let mut car = MountainCar::new(0);
    car.set_state(start.0, start.1);
    for (k, (a, (reward, obs, term))) in actions.iter().zip(expected).enumerate() {
        let s = car.step(&[*a]);
        assert!((s.reward - reward).abs() < 1e-6, "step {k}: reward expected {reward}, got {}", s.reward);
        for d in 0..2 {
            assert!((s.obs[d] as f64 - obs[d]).abs() < 1e-6, "step {k}: obs[{d}] expected {}, got {}", obs[d], s.obs[d]);
        }
        assert_eq!(s.terminated, *term, "step {k}");
    }
}

#[test]
fn matches_gymnasium_equations_step_by_step() {
    check(
        (-0.52, 0.0),
        &[1.0, 1.0, -0.5, 2.0, -1.7, 0.3, 0.0, -1.0, 1.0, 0.8],
        &[
            (-0.1, [-0.5185269713401794, 0.0014730095863342285], false),
            (-0.1, [-0.5155919790267944, 0.002934972522780299], false),
            (-0.025, [-0.5134670734405518, 0.0021249272394925356], false),
            (-0.4, [-0.5099180936813354, 0.003548951121047139], false),
            (-0.289, [-0.5079717040061951, 0.001946374773979187], false),
            (-0.009, [-0.5056924819946289, 0.002279214560985565], false),
            (0.0, [-0.5035474896430969, 0.002144981874153018], false),
            (-0.1, [-0.503052830696106, 0.0004946879344061017], false),
            (-0.1, [-0.5012121200561523, 0.0018406908493489027], false),
            (-0.06400000000000002, [-0.4983392059803009, 0.002872917102649808], false),
        ],
    );
}

#[test]
fn left_wall_stops_the_car_and_the_goal_terminates() {
    check(
        (-1.17, -0.05),
        &[-1.0, -1.0, 0.5],
        &[
            (-0.1, [-1.2000000476837158, 0.0], false),
            (-0.1, [-1.1992582082748413, 0.0007418958703055978], false),
            (-0.025, [-1.1955219507217407, 0.0037362482398748398], false),
        ],
    );
    check(
        (0.43, 0.015),
        &[1.0, 1.0],
        &[(-0.1, [0.44580721855163574, 0.015807198360562325], false), (99.9, [0.4625362753868103, 0.016729043796658516], true)],
    );
}

#[test]
fn reset_range_time_limit_and_expert() {
    let mut e = env::make("MountainCarContinuous-v0").unwrap();
    for s in 0..200 {
        let o = e.reset(Some(s));
        assert!((-0.6..-0.4).contains(&o[0]) && o[1] == 0.0, "{o:?}");
    }
    e.reset(Some(1));
    let mut k = 0;
    loop {
        k += 1;
        let s = e.step(&[0.0]);
        if s.truncated || s.terminated {
            assert!(s.truncated && k == 999, "doing nothing never reaches the goal; truncated at 999, got {k}");
            break;
        }
    }
    let ret = env::run_episode(e.as_mut(), 3, &mut |o| vec![uada::env::mountain_car::expert_action(o)]);
    assert!(ret > 85.0, "expert return {ret}");
}

#[test]
fn shipped_mountain_car_datasets_span_random_to_expert() {
    let mut scores = Vec::new();
    for p in ["random", "medium", "expert"] {
        let (t, meta) = uada::data::io::read_transitions(format!("data/mountaincar-{p}-v0.parquet")).unwrap();
        assert_eq!((t.obs_dim, t.act_dim, t.len()), (2, 1, 100_000));
        assert_eq!(meta.env, "MountainCarContinuous-v0");
        let r = uada::tools::collect::episode_returns(&t);
        scores.push(meta.normalized_score(r.iter().sum::<f64>() / r.len() as f64).unwrap());
    }
    assert!(scores[0] < 5.0 && (40.0..=60.0).contains(&scores[1]) && scores[2] > 95.0, "{scores:?}");
}
