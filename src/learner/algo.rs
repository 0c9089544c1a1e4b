//! Which learner a `[learner]` table asks for ([`Algo`]), by the name
//! pipeline files spell.

use serde::Deserialize;

/// Learner algorithm. A new learner adds its variant here and its arm in
/// [`super::kind`] (the compiler insists on the second), plus its file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    Td3bc,
    Cql,
    Bcq,
    Bear,
}

impl Algo {
    /// Every learner, in the order `--help` and errors list them.
    pub const ALL: &'static [Algo] = &[Algo::Td3bc, Algo::Cql, Algo::Bcq, Algo::Bear];

    /// The name pipeline files use (serde's lowercase spelling of the variant).
    pub fn name(self) -> &'static str {
        match self {
            Algo::Td3bc => "td3bc",
            Algo::Cql => "cql",
            Algo::Bcq => "bcq",
            Algo::Bear => "bear",
        }
    }

    /// Every learner name pipeline files accept.
    pub fn names() -> Vec<&'static str> {
        Algo::ALL.iter().map(|a| a.name()).collect()
    }

    /// The learner with `algo` name `name`.
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::ALL.iter().copied().find(|a| a.name() == name)
    }
}
