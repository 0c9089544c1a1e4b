//! TensorBoard event files of a run (`[output] tensorboard`, on by
//! default): `RUN/tb/events.out.tfevents.uada`, one scalar per metric of
//! every `train` line (`train/<key>`) and evaluation (`eval/<key>`), written
//! as the lines are, so `tensorboard --logdir runs/` shows a run while it
//! trains. An experiment's cells are runs `OUT/cells/<id>/`, so
//! `tensorboard --logdir OUT/cells` shows every cell side by side, named by
//! its id.
//!
//! A UADA or S4RL run's `train` lines also carry the window's medians of
//! Var, ε and ‖δ‖ (`train/median_uncertainty`, `…_epsilon`, `…_delta`) and
//! their distributions as histograms (`train/hist_uncertainty`,
//! `train/hist_epsilon`, `train/hist_delta`): the counts of every augmented
//! record since the previous line in half-decade bins from 1e-10 to 1e6.
//!
//! The format is TensorFlow's TFRecord framing (length, masked CRC-32C of
//! the length, the record, masked CRC-32C of the record) around `Event`
//! protocol buffers (`wall_time` = 1, `step` = 2, `file_version` = 3,
//! `summary` = 5 holding `Summary.Value { tag = 1, simple_value = 2, histo
//! = 5 }` and `HistogramProto`). Only those fields are written, so they are
//! encoded here by hand (about eighty lines) rather than through a protobuf
//! code generator and TensorFlow's schema; the CRC comes from the `crc`
//! crate.
//!
//! A resumed run rewrites the file from the checkpoint's lines first, so
//! TensorBoard sees each step once. While the run goes on the file has a
//! temporary name (which TensorBoard reads as well: it takes every file
//! whose name holds `tfevents`); it gets its final name with the run's
//! other outputs, and a failed run leaves neither it nor an empty `tb/`.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::data::io::{write_error, TempPath};
use crate::error::{Error, Result};
use crate::pipeline::resume::LogHist;

const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// TFRecord's masked CRC-32C.
fn masked_crc(bytes: &[u8]) -> u32 {
    let c = CRC32C.checksum(bytes);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7f) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited field `field` holding `bytes`.
fn len_field(field: u32, bytes: &[u8], out: &mut Vec<u8>) {
    varint(u64::from(field << 3 | 2), out);
    varint(bytes.len() as u64, out);
    out.extend_from_slice(bytes);
}

/// A `Summary.Value` holding a scalar.
fn scalar_value(tag: &str, value: f32) -> Vec<u8> {
    let mut v = Vec::new();
    len_field(1, tag.as_bytes(), &mut v);
    v.push(2 << 3 | 5);
    v.extend_from_slice(&value.to_le_bytes());
    v
}

fn double_field(field: u32, x: f64, out: &mut Vec<u8>) {
    varint(u64::from(field << 3 | 1), out);
    out.extend_from_slice(&x.to_le_bytes());
}

/// A `Summary.Value` holding a `HistogramProto` (`min` 1, `max` 2, `num` 3,
/// `sum` 4, `sum_squares` 5, packed `bucket_limit` 6 and `bucket` 7) of
/// [`LogHist`] counts: bucket i's limit is its upper edge (the last one
/// `f64::MAX`, as TensorFlow writes it); min, max and the sums take each
/// value at its bin's geometric centre.
fn histogram_value(tag: &str, counts: &[u64]) -> Vec<u8> {
    let used: Vec<usize> = (0..counts.len()).filter(|&i| counts[i] > 0).collect();
    let (first, last) = (used.first().copied().unwrap_or(0), used.last().copied().unwrap_or(0));
    let num: u64 = counts.iter().sum();
    let sum: f64 = counts.iter().enumerate().map(|(i, &c)| c as f64 * LogHist::centre(i)).sum();
    let sq: f64 = counts.iter().enumerate().map(|(i, &c)| c as f64 * LogHist::centre(i).powi(2)).sum();
    let mut h = Vec::new();
    double_field(1, LogHist::centre(first), &mut h);
    double_field(2, LogHist::centre(last), &mut h);
    double_field(3, num as f64, &mut h);
    double_field(4, sum, &mut h);
    double_field(5, sq, &mut h);
    let limits: Vec<u8> = (0..counts.len())
        .flat_map(|i| {
            let edge = if i + 1 == counts.len() { f64::MAX } else { 10f64.powf(LogHist::LOWEST + (i as f64 + 1.0) / 2.0) };
            edge.to_le_bytes()
        })
        .collect();
    len_field(6, &limits, &mut h);
    let buckets: Vec<u8> = counts.iter().flat_map(|&c| (c as f64).to_le_bytes()).collect();
    len_field(7, &buckets, &mut h);
    let mut v = Vec::new();
    len_field(1, tag.as_bytes(), &mut v);
    len_field(5, &h, &mut v);
    v
}

/// An `Event` with `wall_time`, `step` and either a `file_version` or a
/// `Summary` of encoded values.
fn event(wall_time: f64, step: u64, version: Option<&str>, values: &[Vec<u8>]) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(1 << 3 | 1);
    e.extend_from_slice(&wall_time.to_le_bytes());
    varint(2 << 3, &mut e);
    varint(step, &mut e);
    if let Some(v) = version {
        len_field(3, v.as_bytes(), &mut e);
    }
    if !values.is_empty() {
        let mut summary = Vec::new();
        for v in values {
            len_field(1, v, &mut summary);
        }
        len_field(5, &summary, &mut e);
    }
    e
}

/// Checks, before a run starts, that its event files can go in `dir`: a
/// folder that can be written, or nothing yet (it is made beside the
/// run's other outputs). The error names `dir`.
pub fn check_writable(dir: &Path) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let refuse = |why: String| {
        Err(Error::Config {
            problems: vec![format!("output.tensorboard: {} {why}; free it, or set [output] tensorboard = false", dir.display())],
        })
    };
    if !dir.is_dir() {
        return refuse("exists and is not a folder".into());
    }
    let probe = dir.join(format!(".write-probe-{}", std::process::id()));
    match std::fs::File::create(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => refuse(format!("cannot be written ({e})")),
    }
}

/// Writes one run's event file.
pub struct EventWriter {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
    out: EventFile,
}

/// A written event file under its temporary name: [`EventFile::commit`]
/// gives it its final one; dropped uncommitted, it is removed, and so is
/// its folder when this run made it and nothing else is in it.
pub struct EventFile {
    tmp: Option<TempPath>,
    dir: PathBuf,
    made_dir: bool,
}

impl EventFile {
    pub fn commit(mut self) -> Result<()> {
        self.tmp.take().map_or(Ok(()), TempPath::commit)
    }
}

impl Drop for EventFile {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.take() {
            drop(tmp);
            if self.made_dir {
                let _ = std::fs::remove_dir(&self.dir);
            }
        }
    }
}

impl EventWriter {
    /// A fresh `DIR/events.out.tfevents.uada` (any earlier one replaced
    /// when the run commits); an unwritable `DIR` is an error naming it.
    pub fn create(dir: &Path) -> Result<EventWriter> {
        let made_dir = !dir.exists();
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let tmp = TempPath::new(dir.join("events.out.tfevents.uada"));
        let path = tmp.path().to_path_buf();
        let out = EventFile { tmp: Some(tmp), dir: dir.to_path_buf(), made_dir };
        let file = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        let mut w = EventWriter { path, file: std::io::BufWriter::new(file), out };
        w.record(&event(now(), 0, Some("brain.Event:2"), &[]))?;
        Ok(w)
    }

    /// The file, flushed and closed, to commit with the run's outputs.
    pub fn finish(mut self) -> Result<EventFile> {
        let buffered = self.file.buffer().len() as u64;
        self.file.flush().map_err(|e| write_error(&self.path, &e.to_string(), buffered, 0))?;
        Ok(self.out)
    }

    fn record(&mut self, data: &[u8]) -> Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        let mut rec = Vec::with_capacity(data.len() + 16);
        rec.extend_from_slice(&len);
        rec.extend_from_slice(&masked_crc(&len).to_le_bytes());
        rec.extend_from_slice(data);
        rec.extend_from_slice(&masked_crc(data).to_le_bytes());
        self.file.write_all(&rec).map_err(|e| write_error(&self.path, &e.to_string(), rec.len() as u64, 0))
    }

    /// The scalars of one metrics line (`{"kind": "train" | "eval", "step":
    /// …, key: number, …}`) as `kind/key`, and its `histograms` (`{name:
    /// [LogHist counts]}`) as `kind/hist_name`, flushed so TensorBoard sees
    /// them.
    pub fn line(&mut self, line: &serde_json::Value) -> Result<()> {
        let (Some(kind), Some(step)) = (line["kind"].as_str(), line["step"].as_u64()) else { return Ok(()) };
        let mut values: Vec<Vec<u8>> = line
            .as_object()
            .into_iter()
            .flatten()
            .filter(|(k, _)| *k != "kind" && *k != "step")
            .filter_map(|(k, v)| Some(scalar_value(&format!("{kind}/{k}"), v.as_f64()? as f32)))
            .collect();
        for (name, counts) in line["histograms"].as_object().into_iter().flatten() {
            let counts: Vec<u64> = counts.as_array().into_iter().flatten().filter_map(|c| c.as_u64()).collect();
            if counts.len() == LogHist::BINS {
                values.push(histogram_value(&format!("{kind}/hist_{name}"), &counts));
            }
        }
        if values.is_empty() {
            return Ok(());
        }
        self.record(&event(now(), step, None, &values))?;
        let buffered = self.file.buffer().len() as u64;
        self.file.flush().map_err(|e| write_error(&self.path, &e.to_string(), buffered, 0))
    }
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}
