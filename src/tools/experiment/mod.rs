//! `uada experiment SPEC.toml`: a grid of datasets × learners × augmenters ×
//! seeds, each cell a pipeline run, summarised as the paper's table.
//!
//! A spec names a base pipeline file and the grid:
//!
//! ```toml
//! name = "pendulum-grid"
//! base = "../quickstart.toml"        # relative to the spec file
//! datasets = ["data/pendulum-medium-v0.parquet"]   # relative to the working directory
//! learners = ["td3bc", "cql"]
//! augmenters = ["none", "gaussian", "adversarial", "uada"]
//! seeds = [0, 1, 2]
//! jobs = 1                           # cells run at once (--jobs overrides)
//! [overrides.learner]                # merged into every cell's pipeline
//! steps = 10000
//! [learner_overrides.cql]            # merged into [learner] of CQL cells
//! hidden = [64, 64]
//! [augment_overrides.uada]           # merged into [augment] of UADA cells
//! lambda = 1e-4
//! [sweep]                            # every cell once per combination,
//! "augment.lambda" = [1e-4, 1e-3]    # set after the overrides
//! "augment.schedule" = ["async", "every_batch"]
//! [[beside]]                         # the same columns in other grids
//! label = "50k steps"                # their column's heading
//! results = ["results/hopper-grid"]  # relative to the working directory
//! [published]                        # scores from a paper, shown beside ours
//! source = "UADA paper, Table 2 (D4RL hopper-*-v2, 1M steps)"
//! [published.scores.hopper-medium-v0]   # a dataset of the grid (file stem)
//! "TD3+BC" = 29.0                    # a column label of the grid
//! "TD3+BC+UADA" = 32.5
//! ```
//!
//! Every cell's pipeline is built and validated, and every dataset opened,
//! before the first cell runs. Each cell runs in `OUT/cells/<id>/` and
//! keeps its resolved pipeline as `cell.toml`; a cell whose `summary.json`
//! exists and whose `cell.toml` matches is finished and is not rerun, so an
//! interrupted experiment resumes where it stopped (a changed cell is rerun).
//! A failing cell stops the experiment with its id; finished cells stay.
//! A signal (the CLI installs [`crate::pipeline::signal`]'s handler) stops
//! the running cells at a checkpoint and starts no more; an interrupted
//! cell is not finished and resumes from that checkpoint.
//!
//! A swept cell's id ends in `__<last key part>=<value>` per swept key.
//!
//! Beyond one machine: `uada experiment SPEC --list` numbers the cells (in
//! the order the grid expands, which a spec fixes), `--cell I` runs the
//! I-th alone (a finished one is left as it is) and rewrites the tables
//! from every finished cell, and `--max-cells 0` only rewrites the tables,
//! so a Slurm array (`#SBATCH --array=0-N`, one cell per task) runs a grid
//! into the same folder the local runner fills.
//!
//! Outputs in `OUT/`: `results.csv` (one row per run, a column per swept
//! key), `results.md` (mean ± std over seeds per dataset and
//! learner+augmenter+swept values, best per dataset in bold, for the final and
//! the best score; then each UADA column against the best S4RL column, the
//! learner without augmentation and the dropout-matched control (that
//! learner with UADA's critic dropout, where the grid has one), with a
//! verdict on the seed spread,
//! and per augmenting column what the augmenter did), `curves_<dataset>.png`
//! (normalised score against step, mean and ±std band over seeds),
//! `sweep_<key>_<dataset>.png` (final score against each swept value of a
//! key that takes two or more values on that dataset, mean ± std over
//! seeds, one line per setting of the other axes; a dataset that runs one
//! value, such as a best setting carried over from another dataset's
//! sweep, has none), `steps_<dataset>.png` (each augmenting column's
//! final score against its median step length ‖δ‖, S4RL and UADA side by
//! side, beside the learners without augmentation) and, when UADA cells ran, `uada_<dataset>.png` (the
//! distributions of Var and of the step length ‖δ‖).
//!
//! `[[extra]]` adds grids to the same tables (see [`ExtraGrid`]), such as
//! a UADA sweep on one dataset beside the main grid's baselines:
//!
//! ```toml
//! [[extra]]
//! datasets = ["data/mujoco/hopper-medium-v0.parquet"]
//! augmenters = ["uada"]
//! [extra.sweep]
//! "augment.lambda" = [1e-4, 1e-3]
//! "augment.mc_samples" = [20]      # one value: set and labelled, not plotted
//! ```
//!
//! With `[[beside]]`, `results.md` has a table per entry of each column's
//! final score here and in the other grids' `results.csv` (the same
//! dataset, learner, augmenter and swept values; each grid keeps its own
//! base pipeline), with the difference of the means: the paper-length grid
//! stands beside the 50k-step grids it reruns this way.
//!
//! With `[published]`, `results.md` ends with a table of each published
//! score beside ours (final score, seeds and learner steps behind it) and
//! each column's difference from the column without augmentation, ours
//! and published: published scores come from other data and budgets, so
//! the differences between augmenters are what compares. A swept column
//! is compared under its base label (one row per setting) when the grid
//! has no column of that label with the base pipeline's settings.

mod beside;
mod grid;
mod plots;
mod results;
mod runner;
mod spec;
mod tables;
mod watch;

pub use crate::tools::labels::column_label;
pub use grid::{Cell, Experiment, ExperimentReport, ResultRow};
pub use plots::{hist_samples, uada_samples};
pub use runner::{finished, run, run_cells, run_in_cell_folder, CellRun};
pub use spec::{Beside, ExperimentSpec, ExtraGrid, Published, AUGMENTER_NAMES};
pub use tables::{augmentation_table, comparison_table, markdown_table, published_table, variant_label};
