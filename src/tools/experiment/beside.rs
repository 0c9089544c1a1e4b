//! The `[[beside]]` section of `results.md`: each column of this grid
//! beside the same column (dataset, learner, augmenter and swept values)
//! in other grids' `results.csv`, such as the grids that the paper-length
//! grid reruns at 20 times their training length.

use std::fmt::Write as _;

use super::grid::{Experiment, ResultRow};
use super::spec::Beside;
use super::tables::{finals, layout, mean_std, variant_label};
use crate::error::Result;
use crate::tools::report::{load_scores, Run};

/// One `[[beside]]` table: per dataset and column of this grid that either
/// side has finished runs of, the final score here and there (mean ± std,
/// runs) and the difference of the means.
pub fn beside_table(exp: &Experiment, b: &Beside, rows: &[ResultRow]) -> Result<String> {
    let theirs: Vec<Run> = load_scores(&b.results)?;
    let (columns, datasets) = layout(exp, |_| true);
    let steps: std::collections::BTreeSet<u64> = exp.cells.iter().map(|c| c.config.learner.steps).collect();
    let steps: Vec<String> = steps.iter().map(|s| s.to_string()).collect();
    let folders: Vec<String> = b.results.iter().map(|p| format!("`{}`", p.display())).collect();
    let mut out = format!(
        "\n## Beside {label}\n\nFinal score, mean ± std (runs), here ({steps} learner steps) and in the same column of {folders} ({label}): \
         the same dataset, learner, augmenter and swept values, each grid with its own base pipeline. Δ: here minus there.\n\n\
         | dataset | column | here | {label} | Δ |\n|---|---|---|---|---|\n",
        label = b.label,
        steps = steps.join("/"),
        folders = folders.join(", "),
    );
    let text = |v: &[f64]| {
        if v.is_empty() {
            return "–".to_string();
        }
        let (m, s) = mean_std(v);
        format!("{m:.1} ± {s:.1} ({})", v.len())
    };
    for d in &datasets {
        for v in &columns {
            let here: Vec<f64> = finals(rows, d, v).into_iter().map(|x| x.0).collect();
            let there: Vec<f64> =
                theirs.iter().filter(|r| &r.dataset == d && r.method.is_column(&v.0, &v.1, &v.2)).map(|r| r.final_score).collect();
            if there.is_empty() {
                continue;
            }
            let delta = if here.is_empty() { "–".to_string() } else { format!("{:+.1}", mean_std(&here).0 - mean_std(&there).0) };
            let _ = writeln!(out, "| {d} | {} | {} | {} | {delta} |", variant_label(v), text(&here), text(&there));
        }
    }
    Ok(out)
}
