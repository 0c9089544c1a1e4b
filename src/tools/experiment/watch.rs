//! An experiment's time left while its cells run.
//!
//! Each running cell's pipeline keeps a shared counter at its learner step
//! ([`RunOptions::steps`](crate::pipeline::RunOptions)). From those the
//! estimate is work-based, not cell-based: the learner steps this
//! invocation has done (a resumed cell's steps before its checkpoint took
//! no time here and are not counted) against the steps still to do in the
//! running and unstarted cells, at the rate so far. So the first estimate
//! comes seconds after the start, not after the first cell finishes.
//!
//! On a terminal one line is redrawn in place; elsewhere (a log file, CI) a
//! plain line is printed every `every` (`uada experiment --progress-every`,
//! 10 s by default): cells done of the total, elapsed,
//! ETA, and each running cell's step. The lines a finished cell prints go
//! through [`Watch::println`], so they do not garble the redrawn line.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::progress::hms;

/// A counter's value before the run has set it (the run sets its start
/// step, a resumed run's checkpoint step, within 50 ms of starting).
const UNSET: u64 = u64::MAX;

struct Live {
    id: String,
    step: Arc<AtomicU64>,
    total: u64,
    /// The first step seen: work done here is counted from it.
    first: Option<u64>,
}

impl Live {
    /// (steps done here, steps left) as of now.
    fn work(&mut self) -> (u64, u64) {
        let now = self.step.load(Ordering::Relaxed);
        if now == UNSET {
            return (0, self.total);
        }
        let first = *self.first.get_or_insert(now);
        (now.saturating_sub(first), self.total.saturating_sub(now))
    }
}

struct State {
    done_cells: usize,
    /// Steps done here by the finished cells.
    done_work: u64,
    /// Steps of the cells not started yet.
    unstarted: u64,
    running: Vec<Live>,
}

/// Progress of one invocation's `total` cells.
pub struct Watch {
    started: Instant,
    total: usize,
    state: Mutex<State>,
    bar: indicatif::ProgressBar,
    show: bool,
    every: Duration,
}

impl Watch {
    /// A watch over cells of `steps` learner steps each (this invocation's
    /// cells, in order); nothing is drawn unless `show`, and a
    /// non-terminal gets a line `every` so often.
    pub fn new(steps: &[u64], show: bool, every: Duration) -> Watch {
        let bar = if show { indicatif::ProgressBar::new_spinner() } else { indicatif::ProgressBar::hidden() };
        let state = State { done_cells: 0, done_work: 0, unstarted: steps.iter().sum(), running: Vec::new() };
        Watch { started: Instant::now(), total: steps.len(), state: Mutex::new(state), bar, show, every }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Marks cell `id` of `total` steps as running; the counter its run keeps.
    pub fn start(&self, id: &str, total: u64) -> Arc<AtomicU64> {
        let step = Arc::new(AtomicU64::new(UNSET));
        let mut s = self.lock();
        s.unstarted = s.unstarted.saturating_sub(total);
        s.running.push(Live { id: id.into(), step: step.clone(), total, first: None });
        step
    }

    /// Takes cell `id` off the running ones. When it completed, having done
    /// `done_here` learner steps in this invocation (its last step less the
    /// checkpoint's it resumed from, as its summary has them), it counts as
    /// done; else (stopped by a signal or failed, `None`) it does not. The
    /// run's own count, not the counter's first value seen: on a busy
    /// machine a short cell can end before its counter is first read.
    pub fn finish(&self, id: &str, done_here: Option<u64>) {
        let mut s = self.lock();
        if let Some(i) = s.running.iter().position(|l| l.id == id) {
            s.running.remove(i);
            if let Some(n) = done_here {
                s.done_cells += 1;
                s.done_work += n;
            }
        }
    }

    /// Cells done, for a finished cell's line.
    pub fn done(&self) -> usize {
        self.lock().done_cells
    }

    /// The time left at this invocation's rate so far (`-` before any step).
    pub fn eta(&self) -> String {
        let mut s = self.lock();
        let (here, left) = totals(&mut s);
        let secs = self.started.elapsed().as_secs_f64();
        if here == 0 || secs <= 0.0 {
            return "-".into();
        }
        hms(left as f64 * secs / here as f64)
    }

    /// The running cells' ids, each with its step (`; running: a (12000/50000), …`),
    /// or empty when none runs.
    pub fn running(&self) -> String {
        let mut s = self.lock();
        let parts: Vec<String> = s
            .running
            .iter_mut()
            .map(|l| {
                let now = l.step.load(Ordering::Relaxed);
                let _ = l.work();
                if now == UNSET {
                    format!("{} (starting)", l.id)
                } else {
                    format!("{} ({now}/{})", l.id, l.total)
                }
            })
            .collect();
        if parts.is_empty() {
            String::new()
        } else {
            format!("; running: {}", parts.join(", "))
        }
    }

    /// `cells 3/27 | elapsed 0:41:10 | ETA 4:10:00; running: …`.
    pub fn line(&self) -> String {
        let done = self.done();
        let eta = self.eta();
        format!("cells {done}/{} | elapsed {} | ETA {eta}{}", self.total, hms(self.started.elapsed().as_secs_f64()), self.running())
    }

    /// Prints a line above the redrawn one (or plainly where none is drawn).
    pub fn println(&self, line: &str) {
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }

    /// Draws progress every 200 ms until `stop` is set, and then clears it.
    pub fn draw_until(&self, stop: &std::sync::atomic::AtomicBool) {
        if !self.show {
            return;
        }
        let mut last = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(200));
            // reads each counter's first step as soon as it is set
            let _ = totals(&mut self.lock());
            if self.bar.is_hidden() {
                if last.elapsed() >= self.every {
                    eprintln!("{}", self.line());
                    last = Instant::now();
                }
            } else {
                self.bar.set_message(self.line());
                self.bar.tick();
            }
        }
        self.bar.finish_and_clear();
    }
}

/// (steps done here, steps left) over the finished, running and unstarted cells.
fn totals(s: &mut State) -> (u64, u64) {
    let (mut here, mut left) = (s.done_work, s.unstarted);
    for l in &mut s.running {
        let (h, r) = l.work();
        here += h;
        left += r;
    }
    (here, left)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimate_counts_only_the_steps_done_here() {
        let w = Watch::new(&[1000, 1000, 1000], false, Duration::from_secs(10));
        assert_eq!(w.eta(), "-");
        assert_eq!(w.running(), "");
        let a = w.start("a", 1000);
        assert_eq!(w.running(), "; running: a (starting)");
        // resumed at step 400: those 400 steps took no time here
        a.store(400, Ordering::Relaxed);
        assert_eq!(w.eta(), "-");
        a.store(600, Ordering::Relaxed);
        {
            let mut s = w.lock();
            // 200 steps done here; 400 left in a and 2000 in the unstarted cells
            assert_eq!(totals(&mut s), (200, 2400));
        }
        assert_eq!(w.running(), "; running: a (600/1000)");
        // it ran from its checkpoint at 400 to its end here
        w.finish("a", Some(600));
        assert_eq!(w.done(), 1);
        assert_eq!(totals(&mut w.lock()), (600, 2000));
        // a cell stopped by a signal is not done, and its steps leave the estimate
        let b = w.start("b", 1000);
        b.store(0, Ordering::Relaxed);
        let _ = w.running();
        b.store(500, Ordering::Relaxed);
        assert_eq!(totals(&mut w.lock()), (1100, 1500));
        w.finish("b", None);
        assert_eq!(w.done(), 1);
        assert!(w.line().starts_with("cells 1/3 | elapsed 0:00:00 | ETA "), "{}", w.line());
        // a cell that ended before its counter was ever read still counts its steps
        let c = w.start("c", 1000);
        c.store(1000, Ordering::Relaxed);
        w.finish("c", Some(1000));
        assert_eq!(totals(&mut w.lock()), (1600, 0));
    }

    #[test]
    fn the_estimate_scales_the_time_so_far_by_the_steps_left() {
        let mut w = Watch::new(&[100, 100], false, Duration::from_secs(10));
        w.started = Instant::now() - Duration::from_secs(50);
        let a = w.start("a", 100);
        a.store(0, Ordering::Relaxed);
        let _ = w.running();
        a.store(50, Ordering::Relaxed);
        // 50 steps in 50 s, 150 left
        assert_eq!(w.eta(), "0:02:30");
    }
}
