//! `results.csv` and `results.md`, rewritten from the finished cells each
//! time one finishes.

use std::fmt::Write as _;

use super::beside::beside_table;
use super::grid::{swept_keys, Experiment, ResultRow};
use super::tables::{augmentation_table, comparison_table, csv_field, last_five_std, markdown_table, markdown_table_by, published_table};
use crate::error::Result;

/// `results.csv` (one row per finished cell) and `results.md` (the tables).
pub(super) fn write_results(exp: &Experiment, rows: &[ResultRow]) -> Result<()> {
    // results.csv
    let swept = swept_keys(exp);
    let mut csv = String::from("dataset,learner,augmenter,seed");
    for k in &swept {
        csv.push(',');
        csv.push_str(&csv_field(k));
    }
    csv.push_str(",final_score,best_score,final_return,steps,wall_s,updates_per_s,mean_epsilon,mean_uncertainty,effective_lambda,augmented_total,augmented_per_step\n");
    let o = |v: Option<f64>| v.map(|v| format!("{v}")).unwrap_or_default();
    for r in rows {
        let s = &r.summary;
        let _ = write!(csv, "{},{},{},{}", csv_field(&r.cell.dataset), r.cell.learner, r.cell.augmenter, r.cell.seed);
        for k in &swept {
            let _ = write!(csv, ",{}", r.cell.swept(k).map(csv_field).unwrap_or_default());
        }
        let _ = writeln!(
            csv,
            ",{},{},{},{},{:.3},{:.3},{},{},{},{},{:.3}",
            o(s.final_score),
            o(s.best_score),
            o(s.final_return),
            s.steps,
            s.wall_s,
            s.updates_per_s,
            o(s.mean_epsilon),
            o(s.mean_uncertainty),
            o(s.effective_lambda),
            s.augmented_total,
            s.augmented_per_step
        );
    }
    crate::data::io::write_atomic(exp.out.join("results.csv"), csv.as_bytes())?;

    // results.md
    let seeds: std::collections::BTreeSet<u64> = exp.cells.iter().map(|c| c.seed).collect();
    // The learners' time, which a resumed cell carries over from every
    // earlier part (its `wall_s` is the last process's alone). A fold from
    // +0.0: `Sum` of no floats is -0.0, which would print as "-0 s".
    let learner_time = rows.iter().fold(0.0, |total, r| total + r.summary.learner_s);
    let mut md = format!(
        "# {}\n\nNormalised score (100 = expert, 0 = random), mean ± std over seeds {:?}; best per dataset in bold; a column without values in brackets has the base pipeline's settings (each cell's `cell.toml` has them all). {} of {} runs finished; their learners ran {:.0} s in all (every resumed part counted).\n\n## Final score\n\n",
        exp.name,
        seeds,
        rows.len(),
        exp.cells.len(),
        learner_time
    );
    md.push_str(&markdown_table(exp, rows, |s| s.final_score));
    md.push_str("\n## Best score during training\n\n");
    md.push_str(&markdown_table(exp, rows, |s| s.best_score));
    md.push_str(
        "\nColumns: S4RL-N is S4RL's Gaussian noise, S4RL-Adv its adversarial step (fixed ε); UADA is the uncertainty-aware step.\n",
    );
    md.push_str("\n## Stability\n\nPer run, the standard deviation of its last five evaluations, then its best evaluation minus its final one; mean ± std over seeds; the smallest per dataset in bold. `uada report` gives both over all tasks with intervals.\n\n### Std of the last five evaluations\n\n");
    md.push_str(&markdown_table_by(exp, rows, last_five_std, true));
    md.push_str("\n### Best minus final\n\n");
    md.push_str(&markdown_table_by(exp, rows, |s| Some(s.best_score? - s.final_score?), true));
    md.push_str(&comparison_table(exp, rows));
    md.push_str(&augmentation_table(exp, rows));
    for b in &exp.beside {
        md.push_str(&beside_table(exp, b, rows)?);
    }
    if let Some(p) = &exp.published {
        md.push_str(&published_table(exp, p, rows));
    }
    crate::data::io::write_atomic(exp.out.join("results.md"), md.as_bytes())
}
