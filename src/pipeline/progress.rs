//! The run's progress display: a bar on a terminal, a plain line every 10 s
//! otherwise.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crate::pipeline::control::Control;

/// Progress of a run of `steps` learner steps.
pub struct Progress {
    bar: indicatif::ProgressBar,
    started: Instant,
    last_plain: Instant,
    /// The learner step at the first update (a resumed run starts past 0).
    first_step: Option<u64>,
}

pub use crate::progress::hms;

impl Progress {
    pub fn new(steps: u64, started: Instant) -> Progress {
        let bar = indicatif::ProgressBar::new(steps);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps  {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        Progress { bar, started, last_plain: Instant::now(), first_step: None }
    }

    /// Shows the learner's rate, the time left at that rate, the store's
    /// size, the augmented count and the latest score.
    pub fn update(&mut self, ctl: &Control) {
        let steps = ctl.steps.load(Ordering::Relaxed);
        let first = *self.first_step.get_or_insert(steps);
        // the rate of this process's steps (a resumed run's earlier ones took no time here)
        let rate = steps.saturating_sub(first) as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
        let left = self.bar.length().unwrap_or(0).saturating_sub(steps);
        let eta = if rate > 0.0 { hms(left as f64 / rate) } else { "-".into() };
        let score = ctl.score().map_or_else(|| "-".to_string(), |s| format!("{s:.1}"));
        let msg = format!(
            "{rate:.0} steps/s | ETA {eta} | store {} | augmented {} | score {score}",
            ctl.store_len.load(Ordering::Relaxed),
            ctl.augmented.load(Ordering::Relaxed),
        );
        self.bar.set_position(steps);
        if self.bar.is_hidden() {
            // Not a terminal: a plain line every 10 s instead of a bar.
            if self.last_plain.elapsed() >= Duration::from_secs(10) {
                eprintln!("step {steps}/{} | {msg}", self.bar.length().unwrap_or(0));
                self.last_plain = Instant::now();
            }
        } else {
            self.bar.set_message(msg);
        }
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
