//! The whole pipeline's learner rate with augmentation off and on.

use std::path::Path;

use super::row::{row, BenchRow};
use crate::error::Result;
use crate::pipeline::config::PipelineConfig;
use crate::pipeline::{self, RunOptions};

/// The whole pipeline on the shipped dataset, augmentation off then on.
pub(super) fn pipeline_rows(quick: bool, scratch: &Path, dataset: &Path, rows: &mut Vec<BenchRow>) -> Result<()> {
    let mut rates = Vec::new();
    // The every-batch schedule waits for T = 100 passes over every learner
    // batch, so it runs fewer steps.
    for (method, schedule, steps) in [
        ("none", "async", if quick { 300 } else { 2000 }),
        ("uada", "async", if quick { 300 } else { 2000 }),
        ("uada", "every_batch", if quick { 20 } else { 100 }),
    ] {
        let text = format!(
            "name = \"bench-{method}-{schedule}\"\n[dataset]\npath = \"{}\"\n[augment]\nmethod = \"{method}\"\nschedule = \"{schedule}\"\n[learner]\nsteps = {steps}\n[eval]\nevery = 0\nepisodes = 5\n",
            dataset.display(),
        );
        let cfg = PipelineConfig::from_toml(&text, Path::new("bench.toml"))?;
        // the `uada augment` rows read the async run's checkpoint from `pipeline-uada`
        let dir = if schedule == "async" { format!("pipeline-{method}") } else { format!("pipeline-{method}-{schedule}") };
        let s = pipeline::run(&cfg, &RunOptions { out: Some(scratch.join(dir)), ..RunOptions::default() })?;
        let label = if method == "none" {
            "pipeline learner, augmentation none".to_string()
        } else {
            format!("pipeline learner, augmentation uada, schedule {schedule}")
        };
        let mut r = row(label, s.updates_per_s, "steps/s");
        r.note = format!(
            "{:.1} augmented records per learner step ({:.0}/s); learner waited {:.2}% on its batches, {:.1}% on augmentation",
            s.augmented_per_step,
            s.augmented_per_s,
            100.0 * s.learner_wait_fraction,
            100.0 * s.augment_wait_fraction
        );
        rates.push(s.updates_per_s);
        rows.push(r);
    }
    let mut r = row("pipeline learner rate, uada async / off", rates[1] / rates[0], "ratio");
    r.note = "same run".into();
    rows.push(r);
    let mut r = row("pipeline learner rate, uada every_batch / off", rates[2] / rates[0], "ratio");
    r.note = "same run; every-batch T = 100 costs two target critics' passes over 25,600 rows per step".into();
    rows.push(r);

    Ok(())
}
