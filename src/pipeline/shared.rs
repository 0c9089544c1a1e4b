//! What the stages share besides channels: the replay store (written by
//! the store stage, read by the sampler and the augmenter), the latest
//! critic snapshot (published by the learner, read by the augmenter) and
//! the sampler's generator (read by the learner when it checkpoints).

use std::sync::{Arc, Mutex, MutexGuard, RwLock, RwLockReadGuard, RwLockWriteGuard};

use crate::learner::CriticSnapshot;
use crate::nn::MaskRng;
use crate::replay::ReplayStore;

/// The replay store, built by the store stage once the originals are in.
#[derive(Clone, Default)]
pub struct SharedStore(Arc<RwLock<Option<ReplayStore>>>);

impl SharedStore {
    /// Read access (the store exists once the normaliser has been sent).
    pub fn read(&self) -> RwLockReadGuard<'_, Option<ReplayStore>> {
        self.0.read().unwrap_or_else(|p| p.into_inner())
    }

    /// Write access, for the store stage.
    pub fn write(&self) -> RwLockWriteGuard<'_, Option<ReplayStore>> {
        self.0.write().unwrap_or_else(|p| p.into_inner())
    }
}

/// The latest critic snapshot the learner published.
#[derive(Clone, Default)]
pub struct SnapshotSlot(Arc<Mutex<Option<Arc<CriticSnapshot>>>>);

impl SnapshotSlot {
    /// The slot, locked.
    pub fn lock(&self) -> MutexGuard<'_, Option<Arc<CriticSnapshot>>> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The sampler's generator (its state goes into checkpoints).
#[derive(Clone)]
pub struct SharedRng(Arc<Mutex<MaskRng>>);

impl SharedRng {
    pub fn new(rng: MaskRng) -> Self {
        SharedRng(Arc::new(Mutex::new(rng)))
    }

    /// The generator, locked.
    pub fn lock(&self) -> MutexGuard<'_, MaskRng> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}
