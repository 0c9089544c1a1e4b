//! `uada bench` rows for the Gymnasium bridge: environment steps per second
//! through the bridge against the same environments stepped directly in
//! Python, in the same run.
//!
//! Both sides make their environments with `gymnasium.make` (the same
//! wrappers: time limit, order enforcing, the passive checker), step K of
//! them in lock step with uniform random actions drawn up front, and reset
//! an environment with the next seed when its episode ends. The direct
//! baseline is a tight Python loop with no framing at all; it runs before
//! and after the bridge and the better of its two figures is the
//! denominator, so a slow spell on a shared machine only counts against
//! the bridge.

use std::time::Instant;

use super::row::{row, BenchRow};
use crate::env;
use crate::error::{Error, Result};
use crate::nn::MaskRng;

/// The direct baseline: `python -c DIRECT ENV K STEPS` prints steps/s.
const DIRECT: &str = r#"
import sys, time
import numpy as np
import gymnasium as gym
env_id, k, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
envs = [gym.make(env_id) for _ in range(k)]
rng = np.random.default_rng(0)
sp = envs[0].action_space
acts = rng.uniform(sp.low, sp.high, size=(steps, k, sp.shape[0])).astype(sp.dtype)
seed = 0
for e in envs:
    e.reset(seed=seed); seed += 1
t0 = time.perf_counter()
for t in range(steps):
    row = acts[t]
    for j in range(k):
        _, _, term, trunc, _ = envs[j].step(row[j])
        if term or trunc:
            envs[j].reset(seed=seed); seed += 1
print(steps * k / (time.perf_counter() - t0))
"#;

fn direct(python: &str, id: &str, k: usize, steps: usize) -> Result<f64> {
    let out = std::process::Command::new(python)
        .args(["-c", DIRECT, id, &k.to_string(), &steps.to_string()])
        .output()
        .map_err(|e| Error::Other(format!("running {python} for the direct Gymnasium baseline: {e}")))?;
    let text = String::from_utf8_lossy(&out.stdout);
    text.trim()
        .parse()
        .map_err(|_| Error::Other(format!("the direct Gymnasium baseline failed: {}", String::from_utf8_lossy(&out.stderr).trim())))
}

fn bridged(python: &str, id: &str, k: usize, steps: usize) -> Result<f64> {
    let mut envs = env::make_vec(id, k, Some(python))?;
    let spec = envs.spec().clone();
    let mut rng = MaskRng::new(0);
    let acts = spec.random_actions(steps * k, &mut rng);
    let all: Vec<usize> = (0..k).collect();
    let mut seed = k as u64;
    envs.reset(&all, &(0..k as u64).collect::<Vec<_>>())?;
    let ad = spec.act_dim;
    let t0 = Instant::now();
    for t in 0..steps {
        let row = &acts[t * k * ad..(t + 1) * k * ad];
        let s = envs.step(&all, row)?;
        for (j, st) in s.iter().enumerate() {
            if st.terminated || st.truncated {
                envs.reset(&[j], &[seed])?;
                seed += 1;
            }
        }
    }
    Ok((steps * k) as f64 / t0.elapsed().as_secs_f64())
}

/// Bridge and direct steps/s for `id` at K = 1 and K = 10, and their ratio.
pub fn bridge_rows(quick: bool, python: &str, id: &str, rows: &mut Vec<BenchRow>) -> Result<()> {
    for k in [1usize, 10] {
        let steps = if quick { 4_000 / k } else { 20_000 / k };
        let before = direct(python, id, k, steps)?;
        let ours = bridged(python, id, k, steps)?;
        let after = direct(python, id, k, steps)?;
        let base = before.max(after);
        let mut r = row(format!("gymnasium bridge {id} K={k}"), ours, "env steps/s");
        r.note = format!("direct Gymnasium {base:.0} steps/s (better of {before:.0}, {after:.0}); ratio {:.2}", ours / base);
        rows.push(r);
    }
    Ok(())
}
