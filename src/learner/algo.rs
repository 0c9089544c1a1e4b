//! The registry of learners ([`with_learners`]) and [`Algo`], the learner a
//! `[learner]` table asks for by the name pipeline files spell.

/// The registered learners, one line each: `module => Variant`. The
/// module is the learner's file `src/learner/<module>.rs`, whose `KIND`
/// (a [`super::core::Define`]) says everything else about it; pipeline
/// files spell the learner as the module's name. This list is the only
/// one: [`Algo`] here, and the learner modules and `kind` in the folder's
/// `mod.rs`, are generated from it by `$then!`.
macro_rules! with_learners {
    ($then:ident) => {
        $then! {
            td3bc => Td3bc,
            cql => Cql,
            bcq => Bcq,
            bear => Bear,
            iql => Iql,
            rebrac => Rebrac,
            awac => Awac,
        }
    };
}
pub(crate) use with_learners;

macro_rules! define_algo {
    ($($module:ident => $variant:ident),+ $(,)?) => {
        /// Learner algorithm, one variant per registered learner.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Algo {
            $($variant,)+
        }

        impl Algo {
            /// Every learner, in registration order (the order `--help`
            /// and errors list them).
            pub const ALL: &'static [Algo] = &[$(Algo::$variant),+];

            /// The name pipeline files use: the learner's module name.
            pub fn name(self) -> &'static str {
                match self {
                    $(Algo::$variant => stringify!($module),)+
                }
            }
        }
    };
}
with_learners!(define_algo);

impl Algo {
    /// Every learner name pipeline files accept.
    pub fn names() -> Vec<&'static str> {
        Algo::ALL.iter().map(|a| a.name()).collect()
    }

    /// The learner with `algo` name `name`.
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::ALL.iter().copied().find(|a| a.name() == name)
    }
}

impl serde::Serialize for Algo {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Algo {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Algo, D::Error> {
        let name = String::deserialize(d)?;
        Algo::from_name(&name).ok_or_else(|| {
            let all: Vec<String> = Algo::names().iter().map(|n| format!("`{n}`")).collect();
            serde::de::Error::custom(format!("unknown learner `{name}`, expected one of {}", all.join(", ")))
        })
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
