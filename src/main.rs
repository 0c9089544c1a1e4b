//! The `uada` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

use uada::collect::{self, Behavior};
use uada::convert::{self, ConvertOptions, Format};
use uada::config::PipelineConfig;
use uada::io::{self, Codec, WriteOptions};
use uada::pipeline::{self, RunOptions};

#[derive(Parser)]
#[command(name = "uada", version, about = "Uncertainty-aware data augmentation for offline RL")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a pipeline file: augment, train and evaluate, writing a run folder.
    Run {
        /// Pipeline file (TOML).
        pipeline: PathBuf,
        /// Run folder (default: `[output] dir`, else runs/<name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Seed of every random draw (default: the file's `seed`).
        #[arg(long)]
        seed: Option<u64>,
        /// Threads of the learner's pool.
        #[arg(long, default_value_t = 1)]
        learner_threads: usize,
        /// Threads of the augmenter's pool (default: cores − 1, at least 1).
        #[arg(long)]
        augment_threads: Option<usize>,
        /// Do not draw a progress bar.
        #[arg(long)]
        quiet: bool,
        /// Stop learning after this many seconds (then evaluate and write outputs as usual).
        #[arg(long)]
        max_seconds: Option<f64>,
        /// Continue from the run folder's newest complete checkpoint (from step 0 if it has none).
        #[arg(long)]
        resume: bool,
        /// Single-threaded, synchronous stages: the same seed gives the same
        /// weights bit for bit, whether or not the run was interrupted and resumed.
        #[arg(long)]
        deterministic: bool,
    },
    /// Run a grid of datasets × learners × augmenters × seeds (resumable) and
    /// write results.csv, results.md and PNG plots.
    Experiment {
        /// Experiment spec (TOML).
        spec: PathBuf,
        /// Output folder (default: the spec's `out`, else runs/experiments/<name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Cells run at once (default: the spec's `jobs`).
        #[arg(long)]
        jobs: Option<usize>,
        /// Stop after running this many cells (the rest resume later).
        #[arg(long)]
        max_cells: Option<usize>,
        /// Build and check every cell, print the grid and exit.
        #[arg(long)]
        dry_run: bool,
    },
    /// Check a pipeline file and its dataset without running anything.
    Validate {
        pipeline: PathBuf,
    },
    /// Evaluate a saved policy in a built-in environment.
    Eval {
        #[arg(long)]
        checkpoint: PathBuf,
        /// Environment (default: the checkpoint's).
        #[arg(long)]
        env: Option<String>,
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Dataset whose reference scores normalise the return.
        #[arg(long)]
        dataset: Option<PathBuf>,
    },
    /// Convert a D4RL/Minari HDF5, NumPy .npz, CSV or flat Parquet dataset to uada Parquet.
    Convert {
        input: PathBuf,
        #[arg(short = 'o', long = "output")]
        output: PathBuf,
        /// Input format (default: detected from the file).
        #[arg(long, value_enum)]
        format: Option<Format>,
        /// Environment name to record in the metadata.
        #[arg(long)]
        env: Option<String>,
        #[arg(long, default_value_t = 131_072)]
        row_group_rows: usize,
        #[arg(long, value_enum, default_value_t = Codec::Zstd)]
        compression: Codec,
    },
    /// Describe a transition file: rows, episodes, returns, per-dimension statistics, metadata.
    Inspect {
        dataset: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Augment a whole dataset offline with a trained critic (writes the augmented copies with provenance).
    Augment {
        input: PathBuf,
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(short = 'o', long = "output")]
        output: PathBuf,
        #[arg(long, value_enum, default_value_t = CliMethod::Uada)]
        method: CliMethod,
        /// T, stochastic passes per transition.
        #[arg(long, default_value_t = 100)]
        mc_samples: usize,
        #[arg(long, default_value_t = 1e-4)]
        lambda: f64,
        #[arg(long, default_value_t = 1e-3)]
        epsilon_max: f64,
        #[arg(long, default_value_t = 1e-2)]
        var_floor: f64,
        #[arg(long, value_enum, default_value_t = CliDirection::Gradient)]
        direction: CliDirection,
        /// Augmented copies of every row.
        #[arg(long, default_value_t = 1)]
        copies: usize,
        /// Threads of the augmenter's pool (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        quiet: bool,
    },
    /// Throughput of every stage (and, with --reference, the PyTorch figures of the same run).
    Bench {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Smaller sizes, for a quick look.
        #[arg(long)]
        quick: bool,
        /// A Python interpreter with torch: runs benches/reference/torch_ref.py in the same run.
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Shipped dataset used by the pipeline and `uada augment` rows.
        #[arg(long, default_value = "data/pendulum-medium-v0.parquet")]
        dataset: PathBuf,
        /// Instead of the table: run the UADA pipeline for this many minutes
        /// and record resident memory every 2 s (soak.json, soak_rss.png).
        #[arg(long)]
        soak: Option<f64>,
        /// Augmented region of the soak run (default: a tenth of the originals).
        #[arg(long)]
        soak_capacity: Option<usize>,
        /// Folder for the soak's outputs.
        #[arg(long, default_value = "runs/soak")]
        soak_out: PathBuf,
    },
    /// Collect a dataset from a scripted behaviour policy.
    Collect {
        #[arg(long)]
        env: String,
        #[arg(long, value_enum)]
        policy: Behavior,
        #[arg(long)]
        transitions: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(short = 'o', long = "output")]
        output: PathBuf,
        #[arg(long, value_enum, default_value_t = Codec::Zstd)]
        compression: Codec,
    },
}

/// Augmentation methods offered by `uada augment`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum CliMethod {
    Uada,
    Gaussian,
    Adversarial,
}

/// Step directions offered by `uada augment`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum CliDirection {
    Gradient,
    L2,
    Sign,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run {
            pipeline: path,
            out,
            seed,
            learner_threads,
            augment_threads,
            quiet,
            max_seconds,
            resume,
            deterministic,
        } => {
            let cfg = PipelineConfig::load(&path)?;
            uada::signal::install();
            let defaults = RunOptions::default();
            let opts = RunOptions {
                out,
                seed,
                learner_threads,
                augment_threads: augment_threads.unwrap_or(defaults.augment_threads),
                progress: !quiet,
                max_seconds,
                resume,
                deterministic,
            };
            let s = pipeline::run(&cfg, &opts).with_context(|| format!("running {}", path.display()))?;
            if let Some(step) = s.interrupted_at {
                let mut cmd = format!("uada run {} --out {} --resume", path.display(), s.run_dir.display());
                if let Some(seed) = seed {
                    cmd.push_str(&format!(" --seed {seed}"));
                }
                if deterministic {
                    cmd.push_str(" --deterministic");
                }
                println!("interrupted after step {step}; no outputs were written yet. To continue:\n  {cmd}");
                return Ok(());
            }
            println!("run folder: {}", s.run_dir.display());
            if let Some(step) = s.resumed_from {
                println!("resumed from the checkpoint at step {step}");
            }
            println!(
                "steps {} in {:.1} s ({:.1} updates/s, learner waited {:.1}% of its time)",
                s.steps,
                s.wall_s,
                s.updates_per_s,
                100.0 * s.learner_wait_fraction
            );
            println!(
                "augmented {} records ({:.0}/s), store holds {} originals + {} augmented",
                s.augmented_total, s.augmented_per_s, s.originals, s.augmented_held
            );
            if let (Some(u), Some(e)) = (s.mean_uncertainty, s.mean_epsilon) {
                println!("mean uncertainty {u:.4}, mean epsilon {e:.3e}");
            }
            match (s.final_score, s.final_return) {
                (Some(sc), Some(r)) => println!(
                    "final normalised score {sc:.1} (return {r:.1}), best {:.1}",
                    s.best_score.unwrap_or(sc)
                ),
                (None, Some(r)) => println!("final return {r:.1}"),
                _ => {}
            }
            Ok(())
        }
        Command::Validate { pipeline: path } => {
            let cfg = PipelineConfig::load(&path)?;
            let (meta, od, ad, env) =
                pipeline::check(&cfg).with_context(|| format!("validating {}", path.display()))?;
            println!(
                "{}: valid ({} on {}, obs {od}, act {ad}, learner {:?}, augment {:?}, {} steps)",
                path.display(),
                if meta.dataset.is_empty() { "dataset" } else { &meta.dataset },
                env,
                cfg.learner.algo,
                cfg.augment.method,
                cfg.learner.steps
            );
            Ok(())
        }
        Command::Experiment {
            spec,
            out,
            jobs,
            max_cells,
            dry_run,
        } => {
            let exp = uada::experiment::Experiment::load(&spec, out.as_deref(), jobs)?;
            let done = exp.cells.iter().filter(|c| uada::experiment::finished(c).is_some()).count();
            println!(
                "{}: {} cells ({} finished earlier), {} at a time, into {}",
                exp.name,
                exp.cells.len(),
                done,
                exp.jobs,
                exp.out.display()
            );
            if dry_run {
                for c in &exp.cells {
                    println!("  {}", c.id);
                }
                return Ok(());
            }
            let r = uada::experiment::run(&exp, max_cells)?;
            println!(
                "ran {} cells, skipped {} finished ones, in {:.1} s; results in {}/results.md",
                r.ran,
                r.skipped,
                r.wall_s,
                r.out.display()
            );
            if r.rows.len() < exp.cells.len() {
                println!(
                    "{} cells remain; run the same command again to continue",
                    exp.cells.len() - r.rows.len()
                );
            }
            Ok(())
        }
        Command::Eval {
            checkpoint,
            env,
            episodes,
            seed,
            dataset,
        } => {
            let (agent, norm, ck) = uada::learner::Agent::load(&checkpoint)?;
            let env = match env {
                Some(e) => e,
                None => ck
                    .meta("env")
                    .map(str::to_string)
                    .context("the checkpoint names no environment; pass --env")?,
            };
            let meta = match dataset {
                Some(d) => io::TransitionReader::open(&d)?.meta().clone(),
                None => uada::schema::DatasetMeta {
                    ref_min_score: ck.meta_parse("ref_min_score").ok(),
                    ref_max_score: ck.meta_parse("ref_max_score").ok(),
                    ..Default::default()
                },
            };
            if episodes == 0 {
                anyhow::bail!("--episodes must be at least 1");
            }
            let r = uada::eval::evaluate(&agent.policy(), &norm, &env, episodes, seed, &meta)?;
            println!(
                "{env}: {episodes} episodes, mean return {:.1} ± {:.1}",
                r.mean_return, r.std_return
            );
            if let Some(s) = r.normalized_score {
                println!("normalised score {s:.1}");
            }
            Ok(())
        }
        Command::Convert {
            input,
            output,
            format,
            env,
            row_group_rows,
            compression,
        } => {
            let opts = ConvertOptions {
                format,
                env,
                row_group_rows: row_group_rows.max(1),
                codec: compression,
                ..ConvertOptions::default()
            };
            let t0 = std::time::Instant::now();
            let r = convert::convert(&input, &output, &opts)?;
            let secs = t0.elapsed().as_secs_f64();
            println!(
                "converted {} ({:?}): {} rows in, {} transitions out ({} episodes, obs {}, act {}) in {:.2} s ({:.0} rows/s)",
                input.display(),
                r.format,
                r.rows_in,
                r.rows_out,
                r.episodes,
                r.obs_dim,
                r.act_dim,
                secs,
                r.rows_in as f64 / secs.max(1e-9)
            );
            if r.derived_next_obs {
                println!(
                    "next_observations absent: derived from the next row; dropped {} rows with no next observation (timeouts and the last row)",
                    r.rows_dropped
                );
            }
            println!("wrote {}", output.display());
            Ok(())
        }
        Command::Inspect { dataset, json } => {
            let report = uada::inspect::inspect(&dataset)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.to_text());
            }
            Ok(())
        }
        Command::Augment {
            input,
            checkpoint,
            output,
            method,
            mc_samples,
            lambda,
            epsilon_max,
            var_floor,
            direction,
            copies,
            threads,
            seed,
            quiet,
        } => {
            use uada::augment::{AugmentParams, Direction, Method};
            let defaults = uada::offline::OfflineOptions::default();
            let opts = uada::offline::OfflineOptions {
                params: AugmentParams {
                    method: match method {
                        CliMethod::Uada => Method::Uada,
                        CliMethod::Gaussian => Method::Gaussian,
                        CliMethod::Adversarial => Method::Adversarial,
                    },
                    mc_samples,
                    lambda,
                    epsilon_max,
                    var_floor,
                    direction: match direction {
                        CliDirection::Gradient => Direction::Gradient,
                        CliDirection::L2 => Direction::L2,
                        CliDirection::Sign => Direction::Sign,
                    },
                    ..AugmentParams::default()
                },
                copies,
                threads: threads.unwrap_or(defaults.threads),
                seed,
                progress: !quiet,
                ..defaults
            };
            let r = uada::offline::augment_file(&checkpoint, &input, &output, &opts)?;
            println!(
                "augmented {} rows × {copies} → {} records in {:.1} s ({:.0} transitions/s); mean uncertainty {:.4}, mean epsilon {:.3e}",
                r.rows_in, r.rows_out, r.seconds, r.transitions_per_s, r.mean_uncertainty, r.mean_epsilon
            );
            println!("wrote {}", output.display());
            Ok(())
        }
        Command::Bench {
            json,
            quick,
            reference,
            dataset,
            soak,
            soak_capacity,
            soak_out,
        } => {
            if let Some(minutes) = soak {
                let r = uada::soak::soak(minutes, &dataset, soak_capacity, &soak_out)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&r)?);
                } else {
                    print!("{}", uada::soak::to_text(&r));
                }
                if r.second_half_growth > 0.05 {
                    anyhow::bail!("memory grew {:.2}% over the second half (target ≤ 5%)", 100.0 * r.second_half_growth);
                }
                return Ok(());
            }
            // The PyTorch reference runs before and after our table, and the
            // ratios use its better run of each figure: on a shared machine
            // the speed drifts over minutes, and this way a slow spell can
            // only count against us.
            let run_reference = |py: &std::path::Path| -> anyhow::Result<serde_json::Value> {
                let script = std::path::Path::new("benches/reference/torch_ref.py");
                let out = std::process::Command::new(py)
                    .arg(script)
                    .output()
                    .with_context(|| format!("running {} {}", py.display(), script.display()))?;
                let text = String::from_utf8_lossy(&out.stdout);
                Ok(serde_json::from_str(text.trim()).unwrap_or_else(|_| {
                    serde_json::json!({"skipped": format!("reference failed: {}", String::from_utf8_lossy(&out.stderr).trim())})
                }))
            };
            let before = reference.as_deref().map(run_reference).transpose()?;
            let scratch = std::env::temp_dir().join(format!("uada-bench-{}", std::process::id()));
            let exe = std::env::current_exe().ok();
            let rows = uada::bench::run_all(quick, &scratch, &dataset, exe.as_deref(), reference.as_deref());
            let _ = std::fs::remove_dir_all(&scratch);
            let rows = rows?;
            let after = reference.as_deref().map(run_reference).transpose()?;
            let reference = match (before, after) {
                (None, _) | (_, None) => serde_json::json!({"skipped": "no --reference interpreter given"}),
                (Some(b), Some(_)) if b.get("skipped").is_some() => b,
                (Some(b), Some(a)) => {
                    let mut best = serde_json::Map::new();
                    for (key, v) in b.as_object().into_iter().flatten() {
                        let later = a.get(key);
                        let value = match (v.as_f64(), later.and_then(|x| x.as_f64())) {
                            (Some(x), Some(y)) => serde_json::json!(x.max(y)),
                            _ => v.clone(),
                        };
                        best.insert(key.clone(), value);
                    }
                    best.insert("before".into(), b);
                    best.insert("after".into(), a);
                    serde_json::Value::Object(best)
                }
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&serde_json::json!({"rows": rows, "reference": reference}))?);
            } else {
                print!("{}", uada::bench::to_text(&rows));
                match reference.get("skipped") {
                    Some(why) => println!("PyTorch reference skipped: {}", why.as_str().unwrap_or("")),
                    None => {
                        let find = |prefix: &str| rows.iter().find(|r| r.stage.starts_with(prefix)).map(|r| r.value);
                        for (label, ours, key) in [
                            ("uada T=100 transitions/s", find("augment uada T=100"), "uada_t100_transitions_per_s"),
                            ("uada T=10 transitions/s", find("augment uada T=10 "), "uada_t10_transitions_per_s"),
                            ("td3bc updates/s (uada 1 thread)", find("td3bc update (batch"), "td3bc_updates_per_s"),
                            ("td3bc updates/s (uada all threads)", find("td3bc update, "), "td3bc_updates_per_s"),
                        ] {
                            if let (Some(o), Some(t)) = (ours, reference[key].as_f64()) {
                                let runs = (reference["before"][key].as_f64().unwrap_or(f64::NAN), reference["after"][key].as_f64().unwrap_or(f64::NAN));
                                println!("{label}: uada {o:.1}, PyTorch {t:.1} (better of {:.1} before, {:.1} after), ratio {:.2}", runs.0, runs.1, o / t);
                            }
                        }
                    }
                }
            }
            Ok(())
        }
        Command::Collect {
            env,
            policy,
            transitions,
            seed,
            output,
            compression,
        } => {
            let (data, meta) = collect::collect(&env, policy, transitions, seed)?;
            let rows = io::write_transitions(
                &output,
                &data,
                &meta,
                WriteOptions {
                    codec: compression,
                    ..WriteOptions::default()
                },
            )?;
            let returns = collect::episode_returns(&data);
            let mean = returns.iter().sum::<f64>() / returns.len().max(1) as f64;
            println!(
                "wrote {rows} transitions ({} episodes) to {}",
                returns.len(),
                output.display()
            );
            println!(
                "behaviour mean return {mean:.1} (normalised {:.1}); ref_min {:.1} (random), ref_max {:.1} (expert)",
                meta.normalized_score(mean).unwrap_or(f64::NAN),
                meta.ref_min_score.unwrap_or(f64::NAN),
                meta.ref_max_score.unwrap_or(f64::NAN)
            );
            Ok(())
        }
    }
}
