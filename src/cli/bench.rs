//! `uada bench`: the throughput table (with the PyTorch reference beside it) or the memory soak.

use std::path::PathBuf;

use anyhow::Context;

/// Throughput of every stage (and, with --reference, the PyTorch figures of the same run).
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Smaller sizes, for a quick look.
    #[arg(long)]
    pub quick: bool,
    /// A Python interpreter with torch: runs benches/reference/torch_ref.py in the same run.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Shipped dataset used by the pipeline and `uada augment` rows.
    #[arg(long, default_value = "data/pendulum-medium-v0.parquet")]
    pub dataset: PathBuf,
    /// Instead of the table: run the UADA pipeline for this many minutes
    /// and record resident memory every 2 s (soak.json, soak_rss.png).
    #[arg(long)]
    pub soak: Option<f64>,
    /// Augmented region of the soak run (default: a tenth of the originals).
    #[arg(long)]
    pub soak_capacity: Option<usize>,
    /// Python with gymnasium[mujoco] for the bridge rows (default
    /// `$UADA_PYTHON`; without either the bridge rows are skipped).
    #[arg(long)]
    pub python: Option<String>,
    /// Environment of the bridge rows.
    #[arg(long, default_value = "Hopper-v5")]
    pub gym_env: String,
    /// Only the Gymnasium bridge rows.
    #[arg(long)]
    pub bridge_only: bool,
    /// Folder for the soak's outputs.
    #[arg(long, default_value = "runs/soak")]
    pub soak_out: PathBuf,
}

impl BenchArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let BenchArgs { json, quick, reference, dataset, python, gym_env, bridge_only, soak, soak_capacity, soak_out } = self;
        if let Some(minutes) = soak {
            let r = uada::tools::soak::soak(minutes, &dataset, soak_capacity, &soak_out)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print!("{}", uada::tools::soak::to_text(&r));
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
        let python = uada::env::configured_python(python.as_deref());
        if python.is_none() {
            eprintln!("bench: Gymnasium bridge rows skipped (no --python and no {})", uada::env::PYTHON_ENV_VAR);
        }
        let gym = python.as_deref().map(|p| (p, gym_env.as_str()));
        if bridge_only {
            let (p, id) = gym.context("--bridge-only needs --python or UADA_PYTHON")?;
            let mut rows = Vec::new();
            uada::tools::bridge_bench::bridge_rows(quick, p, id, &mut rows)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", uada::tools::bench::to_text(&rows));
            }
            return Ok(());
        }
        let rows = uada::tools::bench::run_all(quick, &scratch, &dataset, exe.as_deref(), reference.as_deref(), gym);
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
            let (cpu, kernel) = uada::tools::bench::machine();
            println!(
                "{}",
                serde_json::to_string_pretty(&serde_json::json!({"cpu": cpu, "kernel": kernel, "rows": rows, "reference": reference}))?
            );
        } else {
            print!("{}", uada::tools::bench::to_text(&rows));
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
}
