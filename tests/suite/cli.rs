//! The `uada` binary: exit codes, messages and files, as a user sees them.

use std::path::Path;
use std::process::{Command, Output};

use crate::support::*;

fn uada(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uada")).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn validate_accepts_the_quickstart_and_rejects_unknown_keys() {
    let o = uada(&["validate", "pipelines/quickstart.toml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let dir = temp_dir("cli_validate");
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string("pipelines/quickstart.toml").unwrap().replace("[eval]", "[eval]\nepisodez = 3");
    std::fs::write(&bad, text).unwrap();
    let o = uada(&["validate", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("bad.toml") && e.contains("episodez"), "{e}");
}

#[test]
fn run_on_a_truncated_dataset_fails_naming_the_file_and_writes_nothing() {
    let dir = temp_dir("cli_truncated");
    let data = write_small(&dir, "full.parquet", 800, 200);
    let bytes = std::fs::read(&data).unwrap();
    let cut = dir.join("cut.parquet");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    let pipe = dir.join("p.toml");
    std::fs::write(&pipe, crate::pipeline::tiny_toml(&cut, "uada")).unwrap();
    let out = dir.join("run");
    let o = uada(&["run", pipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("cut.parquet") && e.contains("not a readable Parquet file"), "{e}");
    assert!(files_in(&out).is_empty());
}

#[test]
fn an_unwritable_tensorboard_folder_is_named_before_the_run_starts() {
    let dir = temp_dir("cli_tb");
    let data = write_small(&dir, "d.parquet", 800, 200);
    let pipe = dir.join("p.toml");
    std::fs::write(&pipe, crate::pipeline::tiny_toml(&data, "none")).unwrap();
    let out = dir.join("run");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("tb"), b"not a folder").unwrap();
    let o = uada(&["run", pipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("output.tensorboard") && e.contains("run/tb") && e.contains("not a folder"), "{e}");
    assert_eq!(files_in(&out), vec!["tb".to_string()], "nothing else written: the run did not start");
}

#[test]
fn a_run_reports_its_own_peak_memory_not_its_parents() {
    // Linux carries `ru_maxrss` across `execve`: a run started by a large
    // process (as `uada bench` starts its memory row) reported the parent's.
    let dir = temp_dir("cli_peak_rss");
    let data = write_small(&dir, "d.parquet", 800, 200);
    let pipe = dir.join("p.toml");
    std::fs::write(&pipe, crate::pipeline::tiny_toml(&data, "none")).unwrap();
    let mut ballast = vec![0u8; 768 << 20];
    for i in (0..ballast.len()).step_by(4096) {
        ballast[i] = 1;
    }
    let out = dir.join("run");
    let o = uada(&["run", pipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::hint::black_box(&ballast)[4096], 1);
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let peak = s["peak_rss_bytes"].as_u64().unwrap();
    assert!(peak > 1 << 20 && peak < 512 << 20, "a tiny run's peak RSS read {} MiB beside a 768 MiB parent", peak >> 20);
}

#[test]
fn collect_run_and_eval_work_together() {
    let dir = temp_dir("cli_flow");
    let data = dir.join("pendulum-random.parquet");
    let o = uada(&[
        "collect",
        "--env",
        "Pendulum-v1",
        "--policy",
        "random",
        "--transitions",
        "1200",
        "--seed",
        "5",
        "-o",
        data.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (t, meta) = uada::data::io::read_transitions(&data).unwrap();
    assert_eq!(t.len(), 1200);
    assert_eq!(meta.dataset, "pendulum-random-v0");
    assert_eq!(t.timeout.iter().filter(|&&x| x).count(), 6, "six 200-step episodes");
    let pipe = dir.join("p.toml");
    std::fs::write(&pipe, crate::pipeline::tiny_toml(&data, "uada")).unwrap();
    let out = dir.join("run");
    let o = uada(&["run", pipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("final normalised score"), "{stdout}");
    let ck = out.join("checkpoint.safetensors");
    let o = uada(&["eval", "--checkpoint", ck.to_str().unwrap(), "--episodes", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("Pendulum-v1: 2 episodes") && stdout.contains("normalised score"), "{stdout}");
    // --json: per-episode returns, their mean and std, the normalised score
    let o = uada(&["eval", "--checkpoint", ck.to_str().unwrap(), "--episodes", "3", "--seed", "4", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("eval --json prints JSON");
    let returns: Vec<f64> = v["returns"].as_array().unwrap().iter().map(|r| r.as_f64().unwrap()).collect();
    assert_eq!(returns.len(), 3, "{v}");
    let mean = returns.iter().sum::<f64>() / 3.0;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / 3.0).sqrt();
    assert!((v["mean_return"].as_f64().unwrap() - mean).abs() < 1e-9, "{v}");
    assert!((v["std_return"].as_f64().unwrap() - std).abs() < 1e-9, "{v}");
    let score = meta.normalized_score(mean).unwrap();
    assert!((v["normalized_score"].as_f64().unwrap() - score).abs() < 1e-9, "{v} vs {score}");
    assert_eq!(v["env"], "Pendulum-v1");
    let again = uada(&["eval", "--checkpoint", ck.to_str().unwrap(), "--episodes", "3", "--seed", "4", "--json"]);
    assert_eq!(o.stdout, again.stdout, "the same seed gives the same evaluation");
    let o = uada(&["eval", "--checkpoint", data.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("pendulum-random.parquet"));
    let _ = Path::new("");
}

#[test]
fn collect_rejects_unknown_environments() {
    let dir = temp_dir("cli_collect_bad");
    let out = dir.join("x.parquet");
    let o = uada(&["collect", "--env", "Nope-v0", "--policy", "expert", "--transitions", "10", "-o", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("Nope-v0"));
    assert!(files_in(&dir).is_empty());
}

/// The kernel rule as a user meets it: AVX-512 where the CPU has it, else
/// AVX2 + FMA, else the `gemm` crate; `UADA_NO_AVX512` and `UADA_NO_AVX2`
/// rule kernels out, and `summary.json` names the kernel the run used.
#[test]
fn summary_names_the_kernel_and_the_environment_rules_kernels_out() {
    use uada::nn::cpu::Kernel;
    let dir = temp_dir("cli_kernel");
    let data = write_small(&dir, "d.parquet", 600, 200);
    let pipe = dir.join("p.toml");
    std::fs::write(&pipe, crate::pipeline::tiny_toml(&data, "uada").replace("steps = 400", "steps = 60")).unwrap();
    let best_of = |rest: &[Kernel]| rest.iter().copied().find(|k| k.supported()).unwrap_or(Kernel::GemmCrate);
    let cases: [(&[&str], Kernel); 3] = [
        (&[], best_of(&[Kernel::Avx512, Kernel::Avx2])),
        (&["UADA_NO_AVX512"], best_of(&[Kernel::Avx2])),
        (&["UADA_NO_AVX512", "UADA_NO_AVX2"], Kernel::GemmCrate),
    ];
    for (i, (vars, want)) in cases.iter().enumerate() {
        let out = dir.join(format!("run{i}"));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_uada"));
        cmd.args(["run", pipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
            .env_remove("UADA_NO_AVX512")
            .env_remove("UADA_NO_AVX2");
        for v in *vars {
            cmd.env(v, "1");
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{vars:?}: {}", stderr(&o));
        let s: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(s["kernel"], want.name(), "{vars:?}");
    }
}

/// `[runtime] kernel` and `--kernel` choose the matrix kernel, and
/// `summary.json` says which ran: the `gemm` crate and dfdx's ops on any
/// CPU, and the same choice from the file as from the flag; a kernel name
/// that does not exist is refused naming the key and the choices.
#[test]
fn the_kernel_is_a_choice_reported_in_the_summary() {
    let dir = temp_dir("cli_kernel_choice");
    let data = write_small(&dir, "d.parquet", 800, 200);
    let tiny = crate::pipeline::tiny_toml(&data, "uada").replace("steps = 400", "steps = 30").replace("every = 200", "every = 0");
    let pipe = dir.join("p.toml");
    std::fs::write(&pipe, &tiny).unwrap();
    let kernel_of = |out: &Path| -> String {
        let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        s["kernel"].as_str().unwrap().to_string()
    };
    for (flag, expect) in [("gemm", "gemm-crate"), ("dfdx", "dfdx")] {
        let out = dir.join(flag);
        let o = uada(&["run", pipe.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q", "--kernel", flag]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(kernel_of(&out), expect);
    }
    let in_file = dir.join("in-file.toml");
    std::fs::write(&in_file, format!("{tiny}\n[runtime]\nkernel = \"gemm\"\n")).unwrap();
    let out = dir.join("file");
    let o = uada(&["run", in_file.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(kernel_of(&out), "gemm-crate");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, format!("{tiny}\n[runtime]\nkernel = \"neon\"\n")).unwrap();
    let o = uada(&["validate", bad.to_str().unwrap()]);
    let e = stderr(&o);
    assert!(!o.status.success() && e.contains("bad.toml") && e.contains("neon") && e.contains("avx2") && e.contains("dfdx"), "{e}");
    let o = uada(&["run", pipe.to_str().unwrap(), "-o", dir.join("x").to_str().unwrap(), "-q", "--kernel", "neon"]);
    assert!(!o.status.success() && stderr(&o).contains("unknown kernel `neon`"), "{}", stderr(&o));
}
