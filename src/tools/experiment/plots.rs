//! The experiment's plots: learning curves per dataset, the final score
//! against each swept value and against each augmenting column's step
//! length, and the UADA records' distributions of Var and of the step
//! length ‖δ‖.

use super::tables::{mean_std, variant, variant_label, Variant};
use crate::plot::Band;
use std::collections::BTreeMap;
use std::path::Path;

use super::grid::{swept_keys, Cell, Experiment, ResultRow};
use crate::data::schema::Transitions;
use crate::error::Result;
use crate::pipeline::RunSummary;
use crate::replay::Normalizer;

/// The learning curves per dataset (`curves_<dataset>.png`), the score
/// against each swept key, the score against the step length, and for
/// UADA cells the distributions of Var and ‖δ‖ (`uada_<dataset>.png`).
pub(super) fn write_plots(exp: &Experiment, rows: &[ResultRow]) -> Result<()> {
    let mut datasets: Vec<String> = Vec::new();
    for c in &exp.cells {
        if !datasets.contains(&c.dataset) {
            datasets.push(c.dataset.clone());
        }
    }
    // One colour per column label for the whole experiment, in the grid's order.
    let mut colours = Colours::default();
    for c in &exp.cells {
        colours.of(&variant_label(&variant(c)));
    }
    for d in &datasets {
        curve_plot(exp, rows, d, &mut colours)?;
    }
    for key in &swept_keys(exp) {
        sweep_plots(exp, rows, key, &datasets, &mut colours)?;
    }
    for d in &datasets {
        step_plot(exp, rows, d, &mut colours)?;
    }
    for d in &datasets {
        uada_plot(exp, rows, d, &mut colours)?;
    }
    Ok(())
}

/// The colour index of each label, shared by every figure of an experiment.
#[derive(Default)]
struct Colours(Vec<String>);

impl Colours {
    /// `label`'s index (a new label gets the next one); a flat band's
    /// `"… (note)"` label takes its column's colour.
    fn of(&mut self, label: &str) -> usize {
        let key = label.strip_suffix(" (not swept)").or_else(|| label.strip_suffix(" (no augmentation)")).unwrap_or(label);
        match self.0.iter().position(|l| l == key) {
            Some(i) => i,
            None => {
                self.0.push(key.to_string());
                self.0.len() - 1
            }
        }
    }
}

/// `series` (label, augmenter, points) as panels of at most six lines:
/// one panel when they fit, else one per augmenter with the columns
/// without augmentation in every panel.
fn faceted(series: &[(String, String, Band)], colours: &mut Colours, what: &str) -> Vec<crate::plot::Panel> {
    let groups = crate::plot::facet(series, |s| s.1.clone(), |s| s.1 == "none");
    groups
        .into_iter()
        .map(|(g, members)| crate::plot::Panel {
            title: if g.is_empty() { String::new() } else { format!("{g} {what}") },
            lines: members
                .iter()
                .map(|&i| crate::plot::Line { label: series[i].0.clone(), colour: colours.of(&series[i].0), points: series[i].2.clone() })
                .collect(),
        })
        .collect()
}

/// The learning curves of dataset `d` (`curves_<d>.png`), one band per
/// column, faceted by augmenter when there are more than six.
fn curve_plot(exp: &Experiment, rows: &[ResultRow], d: &str, colours: &mut Colours) -> Result<()> {
    let mut series: Vec<(String, String, Band)> = Vec::new();
    let mut keys: Vec<Variant> = Vec::new();
    for r in rows.iter().filter(|r| r.cell.dataset == d) {
        let k = variant(&r.cell);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for key in &keys {
        let runs: Vec<&RunSummary> = rows.iter().filter(|r| r.cell.dataset == d && &variant(&r.cell) == key).map(|r| &r.summary).collect();
        let mut by_step: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
        for s in &runs {
            for p in &s.evals {
                if let Some(v) = p.normalized_score {
                    by_step.entry(p.step).or_default().push(v);
                }
            }
        }
        let pts = by_step
            .into_iter()
            .map(|(step, v)| {
                let (m, sd) = mean_std(&v);
                (step as f64, m, sd)
            })
            .collect();
        series.push((variant_label(key), key.1.clone(), pts));
    }
    if series.is_empty() {
        return Ok(());
    }
    let f = crate::plot::Facets {
        title: format!("{d}: normalised score (0 = random, 100 = expert), mean ± std over seeds"),
        x_label: "learner step (updates)".into(),
        y_label: "normalised score".into(),
        x_log: false,
        panels: faceted(&series, colours, "against no augmentation"),
    };
    crate::plot::facet_chart(&exp.out.join(format!("curves_{d}.png")), &f)?;
    Ok(())
}

/// Score against swept key `key`, per dataset, one line per variant of
/// the other axes (numbers on a log axis when they span a factor of 10
/// or more, anything else by position), beside the same learners'
/// unswept columns as flat bands (`sweep_<key>_<dataset>.png`).
fn sweep_plots(exp: &Experiment, rows: &[ResultRow], key: &String, datasets: &[String], colours: &mut Colours) -> Result<()> {
    // the variant of a cell on the other axes
    let others_of = |c: &Cell| {
        let mut v = variant(c);
        v.2.retain(|(k, _)| k != key);
        v
    };
    let mut values: Vec<String> = Vec::new();
    for c in &exp.cells {
        if let Some(v) = c.swept(key) {
            if !values.iter().any(|x| x == v) {
                values.push(v.to_string());
            }
        }
    }
    if values.len() < 2 {
        // a key set to one value (a label, such as T for a sweep) has no curve
        return Ok(());
    }
    let nums: Option<Vec<f64>> = values.iter().map(|v| v.parse::<f64>().ok()).collect();
    let log = nums.as_ref().is_some_and(|n| {
        let (lo, hi) = n.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        lo > 0.0 && hi / lo >= 10.0
    });
    let x_of = |v: &str| -> f64 {
        let i = values.iter().position(|x| x == v).unwrap_or(0);
        match &nums {
            Some(n) => n[i],
            None => i as f64,
        }
    };
    let short = key.rsplit('.').next().unwrap_or(key);
    for d in datasets {
        // a dataset that runs only one of the values (a best setting
        // carried over from another dataset's sweep) has no curve either
        let mut here: Vec<&str> = exp.cells.iter().filter(|c| &c.dataset == d).filter_map(|c| c.swept(key)).collect();
        here.sort_unstable();
        here.dedup();
        if here.len() < 2 {
            continue;
        }
        let mut lines: Vec<(String, String, Band)> = Vec::new();
        let mut others: Vec<Variant> = Vec::new();
        for c in exp.cells.iter().filter(|c| &c.dataset == d && c.swept(key).is_some()) {
            let v = others_of(c);
            if !others.contains(&v) {
                others.push(v);
            }
        }
        for o in &others {
            let mut pts = Vec::new();
            for val in &values {
                let scores: Vec<f64> = rows
                    .iter()
                    .filter(|r| &r.cell.dataset == d && r.cell.swept(key) == Some(val.as_str()))
                    .filter(|r| &others_of(&r.cell) == o)
                    .filter_map(|r| r.summary.final_score)
                    .collect();
                if !scores.is_empty() {
                    let (m, sd) = mean_std(&scores);
                    pts.push((x_of(val), m, sd));
                }
            }
            if !pts.is_empty() {
                lines.push((variant_label(o), o.1.clone(), pts));
            }
        }
        if lines.is_empty() {
            continue;
        }
        // the same learners' columns without a sweep (the baselines),
        // as flat mean ± std bands across the swept range
        let (x0, x1) = values.iter().map(|v| x_of(v)).fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
        let unswept = |c: &Cell| c.sweep.is_empty() && others.iter().any(|o| o.0 == c.learner);
        lines.extend(flat_bands(rows, d, unswept, "not swept", (x0, x1)));
        let x_label = match (&nums, log) {
            (Some(_), true) => format!("{key} (log scale)"),
            (Some(_), false) => key.clone(),
            (None, _) => format!("{key}: {}", values.iter().enumerate().map(|(i, v)| format!("{i} = {v}")).collect::<Vec<_>>().join(", ")),
        };
        let f = crate::plot::Facets {
            title: format!("{d}: final normalised score against {key}, mean ± std over seeds"),
            x_label,
            y_label: "final normalised score".into(),
            x_log: log,
            panels: faceted(&lines, colours, "against no augmentation"),
        };
        crate::plot::facet_chart(&exp.out.join(format!("sweep_{short}_{d}.png")), &f)?;
    }
    Ok(())
}

/// UADA's distributions of Var and of the step length ‖δ‖ on dataset `d`
/// (`uada_<d>.png`), one series per UADA column.
fn uada_plot(exp: &Experiment, rows: &[ResultRow], d: &str, colours: &mut Colours) -> Result<()> {
    let mut vars: Vec<(String, Vec<f64>)> = Vec::new();
    let mut steps: Vec<(String, Vec<f64>)> = Vec::new();
    let mut bounds: Option<crate::augment::AugmentParams> = None;
    // The λ in force in the first column's runs (the main grid's): its
    // own under an absolute λ, the mean final λ_eff under a relative one.
    let mut first_lambdas: Vec<f64> = Vec::new();
    // The cells of one dataset share its file: read it once.
    let mut originals: Option<(Transitions, Normalizer)> = None;
    for r in rows.iter().filter(|r| r.cell.dataset == d && r.cell.augmenter == "uada") {
        let label = variant_label(&variant(&r.cell));
        if originals.is_none() {
            let (orig, _) = crate::data::io::read_transitions(&r.cell.config.dataset.path)?;
            let norm = Normalizer::fit(&orig);
            originals = Some((orig, norm));
        }
        let (orig, norm) = originals.as_ref().expect("read above");
        let (mut v, mut delta) = uada_samples(orig, norm, &r.cell.dir.join("augmented.parquet"), 4000)?;
        if v.is_empty() {
            // No augmented.parquet (`write_augmented = false`): the
            // run's own counts, each bin at its centre.
            v = hist_samples(&r.summary.var_hist, 4000);
            delta = hist_samples(&r.summary.delta_hist, 4000);
        }
        bounds.get_or_insert_with(|| r.cell.config.augment.params());
        if vars.first().is_none_or(|(n, _)| n == &label) {
            let p = r.cell.config.augment.params();
            match p.lambda_mode {
                crate::augment::LambdaMode::Absolute => first_lambdas.push(p.lambda),
                crate::augment::LambdaMode::Relative => first_lambdas.extend(r.summary.effective_lambda),
            }
        }
        for (list, new) in [(&mut vars, v), (&mut steps, delta)] {
            match list.iter_mut().find(|(n, _)| n == &label) {
                Some((_, x)) => x.extend(new),
                None => list.push((label.clone(), new)),
            }
        }
    }
    let Some(p) = bounds else { return Ok(()) };
    let mut var_markers = vec![(format!("var_floor = {:.0e}", p.var_floor), p.var_floor)];
    if !first_lambdas.is_empty() {
        let lambda = first_lambdas.iter().sum::<f64>() / first_lambdas.len() as f64;
        let name = if vars.len() > 1 { format!(" in {}", vars[0].0) } else { String::new() };
        let t = lambda / p.epsilon_max;
        var_markers.push((format!("λ/ε_max = {t:.1e}{name} (ε = ε_max below)"), t));
    }
    // at most six columns a panel: a Var and a ‖δ‖ panel per six columns
    let chunks = vars.len().div_ceil(crate::plot::facets::MAX_LINES).max(1);
    let part = |k: usize| if chunks > 1 { format!(" ({}/{chunks})", k + 1) } else { String::new() };
    let titles: Vec<(String, String)> = (0..chunks)
        .map(|k| (format!("uncertainty Var of the TD target{}", part(k)), format!("step length ‖δ‖ = ‖T(s) − s‖{}", part(k))))
        .collect();
    let mut panels = Vec::new();
    for (k, (tv, td)) in titles.iter().enumerate() {
        let range = k * crate::plot::facets::MAX_LINES..((k + 1) * crate::plot::facets::MAX_LINES).min(vars.len());
        panels.push(crate::plot::Histogram {
            title: tv,
            x_label: "Var (return units², log scale)",
            series: vars[range.clone()].iter().map(|(n, v)| (n.as_str(), v.clone())).collect(),
            markers: var_markers.clone(),
            colours: vars[range.clone()].iter().map(|(n, _)| colours.of(n)).collect(),
        });
        panels.push(crate::plot::Histogram {
            title: td,
            x_label: "‖δ‖ (normalised state units, log scale)",
            series: steps[range.clone()].iter().map(|(n, v)| (n.as_str(), v.clone())).collect(),
            markers: vec![(format!("ε_max = {:.0e}", p.epsilon_max), p.epsilon_max)],
            colours: steps[range].iter().map(|(n, _)| colours.of(n)).collect(),
        });
    }
    crate::plot::histogram_panels(&exp.out.join(format!("uada_{d}.png")), &format!("{d}: UADA records (all seeds)"), &panels)?;
    Ok(())
}

/// About `max` values distributed as a [`crate::pipeline::resume::LogHist`]
/// counts them, each at its bin's centre.
pub fn hist_samples(h: &crate::pipeline::resume::LogHist, max: usize) -> Vec<f64> {
    let total = h.total();
    if total == 0 {
        return Vec::new();
    }
    let scale = (max as f64 / total as f64).min(1.0);
    let mut out = Vec::new();
    for (i, &c) in h.counts.iter().enumerate() {
        let k = (c as f64 * scale).round() as usize;
        out.extend(std::iter::repeat_n(crate::pipeline::resume::LogHist::centre(i), k));
    }
    out
}

/// Up to `max` evenly spaced records of an augmented file: their `Var`
/// and their step length `‖δ‖` in normalised state units (states divided by
/// `norm`, the originals' std, as the augmenter sees them). A record's
/// parent is an original (id < N, a row of `orig`) or an earlier augmented
/// record (id N + q, row q of the same file, which holds every augmented
/// record in arrival order).
pub fn uada_samples(orig: &Transitions, norm: &Normalizer, augmented: &Path, max: usize) -> Result<(Vec<f64>, Vec<f64>)> {
    if !augmented.exists() {
        return Ok((Vec::new(), Vec::new()));
    }
    let (aug, _) = crate::data::io::read_transitions(augmented)?;
    let n0 = orig.len() as u64;
    let stride = aug.len().div_ceil(max.max(1)).max(1);
    let (mut vars, mut deltas) = (Vec::new(), Vec::new());
    for i in (0..aug.len()).step_by(stride) {
        let p = aug.parent[i];
        let parent = if p < n0 {
            orig.obs_row(p as usize)
        } else if ((p - n0) as usize) < aug.len() {
            aug.obs_row((p - n0) as usize)
        } else {
            continue;
        };
        vars.push(aug.uncertainty[i] as f64);
        deltas.push(norm.distance(aug.obs_row(i), parent));
    }
    Ok((vars, deltas))
}

/// The columns of dataset `d`'s finished cells that `keep` picks, in the
/// order of `rows`.
fn columns_in(rows: &[ResultRow], d: &str, keep: impl Fn(&Cell) -> bool) -> Vec<Variant> {
    let mut columns: Vec<Variant> = Vec::new();
    for r in rows.iter().filter(|r| r.cell.dataset == d && keep(&r.cell)) {
        let v = variant(&r.cell);
        if !columns.contains(&v) {
            columns.push(v);
        }
    }
    columns
}

/// The final score of each column of dataset `d` whose cells `keep` picks,
/// as a flat mean ± std band from `x.0` to `x.1`, labelled with `note`: the
/// columns a line plot sets its lines against.
fn flat_bands(rows: &[ResultRow], d: &str, keep: impl Fn(&Cell) -> bool, note: &str, x: (f64, f64)) -> Vec<(String, String, Band)> {
    let columns = columns_in(rows, d, keep);
    let mut out = Vec::new();
    for v in &columns {
        let scores: Vec<f64> =
            rows.iter().filter(|r| r.cell.dataset == d && &variant(&r.cell) == v).filter_map(|r| r.summary.final_score).collect();
        if !scores.is_empty() {
            let (m, sd) = mean_std(&scores);
            out.push((format!("{} ({note})", variant_label(v)), v.1.clone(), vec![(x.0, m, sd), (x.1, m, sd)]));
        }
    }
    out
}

/// The keys that set how far an augmenter moves a state: a column's place
/// on the x axis of [`step_plot`], not a line of its own.
const STEP_KEYS: [&str; 4] = ["augment.lambda", "augment.epsilon_max", "augment.gaussian_std", "augment.adversarial_epsilon"];

/// `steps_<dataset>.png`: each augmenting column's final score (mean ± std
/// over seeds) against its median step length ‖δ‖ (the mean over seeds of
/// each run's median, log scale), one line per learner + augmenter + the
/// swept values other than the step sizes, so S4RL and UADA are set side
/// by side at the step lengths they actually took; the same learners'
/// columns without augmentation as flat bands. Drawn when the dataset has
/// augmenting columns at two or more step lengths.
fn step_plot(exp: &Experiment, rows: &[ResultRow], d: &str, colours: &mut Colours) -> Result<()> {
    let line_of = |c: &Cell| {
        let mut v = variant(c);
        v.2.retain(|(k, _)| !STEP_KEYS.contains(&k.as_str()));
        v
    };
    let floor = crate::pipeline::resume::LogHist::first_edge();
    let columns = columns_in(rows, d, |c| c.augmenter != "none");
    // (line, x = median ‖δ‖, mean, std)
    let mut points: Vec<(Variant, f64, f64, f64)> = Vec::new();
    for v in &columns {
        let runs: Vec<&ResultRow> = rows.iter().filter(|r| r.cell.dataset == d && &variant(&r.cell) == v).collect();
        let deltas: Vec<f64> = runs.iter().filter_map(|r| r.summary.delta_hist.quantile(0.5)).filter(|&x| x > floor).collect();
        let scores: Vec<f64> = runs.iter().filter_map(|r| r.summary.final_score).collect();
        if deltas.is_empty() || scores.is_empty() {
            continue;
        }
        let delta = deltas.iter().sum::<f64>() / deltas.len() as f64;
        let (m, sd) = mean_std(&scores);
        points.push((line_of(&runs[0].cell), delta, m, sd));
    }
    if points.len() < 2 {
        return Ok(());
    }
    let mut lines: Vec<(String, String, Band)> = Vec::new();
    let mut order: Vec<Variant> = Vec::new();
    for (l, ..) in &points {
        if !order.contains(l) {
            order.push(l.clone());
        }
    }
    for l in &order {
        let mut pts: Vec<(f64, f64, f64)> = points.iter().filter(|p| &p.0 == l).map(|p| (p.1, p.2, p.3)).collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        lines.push((variant_label(l), l.1.clone(), pts));
    }
    let (x0, x1) = points.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let learners: Vec<&str> = order.iter().map(|l| l.0.as_str()).collect();
    let plain = |c: &Cell| c.augmenter == "none" && learners.contains(&c.learner.as_str());
    lines.extend(flat_bands(rows, d, plain, "no augmentation", (x0, x1)));
    let f = crate::plot::Facets {
        title: format!("{d}: final score against the median step length, mean ± std over seeds"),
        x_label: "median ‖δ‖ = ‖T(s) − s‖ (normalised state units, log scale)".into(),
        y_label: "final normalised score".into(),
        x_log: true,
        panels: faceted(&lines, colours, "against no augmentation"),
    };
    crate::plot::facet_chart(&exp.out.join(format!("steps_{d}.png")), &f).map(|_| ())
}
