//! Running a grid: each unfinished cell as a pipeline run on a pool of
//! `jobs` threads, finished cells kept, the tables and plots rewritten as
//! cells finish.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::grid::{Cell, Experiment, ExperimentReport, ResultRow};
use super::plots::write_plots;
use super::results::write_results;
use super::tables::fmt_opt;
use super::watch::Watch;
use std::path::Path;

use crate::error::{Error, Result};
use crate::pipeline::config::PipelineConfig;
use crate::pipeline::{self, RunOptions, RunSummary};

/// The finished summary of a cell, if its folder holds one for the same pipeline.
pub fn finished(cell: &Cell) -> Option<RunSummary> {
    let toml = std::fs::read_to_string(cell.dir.join("cell.toml")).ok()?;
    if toml != cell.toml {
        return None;
    }
    let json = std::fs::read(cell.dir.join("summary.json")).ok()?;
    let summary: RunSummary = serde_json::from_slice(&json).ok()?;
    // a run stopped by a signal wrote its summary but has steps left
    summary.interrupted_at.is_none().then_some(summary)
}

/// Runs every unfinished cell (`jobs` at a time), then writes the results.
/// The tables and plots are also rewritten from the cells finished so far
/// each time a cell finishes, so a grid that runs for hours can be read
/// while it runs. `max_cells` stops after that many cells have run in this
/// invocation (the rest stay for a later resume).
pub fn run(exp: &Experiment, max_cells: Option<usize>) -> Result<ExperimentReport> {
    run_cells(exp, None, max_cells)
}

/// An error naming the grid's size for an index in `only` past it.
fn check_indices(exp: &Experiment, only: Option<&[usize]>) -> Result<()> {
    match only.and_then(|o| o.iter().find(|&&i| i >= exp.cells.len())) {
        Some(bad) => Err(Error::config(format!(
            "--cell {bad}: the grid of {} has {} cells, numbered 0 to {} (`uada experiment SPEC --list` prints them)",
            exp.name,
            exp.cells.len(),
            exp.cells.len().saturating_sub(1)
        ))),
        None => Ok(()),
    }
}

/// [`run`] of the cells at `only` (indices into `exp.cells`, as `uada
/// experiment --list` numbers them) where given: a Slurm array task runs
/// its own cell this way. The tables and plots are written from every
/// finished cell of the grid either way, so the last task to finish (or a
/// later `--max-cells 0`) leaves them whole. An index past the grid is an
/// error naming the grid's size.
pub fn run_cells(exp: &Experiment, only: Option<&[usize]>, max_cells: Option<usize>) -> Result<ExperimentReport> {
    check_indices(exp, only)?;
    let started = Instant::now();
    std::fs::create_dir_all(exp.out.join("cells")).map_err(|e| Error::io(&exp.out, e))?;
    let mut rows: Vec<Option<ResultRow>> = vec![None; exp.cells.len()];
    let mut todo = Vec::new();
    for (i, c) in exp.cells.iter().enumerate() {
        match finished(c) {
            Some(summary) => rows[i] = Some(ResultRow { cell: c.clone(), summary, ran_now: false }),
            None if only.is_none_or(|o| o.contains(&i)) => todo.push(i),
            None => {}
        }
    }
    let skipped = rows.iter().flatten().count();
    if skipped > 0 && !todo.is_empty() && !exp.quiet {
        eprintln!("{}: {skipped} of {} cells finished earlier; not rerun", exp.name, exp.cells.len());
    }
    if let Some(m) = max_cells {
        todo.truncate(m);
    }
    check_settings(exp, &todo)?;
    let total = todo.len();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    // finished rows (earlier ones and this invocation's), behind one lock
    // that also serialises the rewrites of the tables and plots
    let rows = Mutex::new(rows);
    let error: Mutex<Option<Error>> = Mutex::new(None);
    // the running cells' steps, for the progress lines
    let watch = Watch::new(&todo.iter().map(|&i| exp.cells[i].config.learner.steps).collect::<Vec<_>>(), !exp.quiet, exp.progress_every);
    let drawn = AtomicBool::new(false);
    let jobs = exp.jobs.max(1).min(total.max(1));
    // Each job gets a share of the cores: one learner thread and the rest
    // for its augmenter (the learner takes them too where the cell augments
    // nothing, or under the every-batch schedule, where the two take turns),
    // no pool past the share.
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    let share = (cores / jobs).max(1);
    std::thread::scope(|s| {
        s.spawn(|| watch.draw_until(&drawn));
        let workers: Vec<_> = (0..jobs)
            .map(|_| {
                s.spawn(|| loop {
                    // a signal (SIGINT, SIGTERM) stops the running cells at a
                    // checkpoint and starts no more
                    if failed.load(Ordering::Relaxed) || pipeline::signal::interrupted() {
                        return;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= total {
                        return;
                    }
                    let cell = &exp.cells[todo[k]];
                    let steps = watch.start(&cell.id, cell.config.learner.steps);
                    let t0 = Instant::now();
                    let Some(outcome) = run_or_skip(exp, cell, share, steps, &watch) else { continue };
                    let done_here = outcome
                        .as_ref()
                        .ok()
                        .filter(|s| s.interrupted_at.is_none())
                        .map(|s| s.steps.saturating_sub(s.resumed_from.unwrap_or(0)));
                    watch.finish(&cell.id, done_here);
                    match outcome {
                        Ok(summary) if summary.interrupted_at.is_some() => {
                            watch.println(&format!("{}: stopped by a signal; it continues from its checkpoint next time", cell.id));
                        }
                        Ok(summary) => {
                            if !exp.quiet {
                                watch.println(&progress_line(cell, &summary, &watch, total, t0));
                            }
                            // The row is the summary as read back from the cell's
                            // summary.json, as a resumed grid, a Slurm task or a Ray
                            // worker's cell gives it: JSON's decimal floats round-trip
                            // to within an ulp, and every way of running then tables
                            // the same bits.
                            let summary = finished(cell).unwrap_or(summary);
                            let mut rows = rows.lock().unwrap_or_else(|p| p.into_inner());
                            rows[todo[k]] = Some(ResultRow { cell: cell.clone(), summary, ran_now: true });
                            fill_finished(exp, &mut rows);
                            let so_far: Vec<ResultRow> = rows.iter().flatten().cloned().collect();
                            if let Err(e) = write_results(exp, &so_far).and_then(|()| write_plots(exp, &so_far)) {
                                failed.store(true, Ordering::Relaxed);
                                error.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
                                return;
                            }
                        }
                        Err(e) => {
                            failed.store(true, Ordering::Relaxed);
                            let mut slot = error.lock().unwrap_or_else(|p| p.into_inner());
                            if slot.is_none() {
                                *slot = Some(Error::Stage { stage: format!("experiment cell {}", cell.id), cause: Box::new(e) });
                            }
                            return;
                        }
                    }
                })
            })
            .collect();
        let joined: Vec<_> = workers.into_iter().map(|w| w.join()).collect();
        drawn.store(true, Ordering::Relaxed);
        // a worker's panic is the experiment's, once the line has stopped
        for j in joined {
            if let Err(panic) = j {
                std::panic::resume_unwind(panic);
            }
        }
    });
    let mut rows = rows.into_inner().unwrap_or_else(|p| p.into_inner());
    fill_finished(exp, &mut rows);
    let ran = rows.iter().flatten().filter(|r| r.ran_now).count();
    let rows: Vec<ResultRow> = rows.into_iter().flatten().collect();
    // What finished is summarised even when a cell failed.
    write_results(exp, &rows)?;
    write_plots(exp, &rows)?;
    if let Some(e) = error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    Ok(ExperimentReport { rows, skipped, ran, wall_s: started.elapsed().as_secs_f64(), out: exp.out.clone() })
}

/// [`run_cell`], or `None` for a cell another process holds (said on the
/// progress line: this driver skips it).
fn run_or_skip(exp: &Experiment, cell: &Cell, share: usize, steps: Arc<AtomicU64>, watch: &Watch) -> Option<Result<RunSummary>> {
    match run_cell(exp, cell, share, steps) {
        Ok(CellRun::Busy(holder)) => {
            watch.finish(&cell.id, None);
            watch.println(&format!("{}: skipped: {holder}", cell.id));
            None
        }
        Ok(CellRun::Ran(summary)) => Some(Ok(*summary)),
        Err(e) => Some(Err(e)),
    }
}

/// Rows for the cells other processes finished meanwhile (a second
/// driver, Slurm tasks), so the tables written here hold them too.
fn fill_finished(exp: &Experiment, rows: &mut [Option<ResultRow>]) {
    for (row, c) in rows.iter_mut().zip(&exp.cells) {
        if row.is_none() {
            *row = finished(c).map(|summary| ResultRow { cell: c.clone(), summary, ran_now: false });
        }
    }
}

/// A cell's run: its summary, or the message naming the process that
/// holds its folder (another driver, a Slurm task or a Ray worker).
pub enum CellRun {
    Ran(Box<RunSummary>),
    Busy(String),
}

/// Whether `dir` holds a run of settings other than `toml` (its cell.toml differs).
fn other_settings(dir: &Path, toml: &str) -> bool {
    std::fs::read_to_string(dir.join("cell.toml")).is_ok_and(|t| t != toml) && pipeline::folder::held_run(dir).is_some()
}

/// The cells whose folders hold runs of other settings, refused unless
/// `exp.overwrite`: a changed spec never replaces a result silently.
fn check_settings(exp: &Experiment, todo: &[usize]) -> Result<()> {
    let changed: Vec<&str> =
        todo.iter().map(|&i| &exp.cells[i]).filter(|c| other_settings(&c.dir, &c.toml)).map(|c| c.id.as_str()).collect();
    if changed.is_empty() || exp.overwrite {
        return Ok(());
    }
    Err(Error::Config {
        problems: changed
            .iter()
            .map(|id| {
                format!(
                    "cell {id}: its folder holds a run of other settings (its cell.toml differs from the spec's); \
                     pass --overwrite to move it to {id}.old-N and run the spec's, or restore the spec"
                )
            })
            .collect(),
    })
}

/// Runs a cell's pipeline in `dir` under the folder's lock, resuming from
/// its checkpoint: writes `cell.toml` (a folder holding a run of other
/// settings is moved aside first when `overwrite`, else refused), then
/// runs with `opts` (their `out`, `resume`, `overwrite` and `lock` are set
/// here). A folder another process holds is [`CellRun::Busy`].
pub fn run_in_cell_folder(dir: &Path, toml: &str, cfg: &PipelineConfig, opts: RunOptions, overwrite: bool) -> Result<CellRun> {
    let _lock = match crate::lock::FolderLock::try_acquire(dir)? {
        Ok(lock) => lock,
        Err(holder) => return Ok(CellRun::Busy(holder)),
    };
    if other_settings(dir, toml) {
        if !overwrite {
            return Err(Error::config(format!(
                "{}: holds a run of other settings (its cell.toml differs); pass --overwrite to move it aside",
                dir.display()
            )));
        }
        let aside = pipeline::folder::move_aside(dir)?;
        eprintln!("{}: a run of other settings moved to {} (--overwrite)", dir.display(), aside.display());
    }
    let _ = std::fs::remove_file(dir.join("summary.json"));
    crate::data::io::write_atomic(dir.join("cell.toml"), toml.as_bytes())?;
    let opts = RunOptions { out: Some(dir.to_path_buf()), resume: true, overwrite: false, lock: false, ..opts };
    pipeline::run(cfg, &opts).map(|s| CellRun::Ran(Box::new(s)))
}

/// Runs one cell in its folder (resuming from its checkpoint) on `share`
/// of the cores, keeping `steps` at its learner step.
fn run_cell(exp: &Experiment, cell: &Cell, share: usize, steps: Arc<AtomicU64>) -> Result<CellRun> {
    let opts = RunOptions {
        out: Some(cell.dir.clone()),
        augment_threads: share.saturating_sub(1).max(1),
        learner_threads: 1,
        // the job's share of the cores: no pool past it
        cores: Some(share),
        progress: false,
        // a cell killed part-way continues from its last checkpoint
        resume: true,
        deterministic: exp.deterministic,
        steps: Some(steps),
        ..RunOptions::default()
    };
    run_in_cell_folder(&cell.dir, &cell.toml, &cell.config, opts, exp.overwrite)
}

/// `[n/total] cell: final, best (seconds, updates/s); ETA …; running: …`,
/// the time left at this invocation's pace so far (see [`Watch`]).
fn progress_line(cell: &Cell, summary: &RunSummary, watch: &Watch, total: usize, t0: Instant) -> String {
    format!(
        "[{}/{total}] {}: final {}, best {} ({:.0} s, {:.0} updates/s); ETA {}{}",
        watch.done(),
        cell.id,
        fmt_opt(summary.final_score),
        fmt_opt(summary.best_score),
        t0.elapsed().as_secs_f64(),
        summary.updates_per_s,
        watch.eta(),
        watch.running()
    )
}
