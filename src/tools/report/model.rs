//! The report's records: per learner, its aggregates, improvements,
//! profiles and scores (report.json is these, serialised).

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;

use super::stats::Estimate;

/// The aggregates of one method over its learner's tasks.
#[derive(Debug, Clone, Serialize)]
pub struct Aggregate {
    pub method: String,
    pub runs: usize,
    pub iqm: Estimate,
    pub mean: Estimate,
    pub median: Estimate,
    pub optimality_gap: Estimate,
    /// Mean over tasks of each run's std of its last five evaluations.
    pub last_five_std: Estimate,
    /// Mean over tasks of each run's best minus final evaluation.
    pub best_to_final_drop: Estimate,
}

/// P(X > Y) of two methods over the learner's tasks.
#[derive(Debug, Clone, Serialize)]
pub struct Improvement {
    pub x: String,
    pub y: String,
    pub probability: Estimate,
}

/// One learner's part of the report.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerReport {
    /// The learner's name in pipeline files (`td3bc`).
    pub learner: String,
    /// Its name in tables (`TD3+BC`).
    pub label: String,
    pub tasks: Vec<String>,
    pub aggregates: Vec<Aggregate>,
    pub improvements: Vec<Improvement>,
    /// Thresholds τ of the profiles and, per method, the fraction of runs above each.
    pub taus: Vec<f64>,
    pub profiles: BTreeMap<String, Vec<Estimate>>,
    /// Per task, per method (every method, also those on some tasks only): the scores.
    pub scores: BTreeMap<String, BTreeMap<String, Vec<f64>>>,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub folders: Vec<PathBuf>,
    pub reps: usize,
    pub seed: u64,
    pub learners: Vec<LearnerReport>,
}

/// The file name part of a learner's charts.
pub(crate) fn slug(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '-' }).collect()
}
