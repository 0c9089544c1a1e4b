//! HDF5 readers (the D4RL layout and Minari's HDF5 storage) on `hdf5-reader`.

use super::*;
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

/// Reads a Minari `main_data.hdf5`'s `episode_{id}` groups, in id order, into `sink`.
pub(super) fn minari_episodes(path: &Path, sink: &mut super::episodes::EpisodeSink) -> Result<()> {
    let file = Hdf5File::open(path).map_err(|e| h5_err(path, e))?;
    let root_group = file.root_group().map_err(|e| h5_err(path, e))?;
    let (groups, _) = root_group.member_names().map_err(|e| h5_err(path, e))?;
    let mut ids: Vec<(u64, String)> =
        groups.iter().filter_map(|g| g.strip_prefix("episode_").and_then(|i| i.parse().ok()).map(|i| (i, g.clone()))).collect();
    ids.sort();
    if ids.is_empty() {
        return Err(Error::Dataset {
            path: path.to_path_buf(),
            message: "no `episode_{id}` groups; expected a Minari main_data.hdf5".into(),
        });
    }
    for (id, g) in &ids {
        let key = |k: &str| format!("{g}/{k}");
        let obs = Column::open(&file, path, &key("observations"), true).map_err(|e| match file.group(&key("observations")) {
            Ok(_) => key_err(path, &key("observations"), "is a group (a Dict or Tuple observation space); expected one array"),
            Err(_) => e,
        })?;
        let act = Column::open(&file, path, &key("actions"), true)?;
        let rew = Column::open(&file, path, &key("rewards"), true)?;
        let term = Column::open(&file, path, &key("terminations"), false)?;
        let trunc = Column::open(&file, path, &key("truncations"), false)?;
        if obs.rows != act.rows + 1 {
            return Err(key_err(
                path,
                &obs.key,
                format!("has {} rows; expected {} (one more than `actions`, which has {})", obs.rows, act.rows + 1, act.rows),
            ));
        }
        let episode = super::episodes::Episode {
            id: *id,
            obs: obs.floats(path, 0, obs.rows)?,
            obs_dim: obs.width,
            act: act.floats(path, 0, act.rows)?,
            act_dim: act.width,
            rew: rew.floats(path, 0, rew.rows)?,
            term: term.bools(path)?,
            trunc: trunc.bools(path)?,
        };
        sink.push(path, &format!("{g}/"), episode)?;
    }
    Ok(())
}
