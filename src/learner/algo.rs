//! Which learner a `[learner]` table asks for ([`Algo`]), by the name
//! pipeline files spell.

use serde::Deserialize;

/// Learner algorithm. A new learner adds its variant here (with its name
/// in `NAMED`) and its arm in [`super::kind`], which the compiler asks
/// for, plus its file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    Td3bc,
    Cql,
    Bcq,
    Bear,
    Iql,
    Rebrac,
}

impl Algo {
    /// Every learner with the name pipeline files spell it by (serde's
    /// lowercase spelling of the variant, which a test checks), in the
    /// order `--help` and errors list them.
    const NAMED: [(Algo, &'static str); 6] = [
        (Algo::Td3bc, "td3bc"),
        (Algo::Cql, "cql"),
        (Algo::Bcq, "bcq"),
        (Algo::Bear, "bear"),
        (Algo::Iql, "iql"),
        (Algo::Rebrac, "rebrac"),
    ];

    /// Every learner.
    pub const ALL: [Algo; 6] = [Algo::NAMED[0].0, Algo::NAMED[1].0, Algo::NAMED[2].0, Algo::NAMED[3].0, Algo::NAMED[4].0, Algo::NAMED[5].0];

    /// The name pipeline files use.
    pub fn name(self) -> &'static str {
        Algo::NAMED.iter().find(|(a, _)| *a == self).map_or("", |(_, n)| n)
    }

    /// Every learner name pipeline files accept.
    pub fn names() -> Vec<&'static str> {
        Algo::NAMED.iter().map(|(_, n)| *n).collect()
    }

    /// The learner with `algo` name `name`.
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::NAMED.iter().find(|(_, n)| *n == name).map(|(a, _)| *a)
    }
}
