//! The report's charts of one learner: its interval estimates, its
//! probabilities of improvement and its performance profiles, each as PNG
//! and SVG.

use std::path::Path;

use super::model::{slug, Aggregate, LearnerReport};
use super::stats::Estimate;
use crate::error::Result;
use crate::plot::{interval_panels, profile_chart, IntervalPanel, Profile};

/// The methods' chart labels: without the learner's name, "alone" for the
/// learner alone, and without the settings where the augmenter alone
/// tells the methods apart (the tables give them in full).
fn short_labels(learner: &str, labels: &[String]) -> Vec<String> {
    let strip = |l: &str| -> (String, String) {
        let rest = l.strip_prefix(learner).unwrap_or(l).trim_start_matches('+');
        let (head, tail) = rest.split_once(" (").map_or((rest, ""), |(h, t)| (h, t));
        let head = if head.is_empty() { "alone" } else { head };
        (head.to_string(), if tail.is_empty() { String::new() } else { format!(" ({tail}") })
    };
    let parts: Vec<(String, String)> = labels.iter().map(|l| strip(l)).collect();
    parts.iter().map(|(h, t)| if parts.iter().filter(|(h2, _)| h2 == h).count() > 1 { format!("{h}{t}") } else { h.clone() }).collect()
}

/// Writes `intervals_`, `improvement_` and `profiles_<learner>.{png,svg}` into `out`.
pub fn write_charts(out: &Path, l: &LearnerReport) -> Result<()> {
    let name = slug(&l.learner);
    let tasks = format!("{} tasks", l.tasks.len());
    let labels = short_labels(&l.label, &l.aggregates.iter().map(|a| a.method.clone()).collect::<Vec<_>>());
    let short = |full: &str| l.aggregates.iter().position(|a| a.method == full).map_or(full.to_string(), |i| labels[i].clone());
    let metric = |title: &str, pick: fn(&Aggregate) -> Estimate| -> IntervalPanel {
        (title.to_string(), l.aggregates.iter().map(|a| (short(&a.method), pick(a).lo, pick(a).point, pick(a).hi)).collect())
    };
    let panels = vec![
        metric("IQM", |a| a.iqm),
        metric("mean", |a| a.mean),
        metric("median", |a| a.median),
        metric("optimality gap", |a| a.optimality_gap),
    ];
    let improvement: Vec<IntervalPanel> = vec![(
        "P(X > Y)".to_string(),
        l.improvements
            .iter()
            .map(|i| (format!("{} > {}", short(&i.x), short(&i.y)), i.probability.lo, i.probability.point, i.probability.hi))
            .collect(),
    )];
    let profiles: Vec<Profile> =
        l.profiles.iter().map(|(m, est)| (short(m), l.taus.iter().zip(est).map(|(&t, e)| (t, e.lo, e.point, e.hi)).collect())).collect();
    for ext in ["png", "svg"] {
        let title = format!("{}: normalised final score over {tasks}, 95% stratified bootstrap intervals", l.label);
        interval_panels(&out.join(format!("intervals_{name}.{ext}")), &title, &panels)?;
        if !l.improvements.is_empty() {
            let title = format!("{}: probability of improvement over {tasks}", l.label);
            interval_panels(&out.join(format!("improvement_{name}.{ext}")), &title, &improvement)?;
        }
        let title = format!("{}: performance profiles over {tasks}", l.label);
        profile_chart(&out.join(format!("profiles_{name}.{ext}")), &title, "normalised score τ", &profiles)?;
    }
    Ok(())
}
