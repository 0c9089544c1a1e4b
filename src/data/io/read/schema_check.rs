//! The checks made when a file is opened: the column types every layout
//! may use, the `uada.*` metadata, and the schema as a whole (every
//! problem reported together).

use std::collections::BTreeMap;
use std::path::Path;

use arrow::datatypes::{DataType, SchemaRef};

use crate::data::schema::{self, DatasetMeta, SCHEMA_VERSION};
use crate::error::{Error, Result};

/// Which element type a float column holds.
#[derive(Clone, Copy)]
pub(super) enum FloatKind {
    F32,
    F64,
}

pub(super) fn float_kind(dt: &DataType) -> Option<FloatKind> {
    match dt {
        DataType::Float32 => Some(FloatKind::F32),
        DataType::Float64 => Some(FloatKind::F64),
        _ => None,
    }
}

/// Checks a vector column's type; returns its fixed width when the type fixes it.
pub(super) fn check_vector_type(path: &Path, name: &str, dt: &DataType) -> Result<Option<usize>> {
    let bad = || Error::Column {
        path: path.to_path_buf(),
        column: name.to_string(),
        message: format!("expected FixedSizeList<Float32> (or a List of Float32/Float64), found {dt}"),
    };
    match dt {
        DataType::FixedSizeList(f, n) if float_kind(f.data_type()).is_some() => Ok(Some(*n as usize)),
        DataType::List(f) | DataType::LargeList(f) if float_kind(f.data_type()).is_some() => Ok(None),
        _ => Err(bad()),
    }
}

/// The widths the metadata states, `(obs_dim, act_dim)`, where it states them.
pub(super) type MetaDims = (Option<usize>, Option<usize>);

pub(super) fn parse_meta(path: &Path, mut kv: BTreeMap<String, String>) -> Result<(DatasetMeta, MetaDims)> {
    let bad = |key: &str, v: &str, expected: &str| Error::Dataset {
        path: path.to_path_buf(),
        message: format!("metadata key `{key}` = {v:?}: expected {expected}"),
    };
    if let Some(v) = kv.remove("uada.schema_version") {
        let ver: u32 = v.parse().map_err(|_| bad("uada.schema_version", &v, "an integer"))?;
        if ver > SCHEMA_VERSION {
            return Err(Error::Dataset {
                path: path.to_path_buf(),
                message: format!("schema version {ver} is newer than this build supports (version {SCHEMA_VERSION})"),
            });
        }
    }
    let mut dim = |key: &str| -> Result<Option<usize>> {
        match kv.remove(key) {
            None => Ok(None),
            Some(v) => v.parse::<usize>().map(Some).map_err(|_| bad(key, &v, "a non-negative integer")),
        }
    };
    let obs_dim = dim("uada.obs_dim")?;
    let act_dim = dim("uada.act_dim")?;
    let mut score = |key: &str| -> Result<Option<f64>> {
        match kv.remove(key) {
            None => Ok(None),
            Some(v) => match v.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(bad(key, &v, "a finite number")),
            },
        }
    };
    let ref_min_score = score("uada.ref_min_score")?;
    let ref_max_score = score("uada.ref_max_score")?;
    let meta = DatasetMeta {
        env: kv.remove("uada.env").unwrap_or_default(),
        dataset: kv.remove("uada.dataset").unwrap_or_default(),
        behavior: kv.remove("uada.behavior").unwrap_or_default(),
        ref_min_score,
        ref_max_score,
        extra: kv,
    };
    Ok((meta, (obs_dim, act_dim)))
}

/// Checks that every core column exists with an accepted type; returns the widths known so far.
pub(super) fn check_schema(path: &Path, schema: &SchemaRef, meta_dims: (Option<usize>, Option<usize>)) -> Result<(usize, usize)> {
    let mut problems = Vec::new();
    let field = |name: &str| schema.field_with_name(name).ok();
    let mut widths = [None, None, None];
    for (i, name) in [schema::OBS, schema::NEXT_OBS, schema::ACTION].iter().enumerate() {
        match field(name) {
            None => problems.push(format!("column `{name}`: missing; expected FixedSizeList<Float32>")),
            Some(f) => match check_vector_type(path, name, f.data_type()) {
                Ok(w) => widths[i] = w,
                Err(e) => problems.push(strip_path(path, e)),
            },
        }
    }
    for name in [schema::REWARD] {
        match field(name) {
            None => problems.push(format!("column `{name}`: missing; expected Float32")),
            Some(f) if float_kind(f.data_type()).is_none() => {
                problems.push(format!("column `{name}`: expected Float32, found {}", f.data_type()))
            }
            _ => {}
        }
    }
    for name in [schema::TERMINAL, schema::TIMEOUT] {
        match field(name) {
            None => problems.push(format!("column `{name}`: missing; expected Boolean")),
            Some(f) if f.data_type() != &DataType::Boolean => {
                problems.push(format!("column `{name}`: expected Boolean, found {}", f.data_type()))
            }
            _ => {}
        }
    }
    for name in [schema::EPISODE, schema::STEP] {
        match field(name) {
            None => problems.push(format!("column `{name}`: missing; expected an unsigned integer")),
            Some(f) if !f.data_type().is_integer() => {
                problems.push(format!("column `{name}`: expected an unsigned integer (UInt64/UInt32), found {}", f.data_type()))
            }
            _ => {}
        }
    }
    if let (Some(o), Some(n)) = (widths[0], widths[1]) {
        if o != n {
            problems.push(format!("column `next_obs`: width {n} differs from `obs` width {o}; expected equal widths"));
        }
    }
    let obs_dim = widths[0].or(meta_dims.0).unwrap_or(0);
    let act_dim = widths[2].or(meta_dims.1).unwrap_or(0);
    if let (Some(m), Some(w)) = (meta_dims.0, widths[0]) {
        if m != w {
            problems.push(format!("metadata `uada.obs_dim` = {m} but column `obs` has width {w}"));
        }
    }
    if let (Some(m), Some(w)) = (meta_dims.1, widths[2]) {
        if m != w {
            problems.push(format!("metadata `uada.act_dim` = {m} but column `action` has width {w}"));
        }
    }
    if problems.is_empty() {
        Ok((obs_dim, act_dim))
    } else {
        Err(Error::Dataset { path: path.to_path_buf(), message: problems.join("; ") })
    }
}

pub(super) fn strip_path(path: &Path, e: Error) -> String {
    let s = e.to_string();
    let prefix = format!("{}: ", path.display());
    s.strip_prefix(&prefix).map(str::to_string).unwrap_or(s)
}
