//! The replay store: immutable originals plus a bounded, growing region of
//! augmented records.
//!
//! Storage is columnar (one flat `Vec` per column, preallocated for the
//! augmented capacity), so inserting or sampling never allocates per
//! transition. Row ids: originals are `0..N` in file order; augmented records
//! get `N, N+1, …` in arrival order and keep their id until evicted. When the
//! augmented region is full the oldest record is overwritten first.
//!
//! A learner whose loss needs the dataset's next action `a'` (ReBRAC's
//! critic penalty) has the store track it ([`ReplayStore::track_next_actions`]):
//! the next action of a record is the action of the original with the same
//! episode and the next step. Augmented records keep their source's
//! episode and step (only the state moves), so theirs is their source's.
//! Where no such original exists (an episode's last step, whose TD target
//! a terminal masks or a time limit cuts), it is the record's own action.

use std::collections::HashMap;

use crate::data::schema::Transitions;
use crate::nn::MaskRng;

/// Originals plus a ring of augmented records.
#[derive(Debug, Clone)]
pub struct ReplayStore {
    originals: Transitions,
    aug: Transitions,
    aug_ids: Vec<u64>,
    capacity: usize,
    /// Slot of the oldest augmented record.
    head: usize,
    len: usize,
    next_id: u64,
    inserted: u64,
    evicted: u64,
    next: Option<NextActions>,
}

/// Where each record's next action is (see the module doc).
#[derive(Debug, Clone)]
struct NextActions {
    /// Original row of each `(episode, step)`.
    index: HashMap<(u64, u32), u32>,
    /// Per original, the row of its next step ([`NONE`] where there is none).
    originals: Vec<u32>,
    /// The same per augmented slot.
    aug: Vec<u32>,
}

/// No next step in the originals.
const NONE: u32 = u32::MAX;

impl NextActions {
    fn next_of(&self, episode: u64, step: u32) -> u32 {
        step.checked_add(1).and_then(|s| self.index.get(&(episode, s))).copied().unwrap_or(NONE)
    }
}

impl ReplayStore {
    /// A store over `originals` with room for `augmented_capacity` augmented records.
    pub fn new(originals: Transitions, augmented_capacity: usize) -> Self {
        let (od, ad) = (originals.obs_dim, originals.act_dim);
        let c = augmented_capacity;
        let aug = Transitions::zeroed(od, ad, c);
        let next_id = originals.len() as u64;
        ReplayStore { originals, aug, aug_ids: vec![0; c], capacity: c, head: 0, len: 0, next_id, inserted: 0, evicted: 0, next: None }
    }

    /// Tracks every record's next action from now on, for
    /// [`ReplayStore::next_actions_into`] (call before inserting anything).
    pub fn track_next_actions(&mut self) {
        let o = &self.originals;
        let index: HashMap<(u64, u32), u32> = (0..o.len()).map(|i| ((o.episode[i], o.step[i]), i as u32)).collect();
        let mut next = NextActions { index, originals: Vec::new(), aug: vec![NONE; self.capacity] };
        next.originals = (0..o.len()).map(|i| next.next_of(o.episode[i], o.step[i])).collect();
        self.next = Some(next);
    }

    /// The next action of each record in `ids` (ids held now, as a sample
    /// returns them) into `out`, `ids.len() × act_dim`. Panics unless
    /// [`ReplayStore::track_next_actions`] was called.
    pub fn next_actions_into(&self, ids: &[u64], out: &mut Vec<f32>) {
        let next = self.next.as_ref().expect("track_next_actions before asking for next actions");
        let n_orig = self.originals.len() as u64;
        out.clear();
        for &id in ids {
            let (row, own) = if id < n_orig {
                (next.originals[id as usize], self.originals.action_row(id as usize))
            } else {
                let slot = ((id - n_orig) % self.capacity as u64) as usize;
                (next.aug[slot], self.aug.action_row(slot))
            };
            out.extend_from_slice(if row == NONE { own } else { self.originals.action_row(row as usize) });
        }
    }

    /// Records where slot `slot` now holds row `i` of `t`'s next step.
    fn note_next(&mut self, slot: usize, t: &Transitions, i: usize) {
        if let Some(next) = &mut self.next {
            next.aug[slot] = next.next_of(t.episode[i], t.step[i]);
        }
    }

    /// Bytes of the stored columns for the originals and the whole augmented
    /// capacity: obs, action, reward, next_obs, the two flags, episode, step
    /// and the provenance columns (origin, parent, uncertainty, ε,
    /// generation, critic version), at their in-memory widths.
    pub fn column_bytes(&self) -> usize {
        let (od, ad) = self.dims();
        let per_row = 4 * (2 * od + ad + 1) + 2 + 8 + 4 + (1 + 8 + 4 + 4 + 4 + 8);
        per_row * (self.originals.len() + self.capacity)
    }

    /// Number of originals.
    pub fn originals_len(&self) -> usize {
        self.originals.len()
    }
    /// The originals.
    pub fn originals(&self) -> &Transitions {
        &self.originals
    }
    /// Number of augmented records held now.
    pub fn augmented_len(&self) -> usize {
        self.len
    }
    /// Maximum augmented records.
    pub fn augmented_capacity(&self) -> usize {
        self.capacity
    }
    /// Total records held.
    pub fn len(&self) -> usize {
        self.originals.len() + self.len
    }
    /// True when the store holds nothing.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Augmented records inserted since creation.
    pub fn inserted(&self) -> u64 {
        self.inserted
    }
    /// Augmented records evicted since creation.
    pub fn evicted(&self) -> u64 {
        self.evicted
    }
    /// Observation and action widths.
    pub fn dims(&self) -> (usize, usize) {
        (self.originals.obs_dim, self.originals.act_dim)
    }

    /// Inserts augmented records (oldest evicted first when full); returns their row ids.
    pub fn insert_augmented(&mut self, t: &Transitions) -> Vec<u64> {
        let mut ids = Vec::with_capacity(t.len());
        if self.capacity == 0 {
            self.evicted += t.len() as u64;
            return ids;
        }
        for i in 0..t.len() {
            let slot = if self.len < self.capacity {
                let s = (self.head + self.len) % self.capacity;
                self.len += 1;
                s
            } else {
                let s = self.head;
                self.head = (self.head + 1) % self.capacity;
                self.evicted += 1;
                s
            };
            write_row(&mut self.aug, slot, t, i);
            self.note_next(slot, t, i);
            let id = self.next_id;
            self.next_id += 1;
            self.aug_ids[slot] = id;
            ids.push(id);
        }
        self.inserted += t.len() as u64;
        ids
    }

    /// Puts back an augmented region saved by a checkpoint: `records` are the
    /// records held then, oldest first, and `inserted`/`evicted` the counters
    /// then. Record `q` (0-based, in insertion order) always lives in slot
    /// `q % capacity` with id `originals + q`, so slots, ids and therefore
    /// every later sample come out exactly as in the run that saved them.
    pub fn restore_augmented(&mut self, records: &Transitions, inserted: u64, evicted: u64) -> Result<(), String> {
        let (od, ad) = self.dims();
        if !records.is_empty() && (records.obs_dim != od || records.act_dim != ad) {
            return Err(format!("saved records have obs/act widths {}/{}; the store holds {od}/{ad}", records.obs_dim, records.act_dim));
        }
        let held = (inserted.min(self.capacity as u64)) as usize;
        if records.len() != held {
            return Err(format!(
                "{} saved records, but {inserted} inserted into a region of capacity {} leaves {held}",
                records.len(),
                self.capacity
            ));
        }
        let n_orig = self.originals.len() as u64;
        let first = inserted - held as u64;
        for k in 0..held {
            let q = first + k as u64;
            let slot = (q % self.capacity as u64) as usize;
            write_row(&mut self.aug, slot, records, k);
            self.note_next(slot, records, k);
            self.aug_ids[slot] = n_orig + q;
        }
        self.len = held;
        self.head = if held == self.capacity && self.capacity > 0 { (inserted % self.capacity as u64) as usize } else { 0 };
        self.inserted = inserted;
        self.evicted = evicted;
        self.next_id = n_orig + if self.capacity > 0 { inserted } else { 0 };
        Ok(())
    }

    /// The augmented records currently held, oldest first, with their ids.
    pub fn augmented(&self) -> (Transitions, Vec<u64>) {
        let (od, ad) = self.dims();
        let mut out = Transitions::with_capacity(od, ad, self.len);
        let mut ids = Vec::with_capacity(self.len);
        for k in 0..self.len {
            let slot = (self.head + k) % self.capacity;
            out.push_from(&self.aug, slot);
            ids.push(self.aug_ids[slot]);
        }
        (out, ids)
    }

    /// Samples `n` rows with replacement into `out` (cleared first), their ids into `ids`.
    ///
    /// Uniform over all records unless `augmented_fraction` is set: then each
    /// row comes from the augmented region with that probability (from the
    /// originals while the region is empty).
    pub fn sample_into(&self, n: usize, rng: &mut MaskRng, augmented_fraction: Option<f64>, out: &mut Transitions, ids: &mut Vec<u64>) {
        let (od, ad) = self.dims();
        out.clear(od, ad);
        ids.clear();
        let n_orig = self.originals.len() as u64;
        for _ in 0..n {
            let from_aug = match augmented_fraction {
                Some(f) => self.len > 0 && rng.uniform() < f,
                None => rng.below(n_orig + self.len as u64) >= n_orig,
            };
            if from_aug {
                let k = rng.below(self.len as u64) as usize;
                let slot = (self.head + k) % self.capacity;
                out.push_from(&self.aug, slot);
                ids.push(self.aug_ids[slot]);
            } else {
                let i = rng.below(n_orig) as usize;
                out.push_from(&self.originals, i);
                ids.push(i as u64);
            }
        }
    }

    /// Convenience form of [`ReplayStore::sample_into`].
    pub fn sample(&self, n: usize, rng: &mut MaskRng, augmented_fraction: Option<f64>) -> (Transitions, Vec<u64>) {
        let (od, ad) = self.dims();
        let mut out = Transitions::with_capacity(od, ad, n);
        let mut ids = Vec::with_capacity(n);
        self.sample_into(n, rng, augmented_fraction, &mut out, &mut ids);
        (out, ids)
    }
}

fn write_row(dst: &mut Transitions, slot: usize, src: &Transitions, i: usize) {
    let (od, ad) = (dst.obs_dim, dst.act_dim);
    dst.obs[slot * od..(slot + 1) * od].copy_from_slice(src.obs_row(i));
    dst.action[slot * ad..(slot + 1) * ad].copy_from_slice(src.action_row(i));
    dst.next_obs[slot * od..(slot + 1) * od].copy_from_slice(src.next_obs_row(i));
    dst.reward[slot] = src.reward[i];
    dst.terminal[slot] = src.terminal[i];
    dst.timeout[slot] = src.timeout[i];
    dst.episode[slot] = src.episode[i];
    dst.step[slot] = src.step[i];
    dst.origin[slot] = src.origin[i];
    dst.parent[slot] = src.parent[i];
    dst.uncertainty[slot] = src.uncertainty[i];
    dst.epsilon[slot] = src.epsilon[i];
    dst.generation[slot] = src.generation[i];
    dst.critic_version[slot] = src.critic_version[i];
}
