//! Evaluator stage: scores actors in the environment (one set of K
//! environments, a single bridge child for Gymnasium ids, for the whole run).
//!
//! - receives: evaluation requests (an actor, its normaliser and step) from
//!   the learner;
//! - sends: one [`EvalPoint`] per request to the metrics sink;
//! - checkpoints: passes the barrier on to the metrics sink behind every
//!   earlier evaluation.
//!
//! Every evaluation uses the same episode seeds, so points differ only by
//! the actor.

use crossbeam_channel::{Receiver, Sender};

use crate::data::schema::DatasetMeta;
use crate::eval;
use crate::pipeline::control::{Control, Stage, StageResult};
use crate::pipeline::messages::EvalPoint;
use crate::pipeline::messages::{EvalMsg, MetricEvent};

/// Scores each actor the learner sends in the environment.
pub struct Evaluator {
    pub env_name: String,
    /// Interpreter for a Gymnasium environment (`[eval] python`).
    pub python: Option<String>,
    pub episodes: usize,
    /// Seed of the first episode.
    pub seed: u64,
    /// Reference scores for the normalised score.
    pub meta: DatasetMeta,
    pub eval_rx: Receiver<EvalMsg>,
    pub metric_tx: Sender<MetricEvent>,
}

impl Stage for Evaluator {
    const NAME: &'static str = "evaluator";
    type Output = ();

    fn run(self, ctl: &Control) -> StageResult<()> {
        // Made at the first request and kept: one bridge child per run.
        let mut envs: Option<Box<dyn crate::env::VecEnv>> = None;
        while let Some(msg) = ctl.recv(&self.eval_rx)? {
            let req = match msg {
                EvalMsg::Eval(req) => req,
                EvalMsg::Barrier(reply) => {
                    ctl.send(&self.metric_tx, MetricEvent::Barrier(reply))?;
                    continue;
                }
            };
            let envs = match &mut envs {
                Some(e) => e,
                None => envs.insert(crate::env::make_vec(&self.env_name, self.episodes, self.python.as_deref())?),
            };
            let r = eval::evaluate_in(envs.as_mut(), &req.policy, &req.normalizer, self.seed, &self.meta)?;
            if let Some(s) = r.normalized_score {
                ctl.set_score(s);
            }
            let point =
                EvalPoint { step: req.step, mean_return: r.mean_return, std_return: r.std_return, normalized_score: r.normalized_score };
            ctl.send(&self.metric_tx, MetricEvent::Eval(point))?;
        }
        Ok(())
    }
}
