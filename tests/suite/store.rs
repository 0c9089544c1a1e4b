//! The replay store: capacity, eviction order, sampling.

use uada::data::schema::DatasetRow;
use uada::data::schema::{Origin, Transitions};
use uada::nn::MaskRng;
use uada::replay::{Normalizer, ReplayStore};

use crate::support::small_dataset;

fn augmented_copy(t: &Transitions, tag: f32) -> Transitions {
    let mut a = t.clone();
    for r in a.reward.iter_mut() {
        *r = tag;
    }
    a.origin = vec![Origin::Uada; a.len()];
    a.generation = vec![1; a.len()];
    a
}

#[test]
fn never_exceeds_capacity_and_evicts_oldest_first() {
    let (t, _) = small_dataset(200);
    let mut s = ReplayStore::new(t.clone(), 50);
    let mut all_ids = Vec::new();
    for k in 0..7 {
        let block = augmented_copy(&t.clone(), k as f32);
        let mut b = Transitions::new(3, 1);
        for i in 0..20 {
            b.push_from(&block, i);
        }
        all_ids.extend(s.insert_augmented(&b));
        assert!(s.augmented_len() <= 50, "held {}", s.augmented_len());
    }
    assert_eq!(s.augmented_len(), 50);
    assert_eq!(s.inserted(), 140);
    assert_eq!(s.evicted(), 90);
    assert_eq!(s.len(), 250);
    let (held, ids) = s.augmented();
    // the newest 50 survive, in order
    assert_eq!(ids, all_ids[90..].to_vec());
    assert_eq!(ids[0], 200 + 90, "ids continue after the originals");
    assert!(held.reward[..10].iter().all(|&r| r == 4.0));
    assert!(held.reward[40..].iter().all(|&r| r == 6.0));
}

#[test]
fn uniform_sampling_covers_both_regions_in_proportion() {
    let (t, _) = small_dataset(300);
    let mut s = ReplayStore::new(t.clone(), 300);
    s.insert_augmented(&augmented_copy(&t, 1.0));
    let mut rng = MaskRng::new(3);
    let (b, ids) = s.sample(20_000, &mut rng, None);
    let aug = ids.iter().filter(|&&i| i >= 300).count() as f64 / 20_000.0;
    assert!((aug - 0.5).abs() < 0.02, "augmented share {aug}");
    assert_eq!(b.generation.iter().filter(|&&g| g == 1).count(), ids.iter().filter(|&&i| i >= 300).count());
    let (_, ids) = s.sample(20_000, &mut rng, Some(0.1));
    let aug = ids.iter().filter(|&&i| i >= 300).count() as f64 / 20_000.0;
    assert!((aug - 0.1).abs() < 0.015, "augmented share with fraction 0.1: {aug}");
}

#[test]
fn sampling_with_an_empty_augmented_region_uses_originals() {
    let (t, _) = small_dataset(100);
    let s = ReplayStore::new(t, 10);
    let mut rng = MaskRng::new(1);
    let (_, ids) = s.sample(500, &mut rng, Some(0.9));
    assert!(ids.iter().all(|&i| i < 100));
}

#[test]
fn normalizer_fits_mean_and_floored_std() {
    let mut t = Transitions::new(2, 1);
    for i in 0..4 {
        t.push_dataset_row(DatasetRow {
            obs: &[i as f32, 5.0],
            action: &[0.0],
            reward: 0.0,
            next_obs: &[0.0, 0.0],
            terminal: false,
            timeout: false,
            episode: 0,
            step: i,
        });
    }
    let n = Normalizer::fit(&t);
    assert!((n.mean[0] - 1.5).abs() < 1e-6 && (n.mean[1] - 5.0).abs() < 1e-6);
    assert!((n.std[0] - 1.25f32.sqrt()).abs() < 1e-6);
    assert_eq!(n.std[1], 1e-3, "constant dimension gets the floor");
    let mut x = vec![3.0, 5.0];
    n.normalize(&mut x);
    n.denormalize(&mut x);
    assert!((x[0] - 3.0).abs() < 1e-5 && (x[1] - 5.0).abs() < 1e-5);
}

#[test]
fn a_restored_augmented_region_samples_exactly_as_the_original() {
    let (t, _) = small_dataset(300);
    for (cap, blocks) in [(50usize, 7usize), (50, 2), (64, 0)] {
        let mut s = ReplayStore::new(t.clone(), cap);
        for k in 0..blocks {
            let block = augmented_copy(&t, k as f32 + 0.5 * (k % 3) as f32);
            let mut b = Transitions::new(3, 1);
            for i in 0..(17 + k) {
                b.push_from(&block, (i * 7 + k) % 300);
            }
            s.insert_augmented(&b);
        }
        let (held, _) = s.augmented();
        let mut r = ReplayStore::new(t.clone(), cap);
        r.restore_augmented(&held, s.inserted(), s.evicted()).unwrap();
        assert_eq!((r.inserted(), r.evicted(), r.augmented_len()), (s.inserted(), s.evicted(), s.augmented_len()));
        assert_eq!(r.augmented().1, s.augmented().1, "ids come back");
        let (mut g1, mut g2) = (MaskRng::new(9), MaskRng::new(9));
        let (a, ia) = s.sample(500, &mut g1, Some(0.5));
        let (b, ib) = r.sample(500, &mut g2, Some(0.5));
        assert_eq!(ia, ib, "capacity {cap}, {blocks} blocks");
        assert_eq!(a.reward, b.reward);
        // and later inserts evict the same records
        let extra = augmented_copy(&t, 99.0);
        assert_eq!(s.clone().insert_augmented(&extra), r.clone().insert_augmented(&extra));
    }
    let mut r = ReplayStore::new(t.clone(), 10);
    let err = r.restore_augmented(&t, 12, 2).unwrap_err();
    assert!(err.contains("leaves 10"), "{err}");
}
