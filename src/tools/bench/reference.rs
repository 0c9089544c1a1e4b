//! The peers' figures run beside ours: the Python reference scripts
//! (embedded in the binary, so `uada bench --reference` runs from any
//! directory), and the rows that compare against them.

use std::path::Path;

use super::row::{row, BenchRow};

/// `benches/reference/torch_ref.py`: every PyTorch (and d3rlpy) variant.
const TORCH_REF: &str = include_str!("../../../benches/reference/torch_ref.py");
/// `benches/reference/jax_ref.py`: every jitted JAX variant.
const JAX_REF: &str = include_str!("../../../benches/reference/jax_ref.py");
/// `benches/reference/arrow_read.py`: pyarrow into numpy.
const ARROW_READ: &str = include_str!("../../../benches/reference/arrow_read.py");

/// How a reference script runs: on all the cores it may use, or on
/// `threads` of them (`UADA_REF_THREADS`), and every variant of its part or
/// only `variant` (`UADA_REF_VARIANT`).
#[derive(Debug, Clone, Default)]
pub(super) struct RunOn {
    pub threads: Option<usize>,
    pub variant: Option<String>,
}

/// Runs an embedded script under `py` (`python -c SCRIPT ARGS…`) and parses
/// what it prints as JSON (`None` when it fails or prints no JSON).
fn run_script(py: &Path, script: &str, args: &[&std::ffi::OsStr], on: &RunOn) -> Option<serde_json::Value> {
    let mut cmd = std::process::Command::new(py);
    cmd.arg("-c").arg(script).args(args);
    if let Some(n) = on.threads {
        cmd.env("UADA_REF_THREADS", n.to_string());
    }
    if let Some(v) = &on.variant {
        cmd.env("UADA_REF_VARIANT", v);
    }
    let out = cmd.output().ok()?;
    serde_json::from_slice(&out.stdout).ok()
}

/// The JSON of `torch_ref.py PART` under `py` (`None` when the script
/// fails or torch is missing).
pub(super) fn reference_part(py: &Path, part: &str, on: &RunOn) -> Option<serde_json::Value> {
    run_script(py, TORCH_REF, &[part.as_ref()], on)
}

/// The JSON of `jax_ref.py PART` under `py` (`None` when the script fails
/// or jax / optax is missing).
pub(super) fn jax_part(py: &Path, part: &str, on: &RunOn) -> Option<serde_json::Value> {
    run_script(py, JAX_REF, &[part.as_ref()], on)
}

/// `arrow_read.py FILE` under `py`: pyarrow's rows/s on the file.
pub(super) fn pyarrow_read_rate(py: &Path, file: &Path) -> Option<f64> {
    run_script(py, ARROW_READ, &[file.as_os_str()], &RunOn::default())?.get("rows_per_s")?.as_f64()
}

/// A reference figure: the rate of its fastest variant, that variant, and
/// every variant the script timed (`{name: rate or "failed: why"}`).
#[derive(Debug, Clone)]
pub(super) struct RefFigure {
    pub rate: f64,
    pub variant: String,
    pub variants: serde_json::Value,
}

pub(super) fn ref_figure(v: &serde_json::Value, key: &str) -> Option<RefFigure> {
    let part = v.get(key)?;
    Some(RefFigure {
        rate: part.get("best")?.as_f64()?,
        variant: part["variant"].as_str().unwrap_or("").to_string(),
        variants: part.get("variants").cloned().unwrap_or(serde_json::Value::Null),
    })
}

/// One peer's figure, run just before and just after ours.
pub(super) struct PeerFigure {
    /// Who ("PyTorch", "d3rlpy", "JAX").
    pub peer: &'static str,
    pub before: RefFigure,
    pub after: RefFigure,
    /// The ratio against this peer that an issue asks for, if any.
    pub target: Option<f64>,
}

impl PeerFigure {
    /// The better of the two runs: a slow spell on a shared machine can
    /// only count against us.
    fn better(&self) -> &RefFigure {
        if self.after.rate > self.before.rate {
            &self.after
        } else {
            &self.before
        }
    }
}

/// Our figure with the peers' runs just before and just after it.
pub(super) struct Beside {
    pub stage: String,
    /// Threads ours and the peers ran on.
    pub threads: usize,
    pub ours: f64,
    pub unit: &'static str,
    pub peers: Vec<PeerFigure>,
    /// The ratio against the best peer of any framework that the speed
    /// issue asks for, if it names one.
    pub best_target: Option<f64>,
}

/// What one comparison is against: reference `part`'s figure `key`, from
/// `peer` (torch_ref.py), and with `jax` the same part and key of
/// jax_ref.py, for our row `stage` in `unit`, with the target ratios.
pub(super) struct Compare<'a> {
    pub part: &'a str,
    pub key: &'a str,
    pub peer: &'static str,
    pub stage: &'a str,
    pub unit: &'static str,
    /// Target against `peer`.
    pub target: Option<f64>,
    /// Whether jax_ref.py has this workload.
    pub jax: bool,
    /// Target against the best peer (PyTorch or JAX).
    pub best_target: Option<f64>,
}

/// The reference interpreters (none: no comparisons) and the comparisons made.
pub(super) struct Peers<'a> {
    /// The cores the all-thread rows use.
    pub cpus: usize,
    /// Runs torch_ref.py.
    pub reference: Option<&'a Path>,
    /// Runs jax_ref.py.
    pub jax: Option<&'a Path>,
    pub done: Vec<Beside>,
}

impl Peers<'_> {
    /// Runs the references, then `ours`, then the references again;
    /// records the comparison with every peer whose two runs gave a
    /// figure. Returns ours.
    pub(super) fn beside(&mut self, c: Compare<'_>, ours: impl FnOnce() -> f64) -> f64 {
        let cpus = self.cpus;
        self.beside_on(cpus, c, ours)
    }

    /// [`Peers::beside`] for our figure on one thread: each peer runs on
    /// one core, timing only the variant that was fastest in its all-thread
    /// run of the same stage (every variant when that run is not there).
    /// The targets are the all-thread rows'; these carry none.
    pub(super) fn beside_one_thread(&mut self, c: Compare<'_>, ours: impl FnOnce() -> f64) -> f64 {
        self.beside_on(1, Compare { target: None, best_target: None, ..c }, ours)
    }

    /// The all-thread run's fastest variant of `peer` for `stage`.
    fn all_thread_variant(&self, stage: &str, peer: &str) -> Option<String> {
        let b = self.done.iter().find(|b| b.stage == stage && b.threads == self.cpus)?;
        b.peers.iter().find(|p| p.peer == peer).map(|p| p.better().variant.clone())
    }

    fn beside_on(&mut self, threads: usize, c: Compare<'_>, ours: impl FnOnce() -> f64) -> f64 {
        let on = |peer: &str| {
            if threads == self.cpus {
                RunOn::default()
            } else {
                RunOn { threads: Some(threads), variant: self.all_thread_variant(c.stage, peer) }
            }
        };
        let (torch_on, jax_on) = (on(c.peer), on("JAX"));
        let torch = || self.reference.and_then(|py| reference_part(py, c.part, &torch_on)).and_then(|v| ref_figure(&v, c.key));
        let jax = || if c.jax { self.jax.and_then(|py| jax_part(py, c.part, &jax_on)).and_then(|v| ref_figure(&v, c.key)) } else { None };
        let (torch_before, jax_before) = (torch(), jax());
        let value = ours();
        let (torch_after, jax_after) = (torch(), jax());
        let mut peers = Vec::new();
        if let (Some(before), Some(after)) = (torch_before, torch_after) {
            peers.push(PeerFigure { peer: c.peer, before, after, target: c.target });
        }
        if let (Some(before), Some(after)) = (jax_before, jax_after) {
            peers.push(PeerFigure { peer: "JAX", before, after, target: None });
        }
        if !peers.is_empty() {
            self.done.push(Beside { stage: c.stage.to_string(), threads, ours: value, unit: c.unit, peers, best_target: c.best_target });
        }
        value
    }
}

impl Peers<'_> {
    /// [`Peers::beside`] against jax_ref.py alone (a workload torch_ref.py
    /// does not have).
    pub(super) fn beside_jax_only(&mut self, c: Compare<'_>, ours: impl FnOnce() -> f64) -> f64 {
        let torch = self.reference.take();
        let v = self.beside(c, ours);
        self.reference = torch;
        v
    }
}

/// "1 thread", "2 threads".
fn threads_label(n: usize) -> String {
    if n == 1 {
        "1 thread".into()
    } else {
        format!("{n} threads")
    }
}

/// The reference rows and the ratio rows of every comparison: one pair per
/// peer, then the ratio against the best of them (left out where a lone
/// peer with no best-peer target, d3rlpy's rows, would only repeat its own
/// ratio under another name); then, for each peer timed on all threads and
/// on one, what its second core buys.
pub(super) fn beside_rows(beside: Vec<Beside>, rows: &mut Vec<BenchRow>) {
    let note = |t: Option<f64>| match t {
        Some(t) => format!("same run; target ≥ {t}"),
        None => "same run".into(),
    };
    for b in &beside {
        let cpus = threads_label(b.threads);
        for p in &b.peers {
            let better = p.better();
            let mut r = row(format!("{} {}, {cpus}, beside ours", p.peer, b.stage), better.rate, b.unit);
            r.note = format!(
                "fastest way: {}; better of {:.1} just before and {:.1} just after ours",
                better.variant, p.before.rate, p.after.rate
            );
            r.variants = Some(serde_json::json!({"before": p.before.variants, "after": p.after.variants}));
            rows.push(r);
            let mut r = row(format!("{} ({cpus}) / {}", b.stage, p.peer), b.ours / better.rate, "ratio");
            r.note = note(p.target);
            rows.push(r);
        }
        // One peer and no target of its own: the ratio row above says it all.
        if b.peers.len() == 1 && b.best_target.is_none() {
            continue;
        }
        if let Some(best) = b.peers.iter().max_by(|x, y| x.better().rate.total_cmp(&y.better().rate)) {
            let mut r = row(format!("{} ({cpus}) / best peer", b.stage), b.ours / best.better().rate, "ratio");
            r.note = format!("{}; best peer {} ({})", note(b.best_target), best.peer, best.better().variant);
            rows.push(r);
        }
    }
    scaling_rows(&beside, rows);
}

/// `PEER STAGE, N threads / 1 thread` for every peer timed both ways.
fn scaling_rows(beside: &[Beside], rows: &mut Vec<BenchRow>) {
    for one in beside.iter().filter(|b| b.threads == 1) {
        let Some(all) = beside.iter().find(|b| b.stage == one.stage && b.threads > 1) else { continue };
        for p1 in &one.peers {
            let Some(pn) = all.peers.iter().find(|p| p.peer == p1.peer) else { continue };
            let label = format!("{} {}, {} / 1 thread", p1.peer, one.stage, threads_label(all.threads));
            let mut r = row(label, pn.better().rate / p1.better().rate, "ratio");
            r.note = format!("same run: what the second core buys it ({} on 1 thread)", p1.better().variant);
            rows.push(r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn beside(stage: &str, threads: usize, ours: f64, peers: Vec<PeerFigure>, best_target: Option<f64>) -> Beside {
        Beside { stage: stage.into(), threads, ours, unit: "updates/s", peers, best_target }
    }

    fn peer(peer: &'static str, before: f64, after: f64) -> PeerFigure {
        let fig = |rate: f64| RefFigure { rate, variant: "v".into(), variants: serde_json::json!({"v": rate, "w": "failed: why"}) };
        PeerFigure { peer, before: fig(before), after: fig(after), target: None }
    }

    /// Each peer's ratio uses the better of its two runs; the best-peer row
    /// follows where there is a choice of peers or a target for it, and a
    /// lone peer without one (d3rlpy) gets no second row repeating its ratio.
    #[test]
    fn ratios_use_the_better_run_and_a_lone_peer_gets_no_best_peer_row() {
        let both = beside("iql update", 2, 240.0, vec![peer("PyTorch", 90.0, 96.0), peer("JAX", 150.0, 120.0)], Some(1.3));
        let lone = beside("iql update", 2, 240.0, vec![peer("d3rlpy", 40.0, 48.0)], None);
        let mut rows = Vec::new();
        beside_rows(vec![both, lone], &mut rows);
        let value = |stage: &str| rows.iter().filter(|r| r.stage == stage).map(|r| r.value).collect::<Vec<_>>();
        assert_eq!(value("iql update (2 threads) / PyTorch"), [2.5]);
        assert_eq!(value("iql update (2 threads) / JAX"), [1.6]);
        assert_eq!(value("iql update (2 threads) / d3rlpy"), [5.0]);
        assert_eq!(value("iql update (2 threads) / best peer"), [1.6], "one best-peer row, against JAX");
        assert_eq!(rows.len(), 2 * 3 + 1);
        let jax = rows.iter().find(|r| r.stage == "JAX iql update, 2 threads, beside ours").expect("JAX row");
        let v = jax.variants.as_ref().expect("every variant of both runs in the JSON");
        assert_eq!((v["before"]["v"].as_f64(), v["after"]["v"].as_f64()), (Some(150.0), Some(120.0)));
        assert_eq!(v["after"]["w"], "failed: why", "a failed variant is kept with its reason");
        assert!(rows.iter().filter(|r| r.unit == "ratio").all(|r| r.variants.is_none()), "ratio rows carry no variants");
    }

    /// A stage timed on 2 threads and on 1 gets 1-thread ratio rows and,
    /// for each peer timed both ways, what its second core buys; a peer
    /// timed only on all threads gets no scaling row.
    #[test]
    fn one_thread_rows_carry_their_own_label_and_each_peer_gets_its_scaling() {
        let all = beside("awac update", 2, 120.0, vec![peer("PyTorch", 60.0, 50.0), peer("JAX", 100.0, 90.0)], Some(1.5));
        let one = beside("awac update", 1, 64.0, vec![peer("JAX", 40.0, 50.0)], None);
        let mut rows = Vec::new();
        beside_rows(vec![all, one], &mut rows);
        let value = |stage: &str| rows.iter().filter(|r| r.stage == stage).map(|r| r.value).collect::<Vec<_>>();
        assert_eq!(value("JAX awac update, 1 thread, beside ours"), [50.0]);
        assert_eq!(value("awac update (1 thread) / JAX"), [1.28]);
        assert_eq!(value("awac update (2 threads) / best peer"), [1.2]);
        assert_eq!(value("JAX awac update, 2 threads / 1 thread"), [2.0]);
        assert!(value("PyTorch awac update, 2 threads / 1 thread").is_empty(), "PyTorch ran on all threads only");
    }
}
