//! The generator of noise, sampling and MC-dropout mask keys (xoshiro256++).

use rand_xoshiro::rand_core::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// A key derived from `key` and `salt` (SplitMix64's finaliser of their
/// mix): unrelated keys for the parts of one keyed computation.
pub fn split_key(key: u64, salt: u64) -> u64 {
    let mut x = key ^ salt.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// The generator of noise, sampling and the keys of dropout masks:
/// `rand_xoshiro`'s xoshiro256++, seeded by SplitMix64 from a `u64`, with
/// the conversions below (53-bit uniforms, Box–Muller normals, Lemire's
/// bounded integers). The masks themselves are hashed from a key and each
/// element's position ([`super::mask`]).
///
/// The normal is Box–Muller rather than `rand_distr`'s ziggurat, although
/// the ziggurat draws several times as many normals a second
/// (`cargo bench --bench stages -- rng`, measured in results/bench/README.md).
/// Box–Muller is kept because every committed result and every
/// `--deterministic` run's bytes come from this stream, which the ziggurat
/// would change, and because the normals cost little where they are drawn:
/// a TD3+BC update draws 1,536 (its target policy noise, 256 × 6 on
/// Hopper), a small fraction of the update's time.
#[derive(Debug, Clone)]
pub struct MaskRng {
    inner: Xoshiro256PlusPlus,
}

impl MaskRng {
    /// Seeds the generator (SplitMix64 expansion of `seed`).
    pub fn new(seed: u64) -> Self {
        MaskRng { inner: Xoshiro256PlusPlus::seed_from_u64(seed) }
    }

    /// The generator's whole state (for checkpoints): xoshiro's four words,
    /// read through its serde form.
    pub fn state(&self) -> [u64; 4] {
        #[derive(serde::Deserialize)]
        struct Words {
            s: [u64; 4],
        }
        let v = serde_json::to_value(&self.inner).expect("xoshiro's state serialises");
        serde_json::from_value::<Words>(v).expect("xoshiro's serde form is its four words").s
    }

    /// A generator continuing from a saved [`MaskRng::state`].
    pub fn from_state(s: [u64; 4]) -> Self {
        let mut seed = [0u8; 32];
        for (chunk, w) in seed.chunks_exact_mut(8).zip(s) {
            chunk.copy_from_slice(&w.to_le_bytes());
        }
        MaskRng { inner: Xoshiro256PlusPlus::from_seed(seed) }
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.inner.next_u64()
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// Uniform integer in `0..n` (n > 0).
    #[inline]
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }

    /// Advances the generator by `draws` outputs, as if they were drawn.
    pub fn discard(&mut self, draws: u64) {
        for _ in 0..draws {
            self.next_u64();
        }
    }
}
