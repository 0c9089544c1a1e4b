//! Metrics sink: writes `metrics.jsonl` (and, with `[output] tensorboard`,
//! the same scalars as TensorBoard events).
//!
//! - receives: `train` lines from the learner and evaluation points from
//!   the evaluator;
//! - sends: at a checkpoint barrier, every line written so far (the
//!   checkpoint's `metrics.jsonl`) to the barrier's reply channel;
//! - finishes: returns the file under its temporary name (committed only
//!   when the whole run succeeds) and every evaluation point.
//!
//! A resumed run starts from the checkpoint's lines.

use std::io::Write;
use std::path::PathBuf;

use crossbeam_channel::Receiver;

use crate::data::io::{write_error, TempPath};
use crate::error::Error;
use crate::pipeline::control::{Control, Stage, StageResult};
use crate::pipeline::messages::EvalPoint;
use crate::pipeline::messages::MetricEvent;

/// Writes `metrics.jsonl` and collects the evaluation points.
pub struct MetricsSink {
    pub path: PathBuf,
    /// Lines of the checkpoint a resumed run continues from.
    pub earlier: String,
    pub metric_rx: Receiver<MetricEvent>,
    /// The TensorBoard folder, when events are written.
    pub tensorboard: Option<PathBuf>,
}

impl Stage for MetricsSink {
    const NAME: &'static str = "metrics";
    type Output = (TempPath, Vec<EvalPoint>, Option<crate::pipeline::tensorboard::EventFile>);

    fn run(self, ctl: &Control) -> StageResult<Self::Output> {
        let path = &self.path;
        let tmp = TempPath::new(path);
        let file = std::fs::File::create(tmp.path()).map_err(|e| Error::io(path, e))?;
        let mut w = std::io::BufWriter::new(file);
        let mut evals = earlier_evals(&self.earlier);
        // A failed write (a full disk) names the bytes it needed and how
        // many the file already had.
        let failed = |e: std::io::Error, needed: usize, before: usize| write_error(path, &e.to_string(), needed as u64, before as u64);
        w.write_all(self.earlier.as_bytes()).map_err(|e| failed(e, self.earlier.len(), 0))?;
        let mut tb = match &self.tensorboard {
            Some(dir) => {
                let mut w = crate::pipeline::tensorboard::EventWriter::create(dir)?;
                for l in self.earlier.lines().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()) {
                    w.line(&l)?;
                }
                Some(w)
            }
            None => None,
        };
        let mut content = self.earlier;
        while let Some(ev) = ctl.recv(&self.metric_rx)? {
            let line = match ev {
                MetricEvent::Train(v) => v,
                MetricEvent::Eval(p) => {
                    evals.push(p);
                    serde_json::json!({
                        "kind": "eval",
                        "step": p.step,
                        "mean_return": p.mean_return,
                        "std_return": p.std_return,
                        "normalized_score": p.normalized_score,
                    })
                }
                MetricEvent::Barrier(reply) => {
                    ctl.send(&reply, content.clone())?;
                    continue;
                }
            };
            if let Some(w) = &mut tb {
                w.line(&line)?;
            }
            let text = format!("{line}\n");
            w.write_all(text.as_bytes()).map_err(|e| failed(e, text.len(), content.len()))?;
            content.push_str(&text);
        }
        let buffered = w.buffer().len();
        w.flush().map_err(|e| failed(e, buffered, content.len() - buffered))?;
        let tb = tb.map(|w| w.finish()).transpose()?;
        Ok((tmp, evals, tb))
    }
}

/// The evaluation points recorded in earlier metrics lines.
fn earlier_evals(text: &str) -> Vec<EvalPoint> {
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["kind"] == "eval")
        .filter_map(|v| {
            Some(EvalPoint {
                step: v["step"].as_u64()?,
                mean_return: v["mean_return"].as_f64()?,
                std_return: v["std_return"].as_f64()?,
                normalized_score: v["normalized_score"].as_f64(),
            })
        })
        .collect()
}
