//! A learner's own `[learner]` keys: a typed struct per learner
//! ([`OwnKeys`]), parsed from the keys of the table that are not shared
//! ([`super::config::Config::own`]), with the key names read off the
//! struct itself ([`key_names`]) so that no list of names is written by
//! hand.

use serde::de::{self, DeserializeOwned, Visitor};
use serde::Serialize;

/// The keys a learner alone reads, with their defaults (`Default`) and
/// checks. Derive `Deserialize` with `#[serde(default, deny_unknown_fields)]`
/// and `Serialize`; the field names are the keys pipeline files spell.
pub trait OwnKeys: DeserializeOwned + Serialize + Default + Clone + Send + Sync + 'static {
    /// Adds one problem per out-of-range value, each naming its `learner.` key.
    fn problems(&self, p: &mut Vec<String>);
}

/// For a learner without keys of its own.
#[derive(Debug, Clone, Default, serde::Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct NoKeys {}

impl OwnKeys for NoKeys {
    fn problems(&self, _: &mut Vec<String>) {}
}

/// The field names of a struct that derives `Deserialize`, as serde's
/// derive hands them to the deserializer (renames applied). Empty for a
/// type that is not a plain struct.
pub fn key_names<T: DeserializeOwned>() -> &'static [&'static str] {
    let mut names: &'static [&'static str] = &[];
    let _ = T::deserialize(FieldNames(&mut names));
    names
}

/// A deserializer that records the field list serde's derive passes to
/// `deserialize_struct` and then stops.
struct FieldNames<'a>(&'a mut &'static [&'static str]);

#[derive(Debug)]
struct Stop;

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("field names read")
    }
}

impl std::error::Error for Stop {}

impl de::Error for Stop {
    fn custom<T: std::fmt::Display>(_: T) -> Self {
        Stop
    }
}

impl<'de> de::Deserializer<'de> for FieldNames<'_> {
    type Error = Stop;

    fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Stop> {
        Err(Stop)
    }

    fn deserialize_struct<V: Visitor<'de>>(self, _: &'static str, fields: &'static [&'static str], _: V) -> Result<V::Value, Stop> {
        *self.0 = fields;
        Err(Stop)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
        bytes byte_buf option unit unit_struct newtype_struct seq tuple
        tuple_struct map enum identifier ignored_any
    }
}

/// Parses `T` from the table's own keys; an error names the key when the
/// value has the wrong type.
pub fn parse<T: OwnKeys>(own: &toml::Table) -> Result<T, String> {
    own.clone().try_into::<T>().map_err(|e| e.to_string().trim_end().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Default, serde::Deserialize, Serialize)]
    #[serde(default, deny_unknown_fields)]
    struct Two {
        first: f64,
        #[serde(rename = "second_key")]
        second: Option<u32>,
    }

    impl OwnKeys for Two {
        fn problems(&self, _: &mut Vec<String>) {}
    }

    #[test]
    fn names_are_read_off_the_struct_renames_included() {
        assert_eq!(key_names::<Two>(), &["first", "second_key"]);
        assert!(key_names::<NoKeys>().is_empty());
        assert!(key_names::<f64>().is_empty());
    }

    #[test]
    fn parse_fills_defaults_and_names_a_bad_type() {
        let t: toml::Table = toml::from_str("first = 2.5").unwrap();
        let k: Two = parse(&t).unwrap();
        assert_eq!((k.first, k.second), (2.5, None));
        let bad: toml::Table = toml::from_str("second_key = \"x\"").unwrap();
        let err = parse::<Two>(&bad).unwrap_err();
        assert!(err.contains("second_key"), "{err}");
    }
}
