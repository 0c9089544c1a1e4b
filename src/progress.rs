//! Time left on long commands: a bar on a terminal, and where the output
//! is not a terminal (CI, a log file) a plain line every few seconds
//! instead of a redrawn bar, each with the elapsed time and an estimate of
//! what is left at the rate so far. Commands build one when they are not
//! `--quiet`.

use std::time::{Duration, Instant};

/// `h:mm:ss` of a duration in seconds.
pub fn hms(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// Progress through `total` units of work (`what`: "rows", "transitions", …).
pub struct Ticker {
    what: String,
    total: u64,
    done: u64,
    started: Instant,
    last_plain: Instant,
    every: Duration,
    bar: indicatif::ProgressBar,
}

impl Ticker {
    /// A ticker that is drawn when `show` (on a terminal a bar, else a line
    /// every five seconds on stderr).
    pub fn new(what: &str, total: u64, show: bool) -> Ticker {
        let bar = if show { indicatif::ProgressBar::new(total) } else { indicatif::ProgressBar::hidden() };
        bar.set_style(
            indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        let now = Instant::now();
        // A shown ticker whose bar indicatif hides (not a terminal) prints plain lines.
        let every = if show { Duration::from_secs(5) } else { Duration::MAX };
        Ticker { what: what.into(), total, done: 0, started: now, last_plain: now, every, bar }
    }

    /// The estimate of the time left at the rate so far, `h:mm:ss` (`-` before any work).
    pub fn eta(&self) -> String {
        let secs = self.started.elapsed().as_secs_f64();
        if self.done == 0 || secs <= 0.0 {
            return "-".into();
        }
        hms(self.total.saturating_sub(self.done) as f64 * secs / self.done as f64)
    }

    /// The line a non-terminal gets.
    pub fn line(&self) -> String {
        let pct = 100.0 * self.done as f64 / self.total.max(1) as f64;
        format!(
            "{}/{} {} ({pct:.0}%) | elapsed {} | ETA {}",
            self.done,
            self.total,
            self.what,
            hms(self.started.elapsed().as_secs_f64()),
            self.eta()
        )
    }

    /// Adds `n` units done.
    pub fn add(&mut self, n: u64) {
        self.set(self.done + n);
    }

    /// Sets the units done.
    pub fn set(&mut self, done: u64) {
        self.done = done.min(self.total);
        if self.bar.is_hidden() {
            if self.every != Duration::MAX && self.last_plain.elapsed() >= self.every {
                eprintln!("{}", self.line());
                self.last_plain = Instant::now();
            }
        } else {
            self.bar.set_position(self.done);
            self.bar.set_message(format!("{} | ETA {}", self.what, self.eta()));
        }
    }

    /// Clears the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimate_scales_the_time_so_far_by_the_work_left() {
        let mut t = Ticker::new("rows", 100, false);
        assert_eq!(t.eta(), "-");
        t.started = Instant::now() - Duration::from_secs(30);
        t.set(25);
        // 30 s for 25 rows: 90 s for the 75 left
        assert_eq!(t.eta(), "0:01:30");
        assert!(t.line().starts_with("25/100 rows (25%) | elapsed 0:00:30 | ETA 0:01:30"), "{}", t.line());
        t.add(1000);
        assert_eq!(t.line().split(" | ").next().unwrap(), "100/100 rows (100%)");
        assert_eq!(hms(3725.0), "1:02:05");
    }
}
