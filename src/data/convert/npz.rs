//! NumPy `.npz` archives with the D4RL keys.

use super::*;

/// One `.npy` array, decoded.
pub(super) struct Npy {
    pub shape: Vec<usize>,
    pub descr: String,
    pub data: Vec<u8>,
}

fn parse_npy(path: &Path, key: &str, bytes: Vec<u8>) -> Result<Npy> {
    let bad = |m: &str| key_err(path, key, format!("not a valid .npy array: {m}"));
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("bad magic"));
    }
    let major = bytes[6];
    let (hlen, hstart) = if major == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        if bytes.len() < 12 {
            return Err(bad("short header"));
        }
        (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
    };
    let header =
        std::str::from_utf8(bytes.get(hstart..hstart + hlen).ok_or_else(|| bad("short header"))?).map_err(|_| bad("header is not text"))?;
    let field = |name: &str| -> Option<&str> {
        let i = header.find(&format!("'{name}'"))?;
        Some(header[i + name.len() + 2..].trim_start().trim_start_matches(':').trim_start())
    };
    let descr =
        field("descr").and_then(|s| s.strip_prefix('\'')).and_then(|s| s.split('\'').next()).ok_or_else(|| bad("no descr"))?.to_string();
    if field("fortran_order").is_some_and(|s| s.starts_with("True")) {
        return Err(bad("Fortran-ordered arrays are not supported; save with C order"));
    }
    let shape_txt = field("shape").and_then(|s| s.strip_prefix('(')).and_then(|s| s.split(')').next()).ok_or_else(|| bad("no shape"))?;
    let shape: Vec<usize> = shape_txt
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| bad("bad shape")))
        .collect::<Result<_>>()?;
    let data = bytes[hstart + hlen..].to_vec();
    let elem = descr_size(&descr).ok_or_else(|| key_err(path, key, format!("dtype {descr:?} is not supported")))?;
    let expected = shape.iter().product::<usize>() * elem;
    if data.len() < expected {
        return Err(bad(&format!("{} data bytes, expected {expected}", data.len())));
    }
    Ok(Npy { shape, descr, data })
}

fn descr_size(d: &str) -> Option<usize> {
    let t = d.trim_start_matches(['<', '>', '|', '=']);
    let n: usize = t.get(1..)?.parse().ok()?;
    matches!(t.as_bytes().first(), Some(b'f' | b'i' | b'u' | b'b')).then_some(n)
}

impl Npy {
    fn rows(&self) -> usize {
        self.shape.first().copied().unwrap_or(0)
    }
    fn width(&self) -> usize {
        self.shape.get(1).copied().unwrap_or(1)
    }
    fn floats(&self, path: &Path, key: &str, start: usize, end: usize) -> Result<Vec<f32>> {
        let w = self.width();
        let (a, b) = (start * w, end * w);
        let v: Vec<f32> = match self.descr.as_str() {
            "<f4" | "=f4" => self.data[a * 4..b * 4].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            "<f8" | "=f8" => {
                self.data[a * 8..b * 8].chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32).collect()
            }
            other => return Err(key_err(path, key, format!("dtype {other:?}; expected float32 or float64 (little-endian)"))),
        };
        check_finite(path, key, &v, w, start)?;
        Ok(v)
    }
    fn bools(&self, path: &Path, key: &str) -> Result<Vec<bool>> {
        let size = descr_size(&self.descr).unwrap_or(1);
        let n = self.shape.iter().product::<usize>();
        match self.descr.trim_start_matches(['<', '|', '=']).as_bytes().first() {
            Some(b'b' | b'i' | b'u') => Ok((0..n).map(|i| self.data[i * size..(i + 1) * size].iter().any(|&x| x != 0)).collect()),
            Some(b'f') => Ok((0..n).map(|i| self.data[i * size..(i + 1) * size].iter().any(|&x| x != 0 && x != 0x80)).collect()),
            _ => Err(key_err(path, key, format!("dtype {:?}; expected booleans", self.descr))),
        }
    }
}

pub(super) struct NpzSource {
    path: PathBuf,
    obs: Npy,
    next_obs: Option<Npy>,
    action: Npy,
    reward: Npy,
    terminal: Vec<bool>,
    timeout: Vec<bool>,
}

impl NpzSource {
    pub(super) fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let mut zip = zip::ZipArchive::new(file)
            .map_err(|e| Error::Dataset { path: path.to_path_buf(), message: format!("not a readable .npz archive: {e}") })?;
        let mut arrays: BTreeMap<String, Npy> = BTreeMap::new();
        for i in 0..zip.len() {
            let mut entry =
                zip.by_index(i).map_err(|e| Error::Dataset { path: path.to_path_buf(), message: format!("corrupt .npz archive: {e}") })?;
            let name = entry.name().trim_end_matches(".npy").to_string();
            if !["observations", "next_observations", "actions", "rewards", "terminals", "timeouts"].contains(&name.as_str()) {
                continue;
            }
            let mut bytes = Vec::new();
            entry.read_to_end(&mut bytes).map_err(|e| key_err(path, &name, format!("cannot decompress: {e}")))?;
            arrays.insert(name.clone(), parse_npy(path, &name, bytes)?);
        }
        let mut take = |k: &str| arrays.remove(k).ok_or_else(|| key_err(path, k, "missing; expected an array with this key"));
        let obs = take("observations")?;
        let action = take("actions")?;
        let reward = take("rewards")?;
        let terminals = take("terminals")?;
        let timeouts = take("timeouts")?;
        let next_obs = arrays.remove("next_observations");
        let n = obs.rows();
        for (k, a) in [
            ("actions", Some(&action)),
            ("rewards", Some(&reward)),
            ("terminals", Some(&terminals)),
            ("timeouts", Some(&timeouts)),
            ("next_observations", next_obs.as_ref()),
        ] {
            if let Some(a) = a {
                if a.rows() != n {
                    return Err(key_err(path, k, format!("has {} rows; expected {n} like `observations`", a.rows())));
                }
            }
        }
        for (k, a) in [("observations", &obs), ("actions", &action), ("rewards", &reward)] {
            if !a.descr.contains('f') {
                return Err(key_err(path, k, format!("dtype {:?}; expected float32 or float64", a.descr)));
            }
        }
        if let Some(no) = &next_obs {
            if no.width() != obs.width() {
                return Err(key_err(
                    path,
                    "next_observations",
                    format!("width {} differs from `observations` width {}; expected equal widths", no.width(), obs.width()),
                ));
            }
        }
        if n == 0 {
            return Err(Error::Dataset {
                path: path.to_path_buf(),
                message: "the dataset is empty; expected at least one transition".into(),
            });
        }
        let terminal = terminals.bools(path, "terminals")?;
        let timeout = timeouts.bools(path, "timeouts")?;
        Ok(NpzSource { path: path.to_path_buf(), obs, next_obs, action, reward, terminal, timeout })
    }
}

impl RowSource for NpzSource {
    fn rows(&self) -> usize {
        self.obs.rows()
    }
    fn obs_dim(&self) -> usize {
        self.obs.width()
    }
    fn act_dim(&self) -> usize {
        self.action.width()
    }
    fn has_next_obs(&self) -> bool {
        self.next_obs.is_some()
    }
    fn read(&mut self, start: usize, end: usize) -> Result<Chunk> {
        let p = &self.path;
        Ok(Chunk {
            obs: self.obs.floats(p, "observations", start, end)?,
            next_obs: match &self.next_obs {
                Some(a) => Some(a.floats(p, "next_observations", start, end)?),
                None => None,
            },
            action: self.action.floats(p, "actions", start, end)?,
            reward: self.reward.floats(p, "rewards", start, end)?,
            terminal: self.terminal[start..end].to_vec(),
            timeout: self.timeout[start..end].to_vec(),
            episode: None,
            step: None,
        })
    }
    fn read_obs(&mut self, start: usize, end: usize) -> Result<Vec<f32>> {
        self.obs.floats(&self.path, "observations", start, end)
    }
}
