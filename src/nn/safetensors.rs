//! Checkpoints in the safetensors format, tensors named as PyTorch names them.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{Error, Result};

/// A safetensors checkpoint being written or read.
#[derive(Debug, Default)]
pub struct Checkpoint {
    tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
    /// String metadata (`__metadata__`).
    pub metadata: HashMap<String, String>,
    path: std::path::PathBuf,
}

impl Checkpoint {
    /// An empty checkpoint to fill.
    pub fn new() -> Self {
        Checkpoint::default()
    }

    /// Adds a tensor.
    pub fn push(&mut self, name: impl Into<String>, shape: Vec<usize>, data: Vec<f32>) {
        self.tensors.push((name.into(), shape, data));
    }

    /// Adds tensors `(name, shape, data)` (a network's: see
    /// `Checkpoint::push_net` in [`super::mlp`]).
    pub fn extend(&mut self, tensors: impl IntoIterator<Item = (String, Vec<usize>, Vec<f32>)>) {
        self.tensors.extend(tensors);
    }

    /// Writes the file atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes(path)?;
        crate::data::io::write_atomic(path, &bytes)
    }

    /// The safetensors bytes; `path` names the destination in errors.
    pub fn to_bytes(&self, path: &Path) -> Result<Vec<u8>> {
        let bytes_of = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let raw: Vec<(String, Vec<usize>, Vec<u8>)> = self.tensors.iter().map(|(n, s, d)| (n.clone(), s.clone(), bytes_of(d))).collect();
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = raw
            .iter()
            .map(|(n, s, d)| {
                (n.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), d).expect("shape matches data"))
            })
            .collect();
        let bytes = safetensors::serialize(views, &Some(self.metadata.clone()))
            .map_err(|e| Error::Checkpoint { path: path.to_path_buf(), message: e.to_string() })?;
        Ok(canonical_header(bytes))
    }

    /// Reads a checkpoint file.
    pub fn load(path: &Path) -> Result<Checkpoint> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses safetensors bytes; `path` names their origin in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Checkpoint> {
        let err = |m: String| Error::Checkpoint { path: path.to_path_buf(), message: m };
        let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let metadata = header.metadata().clone().unwrap_or_default();
        let mut tensors = Vec::new();
        for (name, view) in st.tensors() {
            if view.dtype() != safetensors::Dtype::F32 {
                return Err(err(format!("tensor `{name}` is {:?}; expected F32", view.dtype())));
            }
            let data: Vec<f32> = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            tensors.push((name, view.shape().to_vec(), data));
        }
        Ok(Checkpoint { tensors, metadata, path: path.to_path_buf() })
    }

    /// A tensor's data, checking its shape.
    pub fn tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let (_, s, d) = self
            .tensors
            .iter()
            .find(|(n, _, _)| n == name)
            .ok_or_else(|| Error::Checkpoint { path: self.path.clone(), message: format!("tensor `{name}` missing") })?;
        if s != shape {
            return Err(Error::Checkpoint {
                path: self.path.clone(),
                message: format!("tensor `{name}` has shape {s:?}; expected {shape:?}"),
            });
        }
        Ok(d.clone())
    }

    /// Names of every tensor, in file order.
    pub fn names(&self) -> Vec<&str> {
        self.tensors.iter().map(|(n, _, _)| n.as_str()).collect()
    }

    /// A tensor's data, whatever its shape.
    pub fn tensor_any(&self, name: &str) -> Result<Vec<f32>> {
        self.tensors
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, _, d)| d.clone())
            .ok_or_else(|| Error::Checkpoint { path: self.path.clone(), message: format!("tensor `{name}` missing") })
    }

    /// A metadata value.
    pub fn meta(&self, key: &str) -> Result<&str> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| Error::Checkpoint { path: self.path.clone(), message: format!("metadata key `{key}` missing") })
    }

    /// A parsed metadata value.
    pub fn meta_parse<T: std::str::FromStr>(&self, key: &str) -> Result<T> {
        let v = self.meta(key)?;
        v.parse().map_err(|_| Error::Checkpoint { path: self.path.clone(), message: format!("metadata key `{key}` = {v:?} is not valid") })
    }
}

/// The same file with its JSON header's keys in sorted order.
///
/// The `safetensors` crate takes the metadata as a `HashMap`, so the order
/// of `__metadata__` entries (and with it the file's bytes) changes from
/// run to run. Rewriting the header with sorted keys keeps its length, and
/// so every data offset, and makes the same networks give the same bytes.
fn canonical_header(mut bytes: Vec<u8>) -> Vec<u8> {
    let Some(n) = bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize) else {
        return bytes;
    };
    let Some(header) = bytes.get(8..8 + n) else {
        return bytes;
    };
    let Ok(parsed) = serde_json::from_slice::<std::collections::BTreeMap<String, serde_json::Value>>(header) else {
        return bytes;
    };
    let sorted: std::collections::BTreeMap<&String, serde_json::Value> = parsed
        .iter()
        .map(|(k, v)| {
            let v = match v.as_object() {
                Some(o) => serde_json::to_value(o.iter().collect::<std::collections::BTreeMap<_, _>>()).unwrap_or_else(|_| v.clone()),
                None => v.clone(),
            };
            (k, v)
        })
        .collect();
    match serde_json::to_vec(&sorted) {
        Ok(mut text) if text.len() <= n => {
            text.resize(n, b' ');
            bytes[8..8 + n].copy_from_slice(&text);
            bytes
        }
        _ => bytes,
    }
}
