//! The peers' figures run beside ours: the Python reference scripts
//! (embedded in the binary, so `uada bench --reference` runs from any
//! directory), and the rows that compare against them.

use std::path::Path;

use super::row::{row, BenchRow};

/// `benches/reference/torch_ref.py`: every PyTorch (and d3rlpy) variant.
const TORCH_REF: &str = include_str!("../../../benches/reference/torch_ref.py");
/// `benches/reference/arrow_read.py`: pyarrow into numpy.
const ARROW_READ: &str = include_str!("../../../benches/reference/arrow_read.py");

/// Runs an embedded script under `py` (`python -c SCRIPT ARGS…`) and parses
/// what it prints as JSON (`None` when it fails or prints no JSON).
fn run_script(py: &Path, script: &str, args: &[&std::ffi::OsStr]) -> Option<serde_json::Value> {
    let out = std::process::Command::new(py).arg("-c").arg(script).args(args).output().ok()?;
    serde_json::from_slice(&out.stdout).ok()
}

/// The JSON of `torch_ref.py PART` under `py` (`None` when the script
/// fails or torch is missing).
pub(super) fn reference_part(py: &Path, part: &str) -> Option<serde_json::Value> {
    run_script(py, TORCH_REF, &[part.as_ref()])
}

/// `arrow_read.py FILE` under `py`: pyarrow's rows/s on the file.
pub(super) fn pyarrow_read_rate(py: &Path, file: &Path) -> Option<f64> {
    run_script(py, ARROW_READ, &[file.as_os_str()])?.get("rows_per_s")?.as_f64()
}

/// A reference figure: the rate of its fastest variant, and that variant.
#[derive(Debug, Clone)]
pub(super) struct RefFigure {
    pub rate: f64,
    pub variant: String,
}

pub(super) fn ref_figure(v: &serde_json::Value, key: &str) -> Option<RefFigure> {
    Some(RefFigure { rate: v.get(key)?.get("best")?.as_f64()?, variant: v[key]["variant"].as_str().unwrap_or("").to_string() })
}

/// Our figure with the reference's run just before and just after it.
pub(super) struct Beside {
    pub stage: String,
    pub ours: f64,
    pub unit: &'static str,
    /// Who the reference is ("PyTorch", "d3rlpy").
    pub peer: &'static str,
    pub before: RefFigure,
    pub after: RefFigure,
    /// The ratio the throughput issue asks for, if it names one.
    pub target: Option<f64>,
}

/// What one comparison is against: reference `part`'s figure `key`, from
/// `peer`, for our row `stage` in `unit`, with the target ratio if one is set.
pub(super) struct Compare<'a> {
    pub part: &'a str,
    pub key: &'a str,
    pub peer: &'static str,
    pub stage: &'a str,
    pub unit: &'static str,
    pub target: Option<f64>,
}

/// The reference interpreter (none: no comparisons) and the comparisons made.
pub(super) struct Peers<'a> {
    pub reference: Option<&'a Path>,
    pub done: Vec<Beside>,
}

impl Peers<'_> {
    /// Runs the reference, then `ours`, then the reference again; records
    /// the comparison when both reference runs gave a figure. Returns ours.
    pub(super) fn beside(&mut self, c: Compare<'_>, ours: impl FnOnce() -> f64) -> f64 {
        let figure = || self.reference.and_then(|py| reference_part(py, c.part)).and_then(|v| ref_figure(&v, c.key));
        let before = figure();
        let value = ours();
        if let Some(before) = before {
            if let Some(after) = figure() {
                let (stage, unit, peer, target) = (c.stage.to_string(), c.unit, c.peer, c.target);
                self.done.push(Beside { stage, ours: value, unit, peer, before, after, target });
            }
        }
        value
    }
}

/// The reference rows and the ratio rows of every comparison. The ratio
/// is against the better of the reference's two runs, so a slow spell on a
/// shared machine can only count against us.
pub(super) fn beside_rows(cpus: usize, beside: Vec<Beside>, rows: &mut Vec<BenchRow>) {
    for b in beside {
        let better = if b.after.rate > b.before.rate { &b.after } else { &b.before };
        let mut r = row(format!("{} {}, {cpus} threads, beside ours", b.peer, b.stage), better.rate, b.unit);
        r.note =
            format!("fastest way: {}; better of {:.1} just before and {:.1} just after ours", better.variant, b.before.rate, b.after.rate);
        rows.push(r);
        let mut r = row(format!("{} ({cpus} threads) / {}", b.stage, b.peer), b.ours / better.rate, "ratio");
        r.note = match b.target {
            Some(t) => format!("same run; target ≥ {t}"),
            None => "same run".into(),
        };
        rows.push(r);
    }
}
