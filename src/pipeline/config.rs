//! Pipeline files: a TOML description of the dataflow.
//!
//! Every table denies unknown keys, every field has a named default, and
//! [`PipelineConfig::validate`] reports every bad value at once (each naming
//! its key) before any thread starts. How many threads stages use is a CLI
//! flag, not part of the file, so the same file runs on any machine.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};

/// A whole pipeline file.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Run name (default: the file's stem).
    #[serde(default)]
    pub name: Option<String>,
    /// Seed of every random draw (overridden by `--seed`).
    #[serde(default)]
    pub seed: u64,
    pub dataset: DatasetConfig,
    #[serde(default)]
    pub store: crate::replay::Config,
    #[serde(default)]
    pub augment: crate::augment::Config,
    #[serde(default)]
    pub learner: crate::learner::Config,
    #[serde(default)]
    pub eval: crate::eval::Config,
    #[serde(default)]
    pub output: OutputConfig,
    #[serde(default, skip_serializing_if = "RuntimeConfig::is_default")]
    pub runtime: RuntimeConfig,
}

/// `[runtime]`: how the process computes, which changes no setting of the
/// run (a different kernel rounds differently, so `--deterministic` bits
/// are per kernel).
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// The matrix kernel: `auto` (the fastest this CPU runs), `avx512`,
    /// `avx2`, `gemm` (the `gemm` crate) or `dfdx` (dfdx's ops for every
    /// network pass). `uada run --kernel` overrides it; for `auto` only,
    /// `UADA_NO_AVX512`, `UADA_NO_AVX2` and `UADA_NN_BACKEND` do.
    pub kernel: crate::nn::cpu::KernelChoice,
}

impl RuntimeConfig {
    /// Whether every key is at its default (then the table is not written).
    pub fn is_default(&self) -> bool {
        *self == RuntimeConfig::default()
    }
}

/// `[dataset]`: the source stage.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// Parquet transition file; relative paths are relative to the working directory.
    pub path: PathBuf,
    /// Environment for evaluation (default: the file's `uada.env`).
    #[serde(default)]
    pub env: Option<String>,
    /// Rows per record batch read through the Arrow reader (row groups in
    /// the writer's own layout are decoded from their pages as one block each).
    #[serde(default = "default_batch_rows")]
    pub batch_rows: usize,
}

fn default_batch_rows() -> usize {
    crate::data::io::DEFAULT_BATCH_ROWS
}

/// `[output]`: what the run folder receives.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Run folder (default `runs/<name>`; `--out` overrides).
    #[serde(default)]
    pub dir: Option<PathBuf>,
    /// Write `augmented.parquet`.
    #[serde(default = "yes")]
    pub write_augmented: bool,
    /// Write a resumable checkpoint every this many learner steps (0: never;
    /// Ctrl-C still writes one). See `uada run --resume`.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
    /// Complete checkpoints kept (older ones are removed; at least 1).
    #[serde(default = "default_checkpoint_keep")]
    pub checkpoint_keep: usize,
    /// Also write TensorBoard events (`RUN/tb/`) as metrics are logged
    /// ([`crate::pipeline::tensorboard`]; on by default).
    #[serde(default = "yes")]
    pub tensorboard: bool,
    /// Most records in one replay part file (unset: as many as fit in
    /// about 10 MiB at the dataset's widths,
    /// [`crate::pipeline::parts::default_part_rows`]), so every file of a
    /// checkpoint stays under the file-size limits of git hosts and an
    /// unfinished run can be committed. Part boundaries change no result.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part_rows: Option<u64>,
}

fn default_checkpoint_every() -> u64 {
    10_000
}
fn default_checkpoint_keep() -> usize {
    2
}

fn yes() -> bool {
    true
}

impl Default for OutputConfig {
    fn default() -> Self {
        toml::from_str("").expect("all output fields have defaults")
    }
}

impl PipelineConfig {
    /// Parses a pipeline file (unknown keys are errors naming the key).
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self> {
        let mut cfg: PipelineConfig =
            toml::from_str(text).map_err(|e| Error::config(format!("{}: {}", origin.display(), e.to_string().trim_end())))?;
        if cfg.name.is_none() {
            cfg.name = origin.file_stem().map(|s| s.to_string_lossy().into_owned());
        }
        // A key only other learners read would silently do nothing; a
        // learner's own keys are parsed by the learner.
        let table: toml::Table = toml::from_str(text).map_err(|e| Error::config(format!("{}: {e}", origin.display())))?;
        if let Some(toml::Value::Table(learner)) = table.get("learner") {
            let mut foreign = crate::learner::key_problems(cfg.learner.algo, learner.keys().map(String::as_str));
            if foreign.is_empty() {
                foreign.extend(crate::learner::kind(cfg.learner.algo).parse_own(&cfg.learner).err());
            }
            if !foreign.is_empty() {
                // with every other problem of the file, so that all come at once
                for q in cfg.problems() {
                    if !foreign.contains(&q) {
                        foreign.push(q);
                    }
                }
                let problems = foreign.iter().map(|f| format!("{}: {f}", origin.display())).collect();
                return Err(Error::Config { problems });
            }
        }
        // Baselines train critics without dropout, as their authors do.
        cfg.learner.resolve_dropout(cfg.augment.method == crate::augment::Method::Uada);
        Ok(cfg)
    }

    /// Reads and parses a pipeline file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// The run name.
    pub fn name(&self) -> &str {
        self.name.as_deref().unwrap_or("run")
    }

    /// Every out-of-range value, each naming its key; empty when the file is valid.
    pub fn problems(&self) -> Vec<String> {
        let mut p = self.augment.problems();
        p.extend(self.learner.problems());
        // MC dropout needs dropout: with p = 0 every pass is the same and
        // Var is σ² for every row (UADA steps every row by ε_max).
        let dropout = self.learner.dropout();
        if dropout == 0.0 && self.augment.method == crate::augment::Method::Uada {
            p.push(
                "learner.dropout: is 0, and augment.method = \"uada\" measures uncertainty by MC dropout of the critics; \
                 set learner.dropout > 0 (it is 0.1 when unset)"
                    .into(),
            );
        }
        if dropout == 0.0 && self.learner.uncertainty_weighting {
            p.push(
                "learner.dropout: is 0, and learner.uncertainty_weighting (UWAC) weights by MC-dropout variance; \
                 set learner.dropout > 0 (it is 0.1 when unset)"
                    .into(),
            );
        }
        if self.output.checkpoint_keep == 0 {
            p.push("output.checkpoint_keep: must be at least 1, got 0".into());
        }
        if self.output.part_rows == Some(0) {
            p.push("output.part_rows: must be at least 1, got 0 (leave it unset for parts of about 10 MiB)".into());
        }
        p.extend(self.eval.problems());
        p.extend(self.store.problems());
        if self.dataset.batch_rows == 0 {
            p.push("dataset.batch_rows: must be at least 1, got 0".into());
        }
        if let Some(env) = &self.dataset.env {
            if env.trim().is_empty() || env.trim_start_matches(crate::env::GYMNASIUM_PREFIX).is_empty() {
                p.push(format!(
                    "dataset.env: `{env}` is not an environment id; expected a built-in one ({}) or a Gymnasium id such as Hopper-v5",
                    crate::env::ENV_NAMES.join(", ")
                ));
            }
        }
        p
    }

    /// Fails with every problem listed, or succeeds.
    pub fn validate(&self) -> Result<()> {
        let problems = self.problems();
        if problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Config { problems })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_rows_zero_is_refused_by_key_and_unset_is_not_serialized() {
        let origin = Path::new("p.toml");
        let base = "[dataset]\npath = \"d.parquet\"\n[output]\n";
        let cfg = PipelineConfig::from_toml(&format!("{base}part_rows = 0\n"), origin).unwrap();
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("output.part_rows") && err.contains("at least 1"), "{err}");
        let cfg = PipelineConfig::from_toml(base, origin).unwrap();
        assert!(cfg.validate().is_ok());
        // A checkpoint's saved pipeline stays as older versions wrote it.
        assert!(!serde_json::to_string(&cfg.output).unwrap().contains("part_rows"));
        let cfg = PipelineConfig::from_toml(&format!("{base}part_rows = 5000\n"), origin).unwrap();
        assert_eq!(cfg.output.part_rows, Some(5000));
    }
}
