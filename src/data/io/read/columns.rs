//! Decoding a record batch's columns into [`Transitions`], with the
//! absolute row number in every error.

use std::path::Path;

use arrow::array::AsArray;
use arrow::array::{Array, ArrayRef, RecordBatch};
use arrow::datatypes::{
    DataType, Float32Type, Float64Type, Int16Type, Int32Type, Int64Type, Int8Type, UInt16Type, UInt32Type, UInt64Type, UInt8Type,
};

use crate::data::schema::{self, Origin, Transitions};
use crate::error::{Error, Result};

/// The transitions of one Arrow record batch in the transition schema
/// (with the provenance columns when it has an `origin` column); `source`
/// names the data in errors and `row0` is its first row's number. Widths of
/// 0 are found from the batch. Used by the Parquet reader and by the Python
/// package for batches that come from pyarrow.
pub fn decode_batch(source: &Path, batch: &RecordBatch, row0: u64, obs_dim: usize, act_dim: usize) -> Result<Transitions> {
    let n = batch.num_rows();
    let path = source.to_path_buf();
    let has_provenance = batch.schema().field_with_name(schema::ORIGIN).is_ok();
    let col = |name: &str| -> Result<&ArrayRef> {
        batch.column_by_name(name).ok_or_else(|| Error::Column { path: path.clone(), column: name.to_string(), message: "missing".into() })
    };
    let (obs, od) = vector_column(&path, schema::OBS, col(schema::OBS)?, row0, obs_dim)?;
    // next_obs finds its own width, so a mismatch is reported as one.
    let (next_obs, nd) = vector_column(&path, schema::NEXT_OBS, col(schema::NEXT_OBS)?, row0, 0)?;
    if od != nd {
        return Err(Error::Column {
            path,
            column: schema::NEXT_OBS.into(),
            message: format!("width {nd} differs from `obs` width {od}; expected equal widths"),
        });
    }
    let (action, ad) = vector_column(&path, schema::ACTION, col(schema::ACTION)?, row0, act_dim)?;
    if od == 0 || ad == 0 {
        return Err(Error::Column {
            path,
            column: if od == 0 { schema::OBS } else { schema::ACTION }.into(),
            message: "width 0; expected at least one element per row".into(),
        });
    }
    let reward = scalar_float(&path, schema::REWARD, col(schema::REWARD)?, row0)?;
    let terminal = bool_column(&path, schema::TERMINAL, col(schema::TERMINAL)?, row0)?;
    let timeout = bool_column(&path, schema::TIMEOUT, col(schema::TIMEOUT)?, row0)?;
    let episode = int_column(&path, schema::EPISODE, col(schema::EPISODE)?, row0)?;
    let step: Vec<u32> = int_column(&path, schema::STEP, col(schema::STEP)?, row0)?
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            u32::try_from(v).map_err(|_| Error::Row {
                path: path.clone(),
                column: schema::STEP.into(),
                row: row0 + i as u64,
                message: format!("value {v} does not fit in UInt32"),
            })
        })
        .collect::<Result<_>>()?;

    let mut t =
        Transitions { obs_dim: od, act_dim: ad, obs, action, reward, next_obs, terminal, timeout, episode, step, ..Default::default() };
    if has_provenance {
        t.origin = origin_column(&path, col(schema::ORIGIN)?, row0)?;
        t.parent = int_column(&path, schema::PARENT, col(schema::PARENT)?, row0)?;
        t.uncertainty = scalar_float(&path, schema::UNCERTAINTY, col(schema::UNCERTAINTY)?, row0)?;
        t.epsilon = scalar_float(&path, schema::EPSILON, col(schema::EPSILON)?, row0)?;
        t.generation = int_column(&path, schema::GENERATION, col(schema::GENERATION)?, row0)?.into_iter().map(|v| v as u32).collect();
        t.critic_version = int_column(&path, schema::CRITIC_VERSION, col(schema::CRITIC_VERSION)?, row0)?;
    } else {
        t.origin = vec![Origin::Dataset; n];
        t.parent = (row0..row0 + n as u64).collect();
        t.uncertainty = vec![0.0; n];
        t.epsilon = vec![0.0; n];
        t.generation = vec![0; n];
        t.critic_version = vec![0; n];
    }
    Ok(t)
}

pub(super) fn push_floats(path: &Path, name: &str, values: &dyn Array, width: usize, row0: u64, out: &mut Vec<f32>) -> Result<()> {
    let start = out.len();
    if values.null_count() > 0 {
        let i = (0..values.len()).find(|&i| values.is_null(i)).unwrap_or(0);
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + (i / width.max(1)) as u64,
            message: "null value; expected a finite number".into(),
        });
    }
    match values.data_type() {
        DataType::Float32 => out.extend_from_slice(values.as_primitive::<Float32Type>().values()),
        DataType::Float64 => out.extend(values.as_primitive::<Float64Type>().values().iter().map(|&v| v as f32)),
        other => {
            return Err(Error::Column {
                path: path.to_path_buf(),
                column: name.into(),
                message: format!("expected Float32 values, found {other}"),
            })
        }
    }
    schema::check_finite(path, name, &out[start..], width, row0)
}

/// Decodes a vector column into a flat row-major buffer and its width.
pub(super) fn vector_column(path: &Path, name: &str, array: &ArrayRef, row0: u64, known_width: usize) -> Result<(Vec<f32>, usize)> {
    let n = array.len();
    if array.null_count() > 0 {
        let i = (0..n).find(|&i| array.is_null(i)).unwrap_or(0);
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + i as u64,
            message: "null value; expected a list of numbers".into(),
        });
    }
    let mut out = Vec::new();
    match array.data_type() {
        DataType::FixedSizeList(_, w) => {
            let w = *w as usize;
            let list = array.as_fixed_size_list();
            let values = list.values().slice(list.offset() * w, n * w);
            out.reserve(n * w);
            push_floats(path, name, values.as_ref(), w, row0, &mut out)?;
            Ok((out, w))
        }
        DataType::List(_) | DataType::LargeList(_) => {
            let (offsets, values): (Vec<usize>, ArrayRef) = match array.data_type() {
                DataType::List(_) => {
                    let l = array.as_list::<i32>();
                    (l.value_offsets().iter().map(|&o| o as usize).collect(), l.values().clone())
                }
                _ => {
                    let l = array.as_list::<i64>();
                    (l.value_offsets().iter().map(|&o| o as usize).collect(), l.values().clone())
                }
            };
            let mut width = known_width;
            for i in 0..n {
                let len = offsets[i + 1] - offsets[i];
                if width == 0 {
                    width = len;
                }
                if len != width {
                    return Err(Error::Row {
                        path: path.to_path_buf(),
                        column: name.into(),
                        row: row0 + i as u64,
                        message: format!("has {len} elements; expected {width} like the other rows"),
                    });
                }
            }
            let values = values.slice(offsets[0], offsets[n] - offsets[0]);
            push_floats(path, name, values.as_ref(), width, row0, &mut out)?;
            Ok((out, width))
        }
        other => Err(Error::Column {
            path: path.to_path_buf(),
            column: name.into(),
            message: format!("expected FixedSizeList<Float32>, found {other}"),
        }),
    }
}

pub(super) fn scalar_float(path: &Path, name: &str, array: &ArrayRef, row0: u64) -> Result<Vec<f32>> {
    let mut out = Vec::with_capacity(array.len());
    push_floats(path, name, array.as_ref(), 1, row0, &mut out)?;
    Ok(out)
}

pub(super) fn bool_column(path: &Path, name: &str, array: &ArrayRef, row0: u64) -> Result<Vec<bool>> {
    let b = array.as_boolean_opt().ok_or_else(|| Error::Column {
        path: path.to_path_buf(),
        column: name.into(),
        message: format!("expected Boolean, found {}", array.data_type()),
    })?;
    if b.null_count() > 0 {
        let i = (0..b.len()).find(|&i| b.is_null(i)).unwrap_or(0);
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + i as u64,
            message: "null value; expected true or false".into(),
        });
    }
    Ok(b.iter().map(|v| v.unwrap_or(false)).collect())
}

pub(super) fn int_column(path: &Path, name: &str, array: &ArrayRef, row0: u64) -> Result<Vec<u64>> {
    if array.null_count() > 0 {
        let i = (0..array.len()).find(|&i| array.is_null(i)).unwrap_or(0);
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + i as u64,
            message: "null value; expected a non-negative integer".into(),
        });
    }
    macro_rules! unsigned {
        ($t:ty) => {
            array.as_primitive::<$t>().values().iter().map(|&v| v as u64).collect()
        };
    }
    macro_rules! signed {
        ($t:ty) => {{
            let vals = array.as_primitive::<$t>().values();
            if let Some(i) = vals.iter().position(|&v| v < 0) {
                return Err(Error::Row {
                    path: path.to_path_buf(),
                    column: name.into(),
                    row: row0 + i as u64,
                    message: format!("value {} is negative; expected a non-negative integer", vals[i]),
                });
            }
            vals.iter().map(|&v| v as u64).collect()
        }};
    }
    Ok(match array.data_type() {
        DataType::UInt8 => unsigned!(UInt8Type),
        DataType::UInt16 => unsigned!(UInt16Type),
        DataType::UInt32 => unsigned!(UInt32Type),
        DataType::UInt64 => unsigned!(UInt64Type),
        DataType::Int8 => signed!(Int8Type),
        DataType::Int16 => signed!(Int16Type),
        DataType::Int32 => signed!(Int32Type),
        DataType::Int64 => signed!(Int64Type),
        other => {
            return Err(Error::Column {
                path: path.to_path_buf(),
                column: name.into(),
                message: format!("expected an unsigned integer, found {other}"),
            })
        }
    })
}

pub(super) fn origin_column(path: &Path, array: &ArrayRef, row0: u64) -> Result<Vec<Origin>> {
    let bad_type = || Error::Column {
        path: path.to_path_buf(),
        column: schema::ORIGIN.into(),
        message: format!("expected Dictionary<UInt8, Utf8> of dataset/uada/gaussian/adversarial, found {}", array.data_type()),
    };
    let names: Vec<Option<String>> = match array.data_type() {
        DataType::Dictionary(_, _) => {
            let dict = array.as_any_dictionary_opt().ok_or_else(bad_type)?;
            let values = dict.values().as_string_opt::<i32>().ok_or_else(bad_type)?;
            let keys = dict.normalized_keys();
            (0..array.len()).map(|i| (!array.is_null(i)).then(|| values.value(keys[i]).to_string())).collect()
        }
        DataType::Utf8 => array.as_string::<i32>().iter().map(|v| v.map(str::to_string)).collect(),
        DataType::UInt8 => {
            let a = array.as_primitive::<UInt8Type>();
            (0..a.len())
                .map(|i| {
                    (!a.is_null(i)).then(|| {
                        Origin::ALL.get(a.value(i) as usize).map(|o| o.name().to_string()).unwrap_or_else(|| format!("code {}", a.value(i)))
                    })
                })
                .collect()
        }
        _ => return Err(bad_type()),
    };
    names
        .into_iter()
        .enumerate()
        .map(|(i, name)| {
            name.as_deref().and_then(Origin::from_name).ok_or_else(|| Error::Row {
                path: path.to_path_buf(),
                column: schema::ORIGIN.into(),
                row: row0 + i as u64,
                message: format!("value {:?}; expected one of dataset, uada, gaussian, adversarial", name.unwrap_or_else(|| "null".into())),
            })
        })
        .collect()
}
