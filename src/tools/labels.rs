//! The names results tables give their columns: a learner with an
//! augmenter, as the paper names them (`TD3+BC+UADA`). `uada experiment`
//! writes them and `uada report` reads them back.

use crate::learner::Algo;

/// The column label of a learner + augmenter pair, as the paper names them.
pub fn column_label(learner: &str, augmenter: &str) -> String {
    let l = Algo::from_name(learner).map_or(learner, |a| crate::learner::kind(a).label());
    match augmenter {
        "none" => l.to_string(),
        "uada" => format!("{l}+UADA"),
        "gaussian" => format!("{l}+S4RL-N"),
        "adversarial" => format!("{l}+S4RL-Adv"),
        other => format!("{l}+{other}"),
    }
}
