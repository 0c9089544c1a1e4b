//! How the stages hand work to each other: the one setting that decides
//! whether batches are prefetched or drawn on request, whether ticks can be
//! dropped, whether the store acknowledges each augmentation and whether a
//! batch keeps its source rows.

/// The run's hand-off mode, from the `[augment]` schedule and
/// `--deterministic`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The asynchronous schedule, free-running: the sampler prefetches
    /// batches, a tick that finds the augmenter busy is dropped and
    /// counted, and every pool has its configured threads.
    Free,
    /// The asynchronous schedule in lock step (`--deterministic`): the
    /// learner asks for each batch, waits until each tick's records are in
    /// the store, and every pool has one thread, so a run is a function of
    /// the pipeline and the seed alone.
    LockStep,
    /// The every-batch schedule (the paper's): the learner asks for each
    /// batch, the batch keeps its source rows, and after each update those
    /// rows are augmented with a fresh snapshot and in the store before the
    /// next batch is drawn. `deterministic` also gives every pool one thread.
    EveryBatch { deterministic: bool },
}

impl Mode {
    /// The mode of a run: `every_batch` is the every-batch schedule with an
    /// augmenter that does something.
    pub fn new(every_batch: bool, deterministic: bool) -> Mode {
        match (every_batch, deterministic) {
            (true, d) => Mode::EveryBatch { deterministic: d },
            (false, true) => Mode::LockStep,
            (false, false) => Mode::Free,
        }
    }

    /// The sampler draws a batch only when the learner asks for one.
    pub fn on_request(self) -> bool {
        self != Mode::Free
    }

    /// The store acknowledges each augmenter message once it is inserted.
    pub fn acknowledge(self) -> bool {
        self != Mode::Free
    }

    /// The every-batch schedule: each batch keeps its source rows and is
    /// augmented after its update.
    pub fn every_batch(self) -> bool {
        matches!(self, Mode::EveryBatch { .. })
    }

    /// Every pool runs one thread (`--deterministic`).
    pub fn deterministic(self) -> bool {
        matches!(self, Mode::LockStep | Mode::EveryBatch { deterministic: true })
    }

    /// The learner's and the augmenter's pool sizes from the options':
    /// one each in deterministic mode; under the every-batch schedule the
    /// two take turns (the learner idles while its batch is augmented, the
    /// augmenter while the learner updates), so each takes the other's
    /// threads too; a run with nothing to augment (`method = "none"`) gives
    /// the augmenter's idle threads to the learner, so a baseline uses the
    /// cores an augmenting run would. Threads taken over that way never
    /// make a pool larger than the `cpus` the process may run on (a pool
    /// of two threads on one CPU spends its time switching between them);
    /// a count given in the options is kept as given. Neither pool gets
    /// more than `cap` (a grid cell's share of the cores). An update's
    /// numbers do not depend on its thread count.
    pub fn threads(self, learner: usize, augmenter: usize, augments: bool, cap: Option<usize>, cpus: usize) -> (usize, usize) {
        let (l, a) = (learner.max(1), augmenter.max(1));
        let taken = |own: usize, other: usize| (own + other).min(cpus.max(own));
        let (l, a) = if self.deterministic() {
            (1, 1)
        } else if self.every_batch() {
            (taken(l, a), taken(a, l))
        } else if !augments {
            (taken(l, a), a)
        } else {
            (l, a)
        };
        let cap = cap.unwrap_or(usize::MAX).max(1);
        (l.min(cap), a.min(cap))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taken_threads_stop_at_the_cpus_and_given_counts_stay() {
        let eb = Mode::new(true, false);
        // two cores: each pool of the every-batch schedule gets both
        assert_eq!(eb.threads(1, 1, true, None, 2), (2, 2));
        // one CPU: no pool takes a thread it has no core for
        assert_eq!(eb.threads(1, 1, true, None, 1), (1, 1));
        // eight cores, the defaults (one learner thread, the rest augmenting)
        assert_eq!(eb.threads(1, 7, true, None, 8), (8, 8));
        // counts given past the CPUs are kept, and only the cap lowers them
        assert_eq!(eb.threads(4, 1, true, None, 2), (4, 2));
        assert_eq!(eb.threads(4, 1, true, Some(3), 2), (3, 2));
        let free = Mode::new(false, false);
        assert_eq!(free.threads(1, 1, false, None, 1), (1, 1));
        assert_eq!(free.threads(1, 3, false, None, 4), (4, 3));
        assert_eq!(free.threads(1, 3, true, None, 4), (1, 3));
        assert_eq!(Mode::new(true, true).threads(4, 4, true, None, 8), (1, 1));
    }
}
