//! `uada inspect`: what is in a transition file, computed with polars.
//!
//! The file is scanned lazily (polars reads only the columns each query
//! needs); vector columns are read as polars `Array`s and split into
//! per-dimension expressions. Metadata and widths come from the uada reader,
//! which also validates the schema first, so a bad file gets the same clear
//! error as everywhere else.

use std::collections::BTreeMap;
use std::path::Path;

use polars::prelude::*;
use serde::Serialize;

use crate::data::io::TransitionReader;
use crate::error::{Error, Result};

/// Summary statistics of one dimension.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DimStats {
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

/// Min / mean / max of a per-episode quantity.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Spread {
    pub min: f64,
    pub mean: f64,
    pub max: f64,
}

/// Everything `uada inspect` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Inspection {
    pub path: String,
    pub rows: u64,
    pub episodes: u64,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub episode_return: Spread,
    /// Normalised per-episode scores, when reference scores are known.
    pub normalized_score: Option<Spread>,
    pub terminals: u64,
    pub timeouts: u64,
    /// Non-finite values per float column (all zero for a valid file).
    pub non_finite: BTreeMap<String, u64>,
    pub obs: Vec<DimStats>,
    pub action: Vec<DimStats>,
    pub metadata: BTreeMap<String, String>,
}

fn pl(path: &Path, e: PolarsError) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: format!("polars: {e}") }
}

fn scalar(df: &DataFrame, name: &str) -> f64 {
    df.column(name)
        .ok()
        .and_then(|c| c.cast(&DataType::Float64).ok())
        .and_then(|c| c.f64().ok().and_then(|ca| ca.get(0)))
        .unwrap_or(f64::NAN)
}

fn dim_exprs(column: &str, width: usize) -> Vec<Expr> {
    let mut e = Vec::new();
    for k in 0..width {
        let x = || col(column).arr().get(lit(k as i64), false);
        e.push(x().mean().alias(format!("{column}_{k}_mean")));
        e.push(x().std(0).alias(format!("{column}_{k}_std")));
        e.push(x().min().alias(format!("{column}_{k}_min")));
        e.push(x().max().alias(format!("{column}_{k}_max")));
    }
    e
}

fn dims(df: &DataFrame, column: &str, width: usize) -> Vec<DimStats> {
    (0..width)
        .map(|k| DimStats {
            mean: scalar(df, &format!("{column}_{k}_mean")),
            std: scalar(df, &format!("{column}_{k}_std")),
            min: scalar(df, &format!("{column}_{k}_min")),
            max: scalar(df, &format!("{column}_{k}_max")),
        })
        .collect()
}

/// Inspects a uada transition file.
pub fn inspect(path: &Path) -> Result<Inspection> {
    let reader = TransitionReader::open(path)?;
    let (od, ad) = (reader.obs_dim(), reader.act_dim());
    let meta = reader.meta().clone();
    drop(reader);
    let name = path.to_string_lossy().into_owned();
    let lf = LazyFrame::scan_parquet(PlRefPath::new(name.as_str()), ScanArgsParquet::default()).map_err(|e| pl(path, e))?;

    let mut exprs = vec![
        len().alias("rows"),
        col("episode").n_unique().alias("episodes"),
        col("terminal").cast(DataType::UInt64).sum().alias("terminals"),
        col("timeout").cast(DataType::UInt64).sum().alias("timeouts"),
        col("reward").is_finite().not().cast(DataType::UInt64).sum().alias("nf_reward"),
    ];
    for (c, w) in [("obs", od), ("next_obs", od), ("action", ad)] {
        for k in 0..w {
            exprs.push(col(c).arr().get(lit(k as i64), false).is_finite().not().cast(DataType::UInt64).sum().alias(format!("nf_{c}_{k}")));
        }
    }
    exprs.extend(dim_exprs("obs", od));
    exprs.extend(dim_exprs("action", ad));
    let stats = lf.clone().select(exprs).collect().map_err(|e| pl(path, e))?;

    let returns = lf
        .group_by([col("episode")])
        .agg([col("reward").cast(DataType::Float64).sum().alias("ret")])
        .select([col("ret").min().alias("min"), col("ret").mean().alias("mean"), col("ret").max().alias("max")])
        .collect()
        .map_err(|e| pl(path, e))?;
    let episode_return = Spread { min: scalar(&returns, "min"), mean: scalar(&returns, "mean"), max: scalar(&returns, "max") };
    let normalized_score = match (
        meta.normalized_score(episode_return.min),
        meta.normalized_score(episode_return.mean),
        meta.normalized_score(episode_return.max),
    ) {
        (Some(min), Some(mean), Some(max)) => Some(Spread { min, mean, max }),
        _ => None,
    };
    let mut non_finite = BTreeMap::new();
    non_finite.insert("reward".to_string(), scalar(&stats, "nf_reward") as u64);
    for (c, w) in [("obs", od), ("next_obs", od), ("action", ad)] {
        let total: u64 = (0..w).map(|k| scalar(&stats, &format!("nf_{c}_{k}")) as u64).sum();
        non_finite.insert(c.to_string(), total);
    }
    let mut metadata: BTreeMap<String, String> = meta.to_key_values(od, ad).into_iter().collect();
    metadata.retain(|_, v| !v.is_empty());
    Ok(Inspection {
        path: name,
        rows: scalar(&stats, "rows") as u64,
        episodes: scalar(&stats, "episodes") as u64,
        obs_dim: od,
        act_dim: ad,
        episode_return,
        normalized_score,
        terminals: scalar(&stats, "terminals") as u64,
        timeouts: scalar(&stats, "timeouts") as u64,
        non_finite,
        obs: dims(&stats, "obs", od),
        action: dims(&stats, "action", ad),
        metadata,
    })
}

impl Inspection {
    /// A human-readable report.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "{}", self.path);
        let _ = writeln!(s, "  rows {}  episodes {}  obs {}  act {}", self.rows, self.episodes, self.obs_dim, self.act_dim);
        let _ = writeln!(s, "  terminals {}  timeouts {}", self.terminals, self.timeouts);
        let r = &self.episode_return;
        let _ = writeln!(s, "  episode return  min {:.2}  mean {:.2}  max {:.2}", r.min, r.mean, r.max);
        if let Some(n) = &self.normalized_score {
            let _ = writeln!(s, "  normalised score  min {:.1}  mean {:.1}  max {:.1}", n.min, n.mean, n.max);
        }
        let bad: Vec<String> = self.non_finite.iter().filter(|(_, &v)| v > 0).map(|(k, v)| format!("{k}: {v}")).collect();
        let _ = writeln!(s, "  NaN/Inf  {}", if bad.is_empty() { "none".to_string() } else { bad.join(", ") });
        for (label, stats) in [("obs", &self.obs), ("action", &self.action)] {
            let _ = writeln!(s, "  {label:<6}  {:>4} {:>11} {:>11} {:>11} {:>11}", "dim", "mean", "std", "min", "max");
            for (k, d) in stats.iter().enumerate() {
                let _ = writeln!(s, "          {k:>4} {:>11.4} {:>11.4} {:>11.4} {:>11.4}", d.mean, d.std, d.min, d.max);
            }
        }
        let _ = writeln!(s, "  metadata");
        for (k, v) in &self.metadata {
            let _ = writeln!(s, "    {k} = {v}");
        }
        s
    }
}
