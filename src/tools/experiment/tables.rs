//! The tables of `results.md` (final and best scores, stability, UADA
//! against the baselines, what each augmenter did, the published scores
//! beside ours), from the finished cells' summaries.

use std::fmt::Write as _;

use super::grid::{Cell, Experiment, ResultRow};
use super::spec::Published;
use crate::pipeline::RunSummary;
use crate::tools::labels::column_label;

pub(super) fn fmt_opt(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.1}")).unwrap_or_else(|| "-".into())
}

pub(super) fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
    (m, s)
}

/// What a table column or a curve stands for: learner, augmenter and the
/// swept values (seeds are averaged over).
pub(super) type Variant = (String, String, Vec<(String, String)>);

pub(super) fn variant(c: &Cell) -> Variant {
    (c.learner.clone(), c.augmenter.clone(), c.sweep.clone())
}

/// [`column_label`] with the swept values, by the last part of their keys.
pub fn variant_label(v: &Variant) -> String {
    let base = column_label(&v.0, &v.1);
    if v.2.is_empty() {
        return base;
    }
    let vals: Vec<String> = v.2.iter().map(|(k, x)| format!("{}={x}", k.rsplit('.').next().unwrap_or(k))).collect();
    format!("{base} ({})", vals.join(", "))
}

pub(super) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The variants and datasets of the cells `keep` picks, in spec order:
/// the columns and rows of every table.
pub(super) fn layout(exp: &Experiment, keep: impl Fn(&Cell) -> bool) -> (Vec<Variant>, Vec<String>) {
    let mut columns: Vec<Variant> = Vec::new();
    let mut datasets: Vec<String> = Vec::new();
    for c in exp.cells.iter().filter(|c| keep(c)) {
        let key = variant(c);
        if !columns.contains(&key) {
            columns.push(key);
        }
        if !datasets.contains(&c.dataset) {
            datasets.push(c.dataset.clone());
        }
    }
    (columns, datasets)
}

/// Columns beyond which [`markdown_table`] puts the variants in rows.
const WIDE: usize = 5;

/// The markdown table of one score over the grid: rows datasets, columns
/// learner+augmenter(+swept values) in spec order, best mean per dataset in
/// bold; with more than [`WIDE`] variants (a sweep) the other way round,
/// a row per variant and a column per dataset.
pub fn markdown_table(exp: &Experiment, rows: &[ResultRow], score: impl Fn(&RunSummary) -> Option<f64>) -> String {
    markdown_table_by(exp, rows, score, false)
}

/// The std of a run's last five normalised evaluations (fewer where it has fewer).
pub(super) fn last_five_std(s: &RunSummary) -> Option<f64> {
    let v: Vec<f64> = s.evals.iter().filter_map(|e| e.normalized_score).collect();
    let tail = &v[v.len().saturating_sub(5)..];
    (!tail.is_empty()).then(|| mean_std(tail).1)
}

/// [`markdown_table`], with the smallest mean in bold where `lower_is_better`.
pub(super) fn markdown_table_by(
    exp: &Experiment,
    rows: &[ResultRow],
    score: impl Fn(&RunSummary) -> Option<f64>,
    lower_is_better: bool,
) -> String {
    let (columns, datasets) = layout(exp, |_| true);
    // text[dataset][variant]
    let mut text: Vec<Vec<String>> = Vec::new();
    for d in &datasets {
        let stats: Vec<Option<(f64, f64, usize)>> = columns
            .iter()
            .map(|col| {
                let v: Vec<f64> =
                    rows.iter().filter(|r| &r.cell.dataset == d && &variant(&r.cell) == col).filter_map(|r| score(&r.summary)).collect();
                (!v.is_empty()).then(|| {
                    let (m, s) = mean_std(&v);
                    (m, s, v.len())
                })
            })
            .collect();
        let means = stats.iter().flatten().map(|s| s.0);
        let best = if lower_is_better { means.fold(f64::MAX, f64::min) } else { means.fold(f64::MIN, f64::max) };
        let text_row = columns
            .iter()
            .zip(&stats)
            .map(|(col, s)| match s {
                Some((m, sd, n)) => {
                    let cell = format!("{m:.1} ± {sd:.1}");
                    // a partly finished grid says how many seeds a mean covers
                    let all_seeds = exp
                        .cells
                        .iter()
                        .filter(|c| &c.dataset == d && &variant(c) == col)
                        .map(|c| c.seed)
                        .collect::<std::collections::BTreeSet<_>>()
                        .len();
                    let seeds = if *n < all_seeds { format!(" ({n} seed{})", if *n == 1 { "" } else { "s" }) } else { String::new() };
                    if *m == best {
                        format!("**{cell}**{seeds}")
                    } else {
                        format!("{cell}{seeds}")
                    }
                }
                None => "–".to_string(),
            })
            .collect();
        text.push(text_row);
    }
    let line = |first: &str, rest: &mut dyn Iterator<Item = String>| {
        let mut l = format!("| {first} |");
        for x in rest {
            let _ = write!(l, " {x} |");
        }
        l.push('\n');
        l
    };
    let rule = |n: usize| format!("|---|{}\n", "---|".repeat(n));
    let mut out = String::new();
    if columns.len() <= WIDE {
        out.push_str(&line("dataset", &mut columns.iter().map(variant_label)));
        out.push_str(&rule(columns.len()));
        for (d, row) in datasets.iter().zip(&text) {
            out.push_str(&line(d, &mut row.iter().cloned()));
        }
    } else {
        out.push_str(&line("column", &mut datasets.iter().cloned()));
        out.push_str(&rule(datasets.len()));
        for (j, v) in columns.iter().enumerate() {
            out.push_str(&line(&variant_label(v), &mut text.iter().map(|row| row[j].clone())));
        }
    }
    out
}

/// The `## Augmentation` section of `results.md`: per dataset and
/// augmenting column, what the augmenter did (means over seeds of each
/// run's medians, from its counts of every record): the TD target's
/// variance, ε, the step length ‖δ‖ in normalised state units, the
/// effective λ, records per learner step, and the augmented share of the
/// store at the end (the expected augmented share of a learner batch, the
/// store being sampled uniformly). A median in the lowest count (below
/// 3.2e-10) prints as 0. Var prints as – for the S4RL columns: they do not
/// compute it (their records carry Var 0). Empty when no cell augmented.
pub fn augmentation_table(exp: &Experiment, rows: &[ResultRow]) -> String {
    let (columns, datasets) = layout(exp, |c| c.augmenter != "none");
    let mut out = String::from(
        "\n## Augmentation\n\nMeans over the finished seeds of each run's medians over all its augmented records (read from half-decade counts, so each within a factor of √10): Var of the TD target (return units²), ε, the step length ‖δ‖ = ‖T(s) − s‖ in normalised state units; λ_eff (the λ in force at the end); records made per learner step; the augmented share of the store at the end, which is the expected augmented share of a learner batch. S4RL does not compute Var (–).\n\n| dataset | column | seeds | Var | ε | ‖δ‖ | λ_eff | records / step | augmented share |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut any = false;
    for d in &datasets {
        for v in &columns {
            let runs: Vec<&RunSummary> =
                rows.iter().filter(|r| &r.cell.dataset == d && &variant(&r.cell) == v).map(|r| &r.summary).collect();
            if runs.is_empty() {
                continue;
            }
            any = true;
            let avg = |f: &dyn Fn(&RunSummary) -> Option<f64>| {
                let v: Vec<f64> = runs.iter().filter_map(|s| f(s)).collect();
                (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            };
            let floor = crate::pipeline::resume::LogHist::first_edge();
            let sci = |x: Option<f64>| match x {
                Some(x) if x <= floor => "0".to_string(),
                Some(x) => format!("{x:.2e}"),
                None => "–".into(),
            };
            let var = if v.1 == "uada" { avg(&|s| s.var_hist.quantile(0.5)) } else { None };
            let eps = avg(&|s| s.eps_hist.quantile(0.5));
            let delta = avg(&|s| s.delta_hist.quantile(0.5));
            let lambda = avg(&|s| s.effective_lambda);
            let per_step = avg(&|s| Some(s.augmented_per_step)).unwrap_or(0.0);
            let share = avg(&|s| Some(s.augmented_held as f64 / (s.originals + s.augmented_held).max(1) as f64)).unwrap_or(0.0);
            let _ = writeln!(
                out,
                "| {d} | {} | {} | {} | {} | {} | {} | {per_step:.1} | {:.1}% |",
                variant_label(v),
                runs.len(),
                sci(var),
                sci(eps),
                sci(delta),
                sci(lambda),
                share * 100.0
            );
        }
    }
    if any {
        out
    } else {
        String::new()
    }
}

/// The final scores of the column without augmentation that `v` is
/// compared with: the same learner with the same swept values, else
/// unswept (an `[[extra]]` sweep of UADA alone).
fn baseline_finals(rows: &[ResultRow], dataset: &str, v: &Variant) -> Vec<(f64, u64)> {
    let same = finals(rows, dataset, &(v.0.clone(), "none".to_string(), v.2.clone()));
    if same.is_empty() {
        finals(rows, dataset, &(v.0.clone(), "none".to_string(), Vec::new()))
    } else {
        same
    }
}

/// How two sets of final scores compare: the difference of means and
/// whether it exceeds the seed spread (the sum of the two standard
/// deviations, i.e. the mean ± std bands do not overlap).
fn verdict(a: &[(f64, u64)], b: &[(f64, u64)]) -> (f64, &'static str) {
    let (ma, sa) = mean_std(&a.iter().map(|x| x.0).collect::<Vec<_>>());
    let (mb, sb) = mean_std(&b.iter().map(|x| x.0).collect::<Vec<_>>());
    let d = ma - mb;
    let word = if a.len() < 2 || b.len() < 2 {
        "too few seeds"
    } else if d > sa + sb {
        "better, beyond the seed spread"
    } else if d < -(sa + sb) {
        "worse, beyond the seed spread"
    } else {
        "within the seed spread"
    };
    (d, word)
}

/// The `## UADA against the baselines` section of `results.md`: per
/// dataset and UADA column, the difference from the best S4RL column of
/// the same learner (by mean final score), from the learner without
/// augmentation and from the dropout-matched control (the learner without
/// augmentation whose critics train with the UADA column's dropout, a
/// `learner.dropout` sweep of `none`), each with its verdict
/// ([`verdict`]). The control says how much of UADA's difference from the
/// plain learner is the dropout its MC passes need. Empty without UADA
/// cells.
pub fn comparison_table(exp: &Experiment, rows: &[ResultRow]) -> String {
    let (columns, datasets) = layout(exp, |_| true);
    let show = |v: &[(f64, u64)]| {
        let (m, s) = mean_std(&v.iter().map(|x| x.0).collect::<Vec<_>>());
        format!("{m:.1} ± {s:.1} ({})", v.len())
    };
    let mut out = String::from(
        "\n## UADA against the baselines\n\nFinal scores, mean ± std (seeds). Δ: UADA's mean minus the other's; beyond the seed spread when |Δ| exceeds the sum of the two standard deviations (the ± std bands do not overlap). The dropout control is the learner without augmentation with UADA's critic dropout.\n\n| dataset | column | UADA | best S4RL | Δ | | no augmentation | Δ | | dropout control | Δ | |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut any = false;
    for d in &datasets {
        for v in columns.iter().filter(|v| v.1 == "uada") {
            let ours = finals(rows, d, v);
            if ours.is_empty() {
                continue;
            }
            any = true;
            let best = columns
                .iter()
                .filter(|c| c.0 == v.0 && (c.1 == "gaussian" || c.1 == "adversarial"))
                .map(|c| (c, finals(rows, d, c)))
                .filter(|(_, f)| !f.is_empty())
                .max_by(|a, b| {
                    mean_std(&a.1.iter().map(|x| x.0).collect::<Vec<_>>())
                        .0
                        .total_cmp(&mean_std(&b.1.iter().map(|x| x.0).collect::<Vec<_>>()).0)
                });
            let (s4rl, s4rl_d, s4rl_w) = match &best {
                Some((c, f)) => {
                    let (dd, w) = verdict(&ours, f);
                    (format!("{}: {}", variant_label(c), show(f)), format!("{dd:+.1}"), w.to_string())
                }
                None => ("–".into(), "–".into(), String::new()),
            };
            let against = |other: &[(f64, u64)]| -> (String, String, String) {
                if other.is_empty() {
                    ("–".into(), "–".into(), String::new())
                } else {
                    let (dd, w) = verdict(&ours, other);
                    (show(other), format!("{dd:+.1}"), w.to_string())
                }
            };
            let (none, none_d, none_w) = against(&baseline_finals(rows, d, v));
            let (ctl, ctl_d, ctl_w) = match dropout_control(exp, &columns, d, v) {
                Some(c) => {
                    let (shown, dd, w) = against(&finals(rows, d, c));
                    (format!("{}: {shown}", variant_label(c)), dd, w)
                }
                None => ("–".into(), "–".into(), String::new()),
            };
            let _ = writeln!(
                out,
                "| {d} | {} | {} | {s4rl} | {s4rl_d} | {s4rl_w} | {none} | {none_d} | {none_w} | {ctl} | {ctl_d} | {ctl_w} |",
                variant_label(v),
                show(&ours)
            );
        }
    }
    if any {
        out
    } else {
        String::new()
    }
}

/// The critics' dropout in force in `v`'s cells on `dataset`.
fn dropout_of(exp: &Experiment, dataset: &str, v: &Variant) -> Option<f64> {
    exp.cells.iter().find(|c| c.dataset == dataset && &variant(c) == v).map(|c| c.config.learner.dropout())
}

/// UADA column `v`'s dropout-matched control on `dataset`: a column of the
/// same learner without augmentation that sweeps `learner.dropout` and
/// trains its critics with the dropout `v`'s do (which is above 0).
fn dropout_control<'a>(exp: &Experiment, columns: &'a [Variant], dataset: &str, v: &Variant) -> Option<&'a Variant> {
    let want = dropout_of(exp, dataset, v).filter(|p| *p > 0.0)?;
    columns.iter().find(|c| {
        c.0 == v.0 && c.1 == "none" && c.2.iter().any(|(k, _)| k == "learner.dropout") && dropout_of(exp, dataset, c) == Some(want)
    })
}

/// Final scores of one dataset's finished cells of one variant.
pub(super) fn finals(rows: &[ResultRow], dataset: &str, v: &Variant) -> Vec<(f64, u64)> {
    rows.iter()
        .filter(|r| r.cell.dataset == dataset && &variant(&r.cell) == v)
        .filter_map(|r| r.summary.final_score.map(|f| (f, r.summary.steps)))
        .collect()
}

/// The `[published]` section of `results.md`: each published score beside
/// ours, and both as differences from their column without augmentation.
pub fn published_table(exp: &Experiment, p: &Published, rows: &[ResultRow]) -> String {
    let (columns, datasets) = layout(exp, |_| true);
    let mut out = format!(
        "\n## Beside the published scores\n\nPublished: {}. Ours: final score, mean ± std over seeds (seeds × learner steps). Δ: the column minus the same learner without augmentation (ours with the same swept values).\n\n| dataset | column | ours | published | ours Δ | published Δ |\n|---|---|---|---|---|---|\n",
        p.source
    );
    let stat = |v: &[(f64, u64)]| {
        let (m, s) = mean_std(&v.iter().map(|x| x.0).collect::<Vec<_>>());
        (m, s)
    };
    // in the grid's order
    for (d, scores) in datasets.iter().filter_map(|d| p.scores.get(d).map(|s| (d, s))) {
        for v in &columns {
            let label = column_label(&v.0, &v.1);
            let Some(&published) = scores.get(&label) else { continue };
            // swept columns only when the grid has no column of the label as the base sets it
            if !v.2.is_empty() && columns.iter().any(|c| c.0 == v.0 && c.1 == v.1 && c.2.is_empty()) {
                continue;
            }
            let ours = finals(rows, d, v);
            let base_label = column_label(&v.0, "none");
            let published_base = scores.get(&base_label).copied();
            let base = baseline_finals(rows, d, v);
            let ours_text = if ours.is_empty() {
                "–".to_string()
            } else {
                let (m, s) = stat(&ours);
                let steps: std::collections::BTreeSet<u64> = ours.iter().map(|x| x.1).collect();
                let steps: Vec<String> = steps.iter().map(|s| s.to_string()).collect();
                format!("{m:.1} ± {s:.1} ({} × {})", ours.len(), steps.join("/"))
            };
            let ours_delta = if ours.is_empty() || base.is_empty() || v.1 == "none" {
                "–".to_string()
            } else {
                format!("{:+.1}", stat(&ours).0 - stat(&base).0)
            };
            let published_delta = match published_base {
                Some(b) if v.1 != "none" => format!("{:+.1}", published - b),
                _ => "–".to_string(),
            };
            let _ = writeln!(out, "| {d} | {} | {ours_text} | {published:.1} | {ours_delta} | {published_delta} |", variant_label(v));
        }
    }
    out
}
