//! HDF5 readers (D4RL layout and Minari folders) on `hdf5-reader`.

use super::*;
use crate::data::schema::DatasetRow;
use hdf5_reader::{Datatype, Hdf5File, SliceInfo, SliceInfoElem};

fn h5_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: format!("not a readable HDF5 file: {e}") }
}

/// Element kind of a dataset.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    F32,
    F64,
    /// 1-byte integers or an enum over them (h5py's numpy bool).
    Byte,
    Int,
    Other,
}

fn kind(dt: &Datatype) -> Kind {
    match dt {
        Datatype::FloatingPoint { size: 4, .. } => Kind::F32,
        Datatype::FloatingPoint { size: 8, .. } => Kind::F64,
        Datatype::FixedPoint { size: 1, .. } => Kind::Byte,
        Datatype::Enum { base, .. } if matches!(**base, Datatype::FixedPoint { size: 1, .. }) => Kind::Byte,
        Datatype::FixedPoint { .. } => Kind::Int,
        Datatype::Bitfield { size: 1, .. } => Kind::Byte,
        _ => Kind::Other,
    }
}

fn read_err(path: &Path, key: &str, what: &str, e: impl std::fmt::Display) -> Error {
    key_err(path, key, format!("cannot read {what}: {e}"))
}

fn rows_slice(ndim: usize, start: usize, end: usize) -> SliceInfo {
    let mut s = SliceInfo::all(ndim);
    s.selections[0] = SliceInfoElem::Slice { start: start as u64, end: end as u64, step: 1 };
    s
}

/// One numeric dataset read by row ranges.
pub(super) struct Column {
    ds: hdf5_reader::Dataset,
    key: String,
    kind: Kind,
    rows: usize,
    width: usize,
}

impl Column {
    pub(super) fn open(file: &Hdf5File, path: &Path, key: &str, float: bool) -> Result<Column> {
        let ds = file.dataset(key).map_err(|_| key_err(path, key, "missing; expected a dataset with this key"))?;
        let shape: Vec<usize> = ds.shape().iter().map(|&d| d as usize).collect();
        let k = kind(ds.dtype());
        if float && !matches!(k, Kind::F32 | Kind::F64) {
            return Err(key_err(path, key, format!("expected float32 or float64 values, found {:?}", ds.dtype())));
        }
        if !float && k == Kind::Other {
            return Err(key_err(path, key, format!("expected booleans (or 0/1 integers), found {:?}", ds.dtype())));
        }
        let (rows, width) = match shape.as_slice() {
            [n] => (*n, 1),
            [n, w] => (*n, *w),
            other => return Err(key_err(path, key, format!("has shape {other:?}; expected (rows,) or (rows, width)"))),
        };
        Ok(Column { ds, key: key.to_string(), kind: k, rows, width })
    }

    pub(super) fn floats(&self, path: &Path, start: usize, end: usize) -> Result<Vec<f32>> {
        let sel = rows_slice(self.ds.ndim(), start, end);
        let err = |e| read_err(path, &self.key, &format!("rows {start}..{end}"), e);
        let v: Vec<f32> = match self.kind {
            Kind::F32 => {
                let a = self.ds.read_slice::<f32>(&sel).map_err(err)?;
                a.iter().copied().collect()
            }
            _ => {
                let a = self.ds.read_slice::<f64>(&sel).map_err(err)?;
                a.iter().map(|&x| x as f32).collect()
            }
        };
        check_finite(path, &self.key, &v, self.width, start)?;
        Ok(v)
    }

    pub(super) fn bools(&self, path: &Path) -> Result<Vec<bool>> {
        let err = |e| read_err(path, &self.key, "all rows", e);
        Ok(match self.kind {
            Kind::Byte => self.ds.read_raw_bytes().map_err(err)?.into_iter().map(|b| b != 0).collect(),
            Kind::Int => self.ds.read_array::<i64>().map_err(err)?.iter().map(|&b| b != 0).collect(),
            Kind::F32 | Kind::F64 => self.ds.read_array::<f64>().map_err(err)?.iter().map(|&b| b != 0.0).collect(),
            Kind::Other => unreachable!("checked at open"),
        })
    }
}

/// The D4RL layout.
pub(super) struct D4rlSource {
    path: PathBuf,
    obs: Column,
    next_obs: Option<Column>,
    action: Column,
    reward: Column,
    terminal: Vec<bool>,
    timeout: Vec<bool>,
}

impl D4rlSource {
    pub(super) fn open(path: &Path) -> Result<Self> {
        let file = Hdf5File::open(path).map_err(|e| h5_err(path, e))?;
        let obs = Column::open(&file, path, "observations", true)?;
        let action = Column::open(&file, path, "actions", true)?;
        let reward = Column::open(&file, path, "rewards", true)?;
        let next_obs = match file.dataset("next_observations") {
            Ok(_) => Some(Column::open(&file, path, "next_observations", true)?),
            Err(_) => None,
        };
        let terminals = Column::open(&file, path, "terminals", false)?;
        let timeouts = Column::open(&file, path, "timeouts", false)?;
        let n = obs.rows;
        for c in [Some(&action), Some(&reward), next_obs.as_ref(), Some(&terminals), Some(&timeouts)].into_iter().flatten() {
            if c.rows != n {
                return Err(key_err(path, &c.key, format!("has {} rows; expected {n} like `observations`", c.rows)));
            }
        }
        if reward.width != 1 {
            return Err(key_err(path, "rewards", format!("has width {}; expected one value per row", reward.width)));
        }
        if let Some(no) = &next_obs {
            if no.width != obs.width {
                return Err(key_err(
                    path,
                    "next_observations",
                    format!("width {} differs from `observations` width {}; expected equal widths", no.width, obs.width),
                ));
            }
        }
        if n == 0 {
            return Err(Error::Dataset {
                path: path.to_path_buf(),
                message: "the dataset is empty; expected at least one transition".into(),
            });
        }
        let terminal = terminals.bools(path)?;
        let timeout = timeouts.bools(path)?;
        Ok(D4rlSource { path: path.to_path_buf(), obs, next_obs, action, reward, terminal, timeout })
    }
}

impl RowSource for D4rlSource {
    fn rows(&self) -> usize {
        self.obs.rows
    }
    fn obs_dim(&self) -> usize {
        self.obs.width
    }
    fn act_dim(&self) -> usize {
        self.action.width
    }
    fn has_next_obs(&self) -> bool {
        self.next_obs.is_some()
    }
    fn read(&mut self, start: usize, end: usize) -> Result<Chunk> {
        let p = &self.path;
        Ok(Chunk {
            obs: self.obs.floats(p, start, end)?,
            next_obs: match &self.next_obs {
                Some(c) => Some(c.floats(p, start, end)?),
                None => None,
            },
            action: self.action.floats(p, start, end)?,
            reward: self.reward.floats(p, start, end)?,
            terminal: self.terminal[start..end].to_vec(),
            timeout: self.timeout[start..end].to_vec(),
            episode: None,
            step: None,
        })
    }
    fn read_obs(&mut self, start: usize, end: usize) -> Result<Vec<f32>> {
        self.obs.floats(&self.path, start, end)
    }
}

/// What `data/metadata.json` of a Minari dataset tells.
pub(super) struct MinariMeta {
    pub env: Option<String>,
    pub observation_space: Option<String>,
    pub action_space: Option<String>,
    pub dataset_id: Option<String>,
    pub ref_min_score: Option<f64>,
    pub ref_max_score: Option<f64>,
}

fn data_dir(root: &Path) -> PathBuf {
    if root.join("data").is_dir() {
        root.join("data")
    } else {
        root.to_path_buf()
    }
}

pub(super) fn minari_meta(root: &Path) -> Result<MinariMeta> {
    let path = data_dir(root).join("metadata.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::Dataset { path: path.clone(), message: format!("not valid JSON: {e}") })?;
    // env_spec is itself a JSON document (a string) in Minari's metadata
    let env = match &v["env_spec"] {
        serde_json::Value::String(s) => {
            serde_json::from_str::<serde_json::Value>(s).ok().and_then(|spec| spec["id"].as_str().map(str::to_string))
        }
        serde_json::Value::Object(o) => o.get("id").and_then(|x| x.as_str()).map(str::to_string),
        _ => None,
    };
    let space = |k: &str| match &v[k] {
        serde_json::Value::Null => None,
        serde_json::Value::String(s) => Some(s.clone()),
        other => Some(other.to_string()),
    };
    Ok(MinariMeta {
        observation_space: space("observation_space"),
        action_space: space("action_space"),
        env,
        dataset_id: v["dataset_id"].as_str().map(str::to_string),
        ref_min_score: v["ref_min_score"].as_f64(),
        ref_max_score: v["ref_max_score"].as_f64(),
    })
}

/// Converts a Minari folder; returns (rows, 0, episodes, obs_dim, act_dim).
pub(super) fn convert_minari(root: &Path, output: &Path, meta: &DatasetMeta, opts: WriteOptions) -> Result<(u64, u64, u64, usize, usize)> {
    let path = data_dir(root).join("main_data.hdf5");
    let file = Hdf5File::open(&path).map_err(|e| h5_err(&path, e))?;
    let root_group = file.root_group().map_err(|e| h5_err(&path, e))?;
    let (groups, _) = root_group.member_names().map_err(|e| h5_err(&path, e))?;
    let mut ids: Vec<(u64, String)> =
        groups.iter().filter_map(|g| g.strip_prefix("episode_").and_then(|i| i.parse().ok()).map(|i| (i, g.clone()))).collect();
    ids.sort();
    if ids.is_empty() {
        return Err(Error::Dataset { path, message: "no `episode_{id}` groups; expected a Minari main_data.hdf5".into() });
    }
    let mut writer: Option<TransitionWriter> = None;
    let mut rows = 0u64;
    let mut dims = (0, 0);
    for (id, g) in &ids {
        let key = |k: &str| format!("{g}/{k}");
        let obs = Column::open(&file, &path, &key("observations"), true).map_err(|e| match file.group(&key("observations")) {
            Ok(_) => key_err(&path, &key("observations"), "is a group (a dict observation space); expected one array"),
            Err(_) => e,
        })?;
        let act = Column::open(&file, &path, &key("actions"), true)?;
        let rew = Column::open(&file, &path, &key("rewards"), true)?;
        let term = Column::open(&file, &path, &key("terminations"), false)?;
        let trunc = Column::open(&file, &path, &key("truncations"), false)?;
        let n = act.rows;
        if obs.rows != n + 1 {
            return Err(key_err(&path, &obs.key, format!("has {} rows; expected {} (one more than `actions`)", obs.rows, n + 1)));
        }
        for c in [&rew, &term, &trunc] {
            if c.rows != n {
                return Err(key_err(&path, &c.key, format!("has {} rows; expected {n} like `actions`", c.rows)));
            }
        }
        if writer.is_none() {
            dims = (obs.width, act.width);
            writer = Some(TransitionWriter::create(output, meta, obs.width, act.width, opts)?);
        } else if (obs.width, act.width) != dims {
            return Err(key_err(
                &path,
                &obs.key,
                format!("widths obs {} / act {} differ from the first episode's {} / {}", obs.width, act.width, dims.0, dims.1),
            ));
        }
        let o = obs.floats(&path, 0, n + 1)?;
        let a = act.floats(&path, 0, n)?;
        let r = rew.floats(&path, 0, n)?;
        let te = term.bools(&path)?;
        let tr = trunc.bools(&path)?;
        let od = obs.width;
        let mut t = Transitions::with_capacity(od, act.width, n);
        for i in 0..n {
            t.push_dataset_row(DatasetRow {
                obs: &o[i * od..(i + 1) * od],
                action: &a[i * act.width..(i + 1) * act.width],
                reward: r[i],
                next_obs: &o[(i + 1) * od..(i + 2) * od],
                terminal: te[i],
                timeout: tr[i],
                episode: *id,
                step: i as u32,
            });
        }
        for (k, p) in t.parent.iter_mut().enumerate() {
            *p = rows + k as u64;
        }
        rows += n as u64;
        writer.as_mut().expect("created above").write(&t)?;
    }
    writer.expect("at least one episode").finish()?;
    Ok((rows, 0, ids.len() as u64, dims.0, dims.1))
}
