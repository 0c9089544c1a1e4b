//! Episodes (observations n + 1 rows, the rest n) into the transition
//! table: the common end of the Minari readers of every storage.

use super::*;
use crate::data::schema::DatasetRow;

/// One episode's arrays, row-major: `obs` has `steps + 1` rows.
pub(super) struct Episode {
    pub id: u64,
    pub obs: Vec<f32>,
    pub obs_dim: usize,
    pub act: Vec<f32>,
    pub act_dim: usize,
    pub rew: Vec<f32>,
    pub term: Vec<bool>,
    pub trunc: Vec<bool>,
}

/// Writes episodes as transitions, checking their shapes.
pub(super) struct EpisodeSink<'a> {
    output: &'a Path,
    meta: &'a DatasetMeta,
    opts: WriteOptions,
    writer: Option<TransitionWriter>,
    dims: (usize, usize),
    rows: u64,
    episodes: u64,
}

impl<'a> EpisodeSink<'a> {
    pub(super) fn new(output: &'a Path, meta: &'a DatasetMeta, opts: WriteOptions) -> Self {
        EpisodeSink { output, meta, opts, writer: None, dims: (0, 0), rows: 0, episodes: 0 }
    }

    /// Adds one episode; `path` and `prefix` (`episode_3/` or ``) name
    /// where it was read in errors.
    pub(super) fn push(&mut self, path: &Path, prefix: &str, e: Episode) -> Result<()> {
        let key = |k: &str| format!("{prefix}{k}");
        let n = e.act.len() / e.act_dim.max(1);
        let obs_rows = e.obs.len() / e.obs_dim.max(1);
        if obs_rows != n + 1 {
            return Err(key_err(
                path,
                &key("observations"),
                format!("has {obs_rows} rows; expected {} (one more than `actions`, which has {n})", n + 1),
            ));
        }
        for (k, len) in [("rewards", e.rew.len()), ("terminations", e.term.len()), ("truncations", e.trunc.len())] {
            if len != n {
                return Err(key_err(path, &key(k), format!("has {len} rows; expected {n} like `actions`")));
            }
        }
        check_finite(path, &key("observations"), &e.obs, e.obs_dim, 0)?;
        check_finite(path, &key("actions"), &e.act, e.act_dim, 0)?;
        check_finite(path, &key("rewards"), &e.rew, 1, 0)?;
        match &self.writer {
            None => {
                self.dims = (e.obs_dim, e.act_dim);
                self.writer = Some(TransitionWriter::create(self.output, self.meta, e.obs_dim, e.act_dim, self.opts)?);
            }
            Some(_) if (e.obs_dim, e.act_dim) != self.dims => {
                return Err(key_err(
                    path,
                    &key("observations"),
                    format!(
                        "widths obs {} / act {} differ from the first episode's {} / {}",
                        e.obs_dim, e.act_dim, self.dims.0, self.dims.1
                    ),
                ));
            }
            Some(_) => {}
        }
        let (od, ad) = self.dims;
        let mut t = Transitions::with_capacity(od, ad, n);
        for i in 0..n {
            t.push_dataset_row(DatasetRow {
                obs: &e.obs[i * od..(i + 1) * od],
                action: &e.act[i * ad..(i + 1) * ad],
                reward: e.rew[i],
                next_obs: &e.obs[(i + 1) * od..(i + 2) * od],
                terminal: e.term[i],
                timeout: e.trunc[i],
                episode: e.id,
                step: i as u32,
            });
        }
        for (k, p) in t.parent.iter_mut().enumerate() {
            *p = self.rows + k as u64;
        }
        self.rows += n as u64;
        self.episodes += 1;
        self.writer.as_mut().expect("created above").write(&t)
    }

    /// Finishes the file; returns (rows, episodes, obs_dim, act_dim).
    pub(super) fn finish(self, path: &Path) -> Result<(u64, u64, usize, usize)> {
        let Some(w) = self.writer else {
            return Err(Error::Dataset { path: path.to_path_buf(), message: "no episodes; expected at least one".into() });
        };
        w.finish()?;
        Ok((self.rows, self.episodes, self.dims.0, self.dims.1))
    }
}
