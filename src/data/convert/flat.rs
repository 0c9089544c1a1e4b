//! CSV and flat Parquet tables, read with polars.

use super::*;
use polars::prelude::*;

/// The whole table, decoded once (polars reads CSV/Parquet whole).
pub(super) struct FlatSource {
    all: Chunk,
    od: usize,
    ad: usize,
    rows: usize,
}

fn pl_err(path: &Path, e: PolarsError) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: format!("cannot read the table: {e}") }
}

fn numbered(names: &[String], prefix: &str) -> Vec<String> {
    let mut found: Vec<(usize, String)> =
        names.iter().filter_map(|n| n.strip_prefix(prefix).and_then(|k| k.parse::<usize>().ok()).map(|k| (k, n.clone()))).collect();
    found.sort();
    found.into_iter().map(|(_, n)| n).collect()
}

fn float_column(path: &Path, df: &DataFrame, name: &str) -> Result<Vec<f64>> {
    let col = df.column(name).map_err(|_| col_err(path, name, "missing; expected a numeric column"))?;
    let s = col.as_materialized_series();
    let cast = s.cast(&DataType::Float64).map_err(|e| col_err(path, name, format!("expected numbers: {e}")))?;
    let ca = cast.f64().map_err(|e| pl_err(path, e))?;
    let mut out = Vec::with_capacity(ca.len());
    for (i, v) in ca.iter().enumerate() {
        match v {
            Some(x) if x.is_finite() => out.push(x),
            Some(x) => {
                return Err(Error::Row {
                    path: path.to_path_buf(),
                    column: name.into(),
                    row: i as u64,
                    message: format!("value is {x}; expected a finite number"),
                })
            }
            None => {
                let orig = s.get(i).map(|a| a.to_string()).unwrap_or_else(|_| "?".into());
                return Err(Error::Row {
                    path: path.to_path_buf(),
                    column: name.into(),
                    row: i as u64,
                    message: format!("{orig} is not a number; expected a finite number"),
                });
            }
        }
    }
    Ok(out)
}

fn interleave(path: &Path, df: &DataFrame, names: &[String], rows: usize) -> Result<Vec<f32>> {
    let w = names.len();
    let mut out = vec![0f32; rows * w];
    for (k, n) in names.iter().enumerate() {
        for (i, v) in float_column(path, df, n)?.into_iter().enumerate() {
            out[i * w + k] = v as f32;
        }
    }
    Ok(out)
}

fn bool_column(path: &Path, df: &DataFrame, name: &str) -> Result<Vec<bool>> {
    Ok(float_column(path, df, name)?.into_iter().map(|v| v != 0.0).collect())
}

impl FlatSource {
    pub(super) fn open(path: &Path, format: Format) -> Result<Self> {
        let df = match format {
            Format::Csv => CsvReadOptions::default()
                .with_has_header(true)
                .try_into_reader_with_file_path(Some(path.to_path_buf()))
                .and_then(|r| r.finish())
                .map_err(|e| pl_err(path, e))?,
            _ => {
                let f = File::open(path).map_err(|e| Error::io(path, e))?;
                ParquetReader::new(f).finish().map_err(|e| pl_err(path, e))?
            }
        };
        let names: Vec<String> = df.get_column_names().iter().map(|s| s.to_string()).collect();
        let obs_names = numbered(&names, "obs_");
        let next_names = numbered(&names, "next_obs_");
        let act_names = numbered(&names, "action_");
        let mut problems = Vec::new();
        if obs_names.is_empty() {
            let hint = if names.iter().any(|n| n == "obs") {
                " (this looks like a uada transition table already: it has an `obs` column)"
            } else {
                ""
            };
            problems.push(format!("columns `obs_0..obs_k` missing; expected at least `obs_0`{hint}"));
        }
        if act_names.is_empty() {
            problems.push("columns `action_0..action_m` missing; expected at least `action_0`".to_string());
        }
        if next_names.len() != obs_names.len() {
            problems.push(format!(
                "{} `next_obs_*` columns but {} `obs_*` columns; expected the same number",
                next_names.len(),
                obs_names.len()
            ));
        }
        for (prefix, list) in [("obs_", &obs_names), ("next_obs_", &next_names), ("action_", &act_names)] {
            for (k, n) in list.iter().enumerate() {
                if *n != format!("{prefix}{k}") {
                    problems.push(format!("column `{prefix}{k}` missing (found `{n}` instead)"));
                    break;
                }
            }
        }
        for req in ["reward", "terminal", "timeout"] {
            if !names.iter().any(|n| n == req) {
                problems.push(format!("column `{req}` missing"));
            }
        }
        if !problems.is_empty() {
            return Err(Error::Dataset { path: path.to_path_buf(), message: problems.join("; ") });
        }
        let rows = df.height();
        if rows == 0 {
            return Err(Error::Dataset {
                path: path.to_path_buf(),
                message: "the dataset is empty; expected at least one transition".into(),
            });
        }
        let obs = interleave(path, &df, &obs_names, rows)?;
        let next_obs = interleave(path, &df, &next_names, rows)?;
        let action = interleave(path, &df, &act_names, rows)?;
        let reward = float_column(path, &df, "reward")?.into_iter().map(|v| v as f32).collect();
        let terminal = bool_column(path, &df, "terminal")?;
        let timeout = bool_column(path, &df, "timeout")?;
        let ints = |name: &str| -> Result<Option<Vec<u64>>> {
            if !names.iter().any(|n| n == name) {
                return Ok(None);
            }
            float_column(path, &df, name)?
                .into_iter()
                .enumerate()
                .map(|(i, v)| {
                    if v >= 0.0 && v.fract() == 0.0 {
                        Ok(v as u64)
                    } else {
                        Err(Error::Row {
                            path: path.to_path_buf(),
                            column: name.into(),
                            row: i as u64,
                            message: format!("value {v}; expected a non-negative integer"),
                        })
                    }
                })
                .collect::<Result<Vec<u64>>>()
                .map(Some)
        };
        let episode = ints("episode")?;
        let step = ints("step")?.map(|v| v.into_iter().map(|x| x as u32).collect());
        Ok(FlatSource {
            od: obs_names.len(),
            ad: act_names.len(),
            rows,
            all: Chunk { obs, next_obs: Some(next_obs), action, reward, terminal, timeout, episode, step },
        })
    }
}

impl RowSource for FlatSource {
    fn rows(&self) -> usize {
        self.rows
    }
    fn obs_dim(&self) -> usize {
        self.od
    }
    fn act_dim(&self) -> usize {
        self.ad
    }
    fn has_next_obs(&self) -> bool {
        true
    }
    fn read(&mut self, start: usize, end: usize) -> Result<Chunk> {
        let (c, od, ad) = (&self.all, self.od, self.ad);
        Ok(Chunk {
            obs: c.obs[start * od..end * od].to_vec(),
            next_obs: c.next_obs.as_ref().map(|n| n[start * od..end * od].to_vec()),
            action: c.action[start * ad..end * ad].to_vec(),
            reward: c.reward[start..end].to_vec(),
            terminal: c.terminal[start..end].to_vec(),
            timeout: c.timeout[start..end].to_vec(),
            episode: c.episode.as_ref().map(|e| e[start..end].to_vec()),
            step: c.step.as_ref().map(|s| s[start..end].to_vec()),
        })
    }
    fn read_obs(&mut self, start: usize, end: usize) -> Result<Vec<f32>> {
        Ok(self.all.obs[start * self.od..end * self.od].to_vec())
    }
}
