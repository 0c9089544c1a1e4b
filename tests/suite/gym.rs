//! The Gymnasium bridge against Gymnasium itself, and its failure cases.
//!
//! These tests need a Python with `gymnasium[mujoco]`: `$UADA_PYTHON`, else
//! `python3` (`bash tests/run.sh` makes one in `target/pyenv`). Without it
//! they print why they were skipped and pass, unless
//! `UADA_REQUIRE_GYMNASIUM=1` (set by `tests/run.sh` and CI), where a
//! missing Gymnasium fails them. The no-MuJoCo case uses
//! `$UADA_PYTHON_NO_MUJOCO`, a Python with Gymnasium but without MuJoCo.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use uada::env;
use uada::nn::cpu::Kernel;

use crate::support::{same_through_json, temp_dir};

/// The interpreter with `gymnasium` and `mujoco`, or `None` (after saying why).
pub fn gym_python(test: &str) -> Option<String> {
    let py = env::python_interpreter(None);
    let ok = Command::new(&py)
        .args(["-c", "import gymnasium, mujoco"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if ok {
        return Some(py);
    }
    let why = format!(
        "{test}: skipped: `{py}` cannot import gymnasium and mujoco (set UADA_PYTHON to a Python with \
         `pip install \"gymnasium[mujoco]\"`, or run `bash tests/run.sh`)"
    );
    if std::env::var("UADA_REQUIRE_GYMNASIUM").is_ok_and(|v| v == "1") {
        panic!("{why}; UADA_REQUIRE_GYMNASIUM=1 makes this a failure");
    }
    eprintln!("{why}");
    None
}

/// Deterministic actions for episode `k`, step `t`, inside `[low, high]`.
fn action(k: usize, t: usize, low: &[f32], high: &[f32]) -> Vec<f32> {
    low.iter()
        .zip(high)
        .enumerate()
        .map(|(d, (&l, &h))| {
            let u = 0.5 + 0.45 * ((0.37 * t as f64 + 1.3 * d as f64 + 0.7 * k as f64).sin());
            l + (h - l) * u as f32
        })
        .collect()
}

const REFERENCE: &str = r#"
import json, struct, sys
import numpy as np
import gymnasium as gym
# Floats travel as the hex of their bits, so nothing is lost in JSON.
bits = lambda v: "%016x" % struct.unpack("<Q", struct.pack("<d", float(v)))[0]
spec = json.load(open(sys.argv[1]))
out = []
for seed, acts in zip(spec["seeds"], spec["actions"]):
    env = gym.make(spec["id"])
    obs, _ = env.reset(seed=seed)
    ep = {"obs0": [bits(v) for v in obs], "obs": [], "rew": [], "term": [], "trunc": []}
    for a in acts:
        o, r, te, tr, _ = env.step(np.array(a, dtype=np.float32))
        ep["obs"].append([bits(v) for v in o])
        ep["rew"].append(bits(r))
        ep["term"].append(bool(te))
        ep["trunc"].append(bool(tr))
        if te or tr:
            break
    out.append(ep)
json.dump(out, sys.stdout)
"#;

#[derive(serde::Deserialize)]
struct RefEpisode {
    obs0: Vec<Bits>,
    obs: Vec<Vec<Bits>>,
    rew: Vec<Bits>,
    term: Vec<bool>,
    trunc: Vec<bool>,
}

/// An f64 sent as the hex of its bits.
#[derive(serde::Deserialize, Clone, Copy)]
#[serde(try_from = "String")]
struct Bits(f64);

impl TryFrom<String> for Bits {
    type Error = std::num::ParseIntError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        u64::from_str_radix(&s, 16).map(|b| Bits(f64::from_bits(b)))
    }
}

/// Steps `id` through the bridge and through Gymnasium in Python with the
/// same seeds and actions, and asserts the same observations (at f32),
/// rewards and flags.
fn same_as_gymnasium(py: &str, id: &str, gym_id: &str, seeds: &[u64], max_steps: usize) {
    let mut envs = env::make_vec(id, seeds.len(), Some(py)).unwrap();
    let spec = envs.spec().clone();
    let actions: Vec<Vec<Vec<f32>>> =
        (0..seeds.len()).map(|k| (0..max_steps).map(|t| action(k, t, &spec.act_low, &spec.act_high)).collect()).collect();
    let dir = temp_dir(&format!("gym-same-{}", gym_id.replace(':', "_")));
    let spec_file = dir.join("spec.json");
    std::fs::write(&spec_file, serde_json::json!({"id": gym_id, "seeds": seeds, "actions": actions}).to_string()).unwrap();
    let out = Command::new(py).args(["-c", REFERENCE]).arg(&spec_file).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let reference: Vec<RefEpisode> = serde_json::from_slice(&out.stdout).unwrap();

    let all: Vec<usize> = (0..seeds.len()).collect();
    let first = envs.reset(&all, seeds).unwrap();
    for (k, ep) in reference.iter().enumerate() {
        let ours = &first[k * spec.obs_dim..(k + 1) * spec.obs_dim];
        let theirs: Vec<f32> = ep.obs0.iter().map(|v| v.0 as f32).collect();
        assert_eq!(ours, &theirs[..], "{id}: reset observation of seed {}", seeds[k]);
    }
    let mut t = 0;
    let mut active = all.clone();
    while !active.is_empty() {
        let acts: Vec<f32> = active.iter().flat_map(|&k| actions[k][t].clone()).collect();
        let steps = envs.step(&active, &acts).unwrap();
        for (s, &k) in steps.iter().zip(&active) {
            let ep = &reference[k];
            let theirs: Vec<f32> = ep.obs[t].iter().map(|v| v.0 as f32).collect();
            assert_eq!(s.obs, theirs, "{id}: seed {} step {t} observation", seeds[k]);
            assert_eq!(s.reward.to_bits(), ep.rew[t].0.to_bits(), "{id}: seed {} step {t} reward", seeds[k]);
            assert_eq!((s.terminated, s.truncated), (ep.term[t], ep.trunc[t]), "{id}: seed {} step {t} flags", seeds[k]);
        }
        t += 1;
        let ended: Vec<usize> = reference.iter().enumerate().filter(|(_, ep)| ep.rew.len() == t).map(|(k, _)| k).collect();
        // Our episodes end exactly where Gymnasium's do.
        for (s, &k) in steps.iter().zip(&active) {
            assert_eq!(s.terminated || s.truncated || t == max_steps, ended.contains(&k), "{id}: seed {} end at {t}", seeds[k]);
        }
        active.retain(|k| !ended.contains(k));
    }
}

#[test]
fn bridged_pendulum_equals_gymnasium() {
    let Some(py) = gym_python("bridged_pendulum_equals_gymnasium") else { return };
    let mut e = env::make_vec("gymnasium:Pendulum-v1", 1, Some(&py)).unwrap();
    let spec = e.spec().clone();
    assert_eq!((spec.obs_dim, spec.act_dim, spec.max_episode_steps), (3, 1, 200));
    assert_eq!((spec.act_low.clone(), spec.act_high.clone()), (vec![-2.0], vec![2.0]));
    assert_eq!(spec.obs_high, vec![1.0, 1.0, 8.0]);
    e.reset(&[0], &[0]).unwrap();
    // Whole episodes, so the 200-step truncation is compared too.
    same_as_gymnasium(&py, "gymnasium:Pendulum-v1", "Pendulum-v1", &[3, 11, 12345], 200);
}

#[test]
fn bridged_hopper_equals_gymnasium() {
    let Some(py) = gym_python("bridged_hopper_equals_gymnasium") else { return };
    let spec = env::spec("Hopper-v5", Some(&py)).unwrap();
    assert_eq!((spec.obs_dim, spec.act_dim, spec.max_episode_steps), (11, 3, 1000));
    assert_eq!(spec.act_low, vec![-1.0; 3]);
    assert!(spec.obs_low.iter().all(|v| v.is_infinite()));
    // These actions make the hopper fall, so termination is compared.
    same_as_gymnasium(&py, "Hopper-v5", "Hopper-v5", &[0, 1, 7], 400);
}

#[test]
fn builtin_pendulum_agrees_with_bridged_one_step_by_step() {
    let Some(py) = gym_python("builtin_pendulum_agrees_with_bridged_one_step_by_step") else { return };
    let mut bridged = env::make_vec("gymnasium:Pendulum-v1", 1, Some(&py)).unwrap();
    for seed in [1u64, 2, 3] {
        let obs = bridged.reset(&[0], &[seed]).unwrap();
        // Gymnasium's initial state, recovered from its observation: θ from
        // (cos θ, sin θ), θ̇ as is. The observation is f32, so the built-in
        // pendulum starts within ~1e-7 of Gymnasium's state.
        let theta = (obs[1] as f64).atan2(obs[0] as f64);
        let mut ours = uada::env::pendulum::Pendulum::new(0);
        ours.set_state(theta, obs[2] as f64);
        let ours: &mut dyn uada::env::Env = &mut ours;
        for t in 0..200 {
            let a = action(0, t, &[-2.0], &[2.0]);
            let theirs = bridged.step(&[0], &a).unwrap().remove(0);
            let mine = ours.step(&a);
            for (x, y) in mine.obs.iter().zip(&theirs.obs) {
                assert!((x - y).abs() < 1e-4, "seed {seed} step {t}: {:?} vs {:?}", mine.obs, theirs.obs);
            }
            assert!((mine.reward - theirs.reward).abs() < 1e-3, "seed {seed} step {t}: reward {} vs {}", mine.reward, theirs.reward);
            assert_eq!((mine.terminated, mine.truncated), (theirs.terminated, theirs.truncated), "seed {seed} step {t}");
        }
    }
}

#[test]
fn bridge_errors_are_clear() {
    let Some(py) = gym_python("bridge_errors_are_clear") else { return };
    let msg = |id: &str, py: &str| {
        let start = Instant::now();
        let e = env::make_vec(id, 1, Some(py)).err().expect("an error").to_string();
        assert!(start.elapsed() < Duration::from_secs(5), "{id}: took {:?}", start.elapsed());
        e
    };
    let e = msg("Hopper-v5", "/nonexistent/python3");
    assert!(e.contains("cannot start Python `/nonexistent/python3`") && e.contains("gymnasium[mujoco]"), "{e}");
    let e = msg("NoSuchEnv-v3", &py);
    assert!(e.contains("environment `NoSuchEnv-v3`") && e.contains("unknown environment") && e.contains("NoSuchEnv"), "{e}");
    let e = msg("CartPole-v1", &py);
    assert!(e.contains("action space is Discrete(2)") && e.contains("Box"), "{e}");
    // A Python without Gymnasium: the interpreter itself, isolated from its
    // site-packages by a venv made without them.
    let bare = bare_python(&py);
    let e = msg("Hopper-v5", &bare);
    assert!(e.contains("cannot use `gymnasium`") && e.contains("pip install \"gymnasium[mujoco]\""), "{e}");
    match std::env::var("UADA_PYTHON_NO_MUJOCO") {
        Ok(nomj) if !nomj.is_empty() => {
            let e = msg("Hopper-v5", &nomj);
            assert!(e.contains("cannot use `mujoco`") && e.contains("pip install \"gymnasium[mujoco]\""), "{e}");
        }
        _ => eprintln!("bridge_errors_are_clear: the no-MuJoCo case skipped: UADA_PYTHON_NO_MUJOCO is not set"),
    }
}

/// A venv without packages, made from `py`'s base interpreter.
fn bare_python(py: &str) -> String {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bare-venv");
    let bin = dir.join("bin/python");
    if !bin.exists() {
        let ok = Command::new(py).args(["-m", "venv", "--without-pip"]).arg(&dir).status().unwrap();
        assert!(ok.success(), "python -m venv failed");
    }
    bin.to_string_lossy().into_owned()
}

/// A Python module of test environments, registered with Gymnasium: one
/// whose process dies at step 5 after writing to stderr, one whose step 5
/// returns NaN, one that sleeps 20 ms per step. Each writes its pid to
/// `$UADA_TEST_PIDFILE` at reset.
const TEST_ENVS: &str = r#"
import os, sys, time
import numpy as np
import gymnasium as gym
from gymnasium import spaces

class TestEnv(gym.Env):
    def __init__(self, mode):
        self.observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = spaces.Box(-2.0, 2.0, (1,), np.float32)
        self.mode, self.t = mode, 0
    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        pidfile = os.environ.get("UADA_TEST_PIDFILE")
        if pidfile:
            with open(pidfile, "w") as f:
                f.write(str(os.getpid()))
        return np.zeros(3), {}
    def step(self, a):
        self.t += 1
        if self.mode == "slow":
            time.sleep(0.02)
        if self.t == 5 and self.mode == "crash":
            sys.stderr.write("uada test env: segfault simulated at step 5\n")
            sys.stderr.flush()
            os._exit(3)
        if self.t == 5 and self.mode == "nan":
            return np.array([0.0, float("nan"), 0.0]), 0.0, False, False, {}
        return np.full(3, 0.1 * self.t), 1.0, False, False, {}

gym.register("UadaCrash-v0", entry_point=lambda: TestEnv("crash"), max_episode_steps=50)
gym.register("UadaNan-v0", entry_point=lambda: TestEnv("nan"), max_episode_steps=50)
gym.register("UadaSlow-v0", entry_point=lambda: TestEnv("slow"), max_episode_steps=100000)
"#;

fn test_envs_dir() -> PathBuf {
    let dir = temp_dir("gym-test-envs");
    std::fs::write(dir.join("uada_test_envs.py"), TEST_ENVS).unwrap();
    dir
}

fn pid_gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        // A zombie has exited; only its parent's wait is missing.
        Ok(stat) => stat.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with('Z')),
    }
}

fn wait_gone(pid: u32, within: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < within {
        if pid_gone(pid) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    pid_gone(pid)
}

/// Runs `uada collect` on a test environment; returns (exit ok, stderr, child pid).
fn collect_on(py: &str, id: &str, name: &str) -> (bool, String, u32, PathBuf) {
    let envs = test_envs_dir();
    let dir = temp_dir(&format!("gym-fail-{name}"));
    let pidfile = dir.join("pid");
    let out = dir.join("out.parquet");
    let start = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_uada"))
        .args(["collect", "--env", id, "--policy", "random", "--transitions", "40", "--python", py, "-o"])
        .arg(&out)
        .env("PYTHONPATH", &envs)
        .env("UADA_TEST_PIDFILE", &pidfile)
        .output()
        .unwrap();
    assert!(start.elapsed() < Duration::from_secs(5), "{id}: took {:?}", start.elapsed());
    let pid: u32 = match std::fs::read_to_string(&pidfile) {
        Ok(text) => text.trim().parse().unwrap(),
        Err(e) => panic!("{id}: the child wrote no pid file ({e}); uada said: {}", String::from_utf8_lossy(&o.stderr)),
    };
    assert!(!out.exists(), "{id}: a failed collection left {}", out.display());
    assert!(
        !std::fs::read_dir(&dir).unwrap().any(|e| e.unwrap().file_name().to_string_lossy().contains("tmp")),
        "{id}: a temporary file was left in {}",
        dir.display()
    );
    (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned(), pid, dir)
}

#[test]
fn a_child_that_dies_mid_episode_is_an_error_with_its_stderr() {
    let Some(py) = gym_python("a_child_that_dies_mid_episode_is_an_error_with_its_stderr") else { return };
    let (ok, err, pid, _) = collect_on(&py, "uada_test_envs:UadaCrash-v0", "crash");
    assert!(!ok);
    assert!(err.contains("environment `uada_test_envs:UadaCrash-v0`") && err.contains("exited"), "{err}");
    assert!(err.contains("segfault simulated at step 5"), "the child's stderr is shown: {err}");
    assert!(wait_gone(pid, Duration::from_secs(2)), "child {pid} still runs");
}

#[test]
fn a_nan_step_is_an_error_and_the_child_is_killed() {
    let Some(py) = gym_python("a_nan_step_is_an_error_and_the_child_is_killed") else { return };
    let (ok, err, pid, _) = collect_on(&py, "uada_test_envs:UadaNan-v0", "nan");
    assert!(!ok);
    assert!(err.contains("step 5") && err.contains("non-finite observation"), "{err}");
    assert!(wait_gone(pid, Duration::from_secs(2)), "child {pid} still runs after uada exited");
}

#[test]
fn the_child_ends_when_uada_is_killed() {
    let Some(py) = gym_python("the_child_ends_when_uada_is_killed") else { return };
    let envs = test_envs_dir();
    let dir = temp_dir("gym-kill-parent");
    let pidfile = dir.join("pid");
    let mut uada = Command::new(env!("CARGO_BIN_EXE_uada"))
        .args(["collect", "--env", "uada_test_envs:UadaSlow-v0", "--policy", "random", "--transitions", "100000"])
        .args(["--python", &py, "-o"])
        .arg(dir.join("out.parquet"))
        .env("PYTHONPATH", &envs)
        .env("UADA_TEST_PIDFILE", &pidfile)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !pidfile.exists() {
        assert!(start.elapsed() < Duration::from_secs(20), "the bridge never reset");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    let pid: u32 = std::fs::read_to_string(&pidfile).unwrap().trim().parse().unwrap();
    assert!(!pid_gone(pid));
    uada.kill().unwrap();
    uada.wait().unwrap();
    assert!(wait_gone(pid, Duration::from_secs(5)), "child {pid} outlived its killed parent");
    assert!(!dir.join("out.parquet").exists());
}

#[test]
fn eval_and_collect_run_through_the_bridge() {
    let Some(py) = gym_python("eval_and_collect_run_through_the_bridge") else { return };
    let dir = temp_dir("gym-collect");
    let out = dir.join("hopper-random.parquet");
    let o = Command::new(env!("CARGO_BIN_EXE_uada"))
        .args(["collect", "--env", "Hopper-v5", "--policy", "random", "--transitions", "500", "--seed", "3", "--python", &py, "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (t, meta) = uada::data::io::read_transitions(&out).unwrap();
    assert_eq!(t.len(), 500);
    assert_eq!((t.obs_dim, t.act_dim), (11, 3));
    assert_eq!(meta.env, "Hopper-v5");
    assert_eq!((meta.ref_min_score, meta.ref_max_score), (Some(-20.272305), Some(3234.3)));
    // Random Hopper episodes fall: terminals are recorded, and every episode
    // ends in a terminal or a timeout.
    assert!(t.terminal.iter().any(|&d| d));
    for i in 0..t.len() {
        let last = i + 1 == t.len() || t.episode[i + 1] != t.episode[i];
        assert_eq!(last, t.terminal[i] || t.timeout[i], "row {i}");
    }
    // Same seed, same data: reset seeds reach Gymnasium.
    let again = dir.join("again.parquet");
    let o = Command::new(env!("CARGO_BIN_EXE_uada"))
        .args(["collect", "--env", "Hopper-v5", "--policy", "random", "--transitions", "500", "--seed", "3", "--python", &py, "-o"])
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success());
    assert_eq!(uada::data::io::read_transitions(&again).unwrap().0.obs, t.obs);
}

fn uada(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_uada")).args(args).output().unwrap()
}

fn eval_json(checkpoint: &Path, episodes: &str, seed: &str, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["eval", "--checkpoint", checkpoint.to_str().unwrap(), "--episodes", episodes, "--seed", seed, "--json"];
    args.extend_from_slice(extra);
    let o = uada(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// `uada train-online` with `[steps, start_steps, save_every, eval_episodes,
/// batch_size]`, quiet, into `out`, plus `extra` flags.
fn train_online(env: &str, n: [u32; 5], out: &Path, extra: &[&str]) -> std::process::Output {
    let n = n.map(|v| v.to_string());
    let mut a = vec![
        "train-online",
        "--env",
        env,
        "--steps",
        &n[0],
        "--start-steps",
        &n[1],
        "--save-every",
        &n[2],
        "--eval-episodes",
        &n[3],
        "--batch-size",
        &n[4],
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    uada(&a)
}

#[test]
fn train_online_saves_policies_whose_eval_matches_and_resumes() {
    let dir = temp_dir("train-online-pendulum");
    let out = dir.join("run");
    let o = train_online("Pendulum-v1", [1200, 400, 600, 2, 64], &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let curve = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    assert_eq!(curve.lines().count(), 3, "{curve}");
    assert!(uada::plot::png_size(&std::fs::read(out.join("curve.png")).unwrap()).is_ok());
    let (replay, meta) = uada::data::io::read_transitions(out.join("replay.parquet")).unwrap();
    assert_eq!(replay.len(), 1200);
    assert_eq!(meta.behavior, "td3-online");
    // Pendulum never terminates: every 200th row is a time-limit cut.
    assert!(replay.terminal.iter().all(|&d| !d));
    assert_eq!(replay.timeout.iter().filter(|&&t| t).count(), 6);
    // The return stored with a policy is what `uada eval` gives for the same seeds.
    let ck = out.join("policy_1200.safetensors");
    let stored: f64 = uada::nn::Checkpoint::load(&ck).unwrap().meta_parse("eval_return").unwrap();
    let v = eval_json(&ck, "2", &uada::tools::online::EVAL_SEED.to_string(), &[]);
    let got = v["mean_return"].as_f64().unwrap();
    assert!(same_through_json(got, stored), "{got} vs {stored}");
    // A second run into the same folder is refused; --resume continues.
    let more = |extra: &[&str]| train_online("Pendulum-v1", [1800, 400, 600, 2, 64], &out, extra);
    let o = more(&[]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
    let o = more(&["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_to_string(out.join("curve.csv")).unwrap().lines().count(), 4);
    assert_eq!(uada::data::io::read_transitions(out.join("replay.parquet")).unwrap().0.len(), 1800);
    // The replay prefix is a D4RL medium-replay construction.
    let prefix = dir.join("prefix.parquet");
    let o = uada(&[
        "collect",
        "--env",
        "Pendulum-v1",
        "--policy",
        &format!("replay:{}", out.join("replay.parquet").display()),
        "--transitions",
        "500",
        "-o",
        prefix.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (p, _) = uada::data::io::read_transitions(&prefix).unwrap();
    assert_eq!(p.len(), 500);
    assert_eq!(p.obs[..], replay.obs[..500 * 3]);
    assert!(p.timeout[499], "the cut episode ends in a timeout");
}

#[test]
fn a_resume_after_a_mid_episode_save_starts_the_next_episode_id() {
    let dir = temp_dir("train-online-cut");
    let out = dir.join("run");
    // 300 steps end 100 steps into Pendulum's second 200-step episode.
    let o = train_online("Pendulum-v1", [300, 100, 300, 1, 32], &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = train_online("Pendulum-v1", [500, 100, 300, 1, 32], &out, &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (r, _) = uada::data::io::read_transitions(out.join("replay.parquet")).unwrap();
    assert_eq!(r.len(), 500);
    let ids: Vec<(u64, u32)> = [0, 199, 200, 299, 300, 499].iter().map(|&i| (r.episode[i], r.step[i])).collect();
    assert_eq!(ids, vec![(0, 0), (0, 199), (1, 0), (1, 99), (2, 0), (2, 199)], "the cut episode keeps its id, the next one is new");
    assert!(r.timeout[299], "the cut episode ends in a timeout");
}

#[test]
fn train_online_and_checkpoint_collection_through_the_bridge() {
    let Some(py) = gym_python("train_online_and_checkpoint_collection_through_the_bridge") else { return };
    let dir = temp_dir("train-online-hopper");
    let out = dir.join("run");
    let o = train_online("Hopper-v5", [400, 200, 400, 3, 32], &out, &["--python", &py]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ck = out.join("policy_400.safetensors");
    let c = uada::nn::Checkpoint::load(&ck).unwrap();
    assert_eq!(c.meta("env").unwrap(), "Hopper-v5");
    assert_eq!(c.meta_parse::<f64>("ref_max_score").unwrap(), 3234.3);
    let stored: f64 = c.meta_parse("eval_return").unwrap();
    let v = eval_json(&ck, "3", &uada::tools::online::EVAL_SEED.to_string(), &["--python", &py]);
    let got = v["mean_return"].as_f64().unwrap();
    assert!(same_through_json(got, stored), "{got} vs {stored}");
    assert_eq!(v["returns"].as_array().unwrap().len(), 3);
    assert!(v["normalized_score"].as_f64().is_some());
    // Two checkpoints taking turns, with action noise.
    let data = dir.join("mix.parquet");
    let spec = format!("checkpoint:{}", ck.display());
    let o = uada(&[
        "collect",
        "--env",
        "Hopper-v5",
        "--policy",
        &spec,
        "--policy",
        "random",
        "--noise",
        "0.1",
        "--transitions",
        "300",
        "--name",
        "hopper-mix-v0",
        "--python",
        &py,
        "-o",
        data.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (t, meta) = uada::data::io::read_transitions(&data).unwrap();
    assert_eq!(t.len(), 300);
    assert_eq!(meta.dataset, "hopper-mix-v0");
    assert!(meta.behavior.starts_with("checkpoint:policy_400.safetensors+noise0.1,random"), "{}", meta.behavior);
    // A checkpoint of another task is refused with its dims.
    let pend = temp_dir("train-online-pend-ck");
    let o = train_online("Pendulum-v1", [300, 100, 300, 1, 32], &pend.join("r"), &[]);
    assert!(o.status.success());
    let spec = format!("checkpoint:{}", pend.join("r/policy_300.safetensors").display());
    let o = uada(&[
        "collect",
        "--env",
        "Hopper-v5",
        "--policy",
        &spec,
        "--transitions",
        "10",
        "--python",
        &py,
        "-o",
        dir.join("x.parquet").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("3-dimensional observations") && err.contains("11 and 3"), "{err}");
    assert!(!dir.join("x.parquet").exists());
}

#[test]
fn a_pipeline_on_hopper_data_evaluates_through_the_bridge() {
    let Some(py) = gym_python("a_pipeline_on_hopper_data_evaluates_through_the_bridge") else { return };
    let dir = temp_dir("gym-pipeline");
    let data = dir.join("hopper-random.parquet");
    let o = uada(&[
        "collect",
        "--env",
        "Hopper-v5",
        "--policy",
        "random",
        "--transitions",
        "2000",
        "--python",
        &py,
        "-o",
        data.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg = dir.join("p.toml");
    std::fs::write(
        &cfg,
        format!(
            "name = \"hop\"\n[dataset]\npath = \"{}\"\n[augment]\nmethod = \"uada\"\nmc_samples = 10\n[learner]\nsteps = 300\nhidden = [32, 32]\n[eval]\nevery = 150\nepisodes = 3\npython = \"{py}\"\n[output]\ncheckpoint_every = 0\n",
            data.display()
        ),
    )
    .unwrap();
    let o = uada(&["validate", cfg.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("on Hopper-v5, obs 11, act 3"), "{}", String::from_utf8_lossy(&o.stdout));
    let out = dir.join("run");
    let o = uada(&["run", cfg.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let evals = summary["evals"].as_array().unwrap();
    assert_eq!(evals.len(), 2, "{summary}");
    assert!(evals.iter().all(|e| e["normalized_score"].as_f64().is_some()));
    // The final checkpoint scores the same through `uada eval` (same seeds).
    let seed = 1_000_000u64.to_string();
    let v = eval_json(&out.join("checkpoint.safetensors"), "3", &seed, &["--python", &py]);
    let (got, want) = (v["mean_return"].as_f64().unwrap(), evals[1]["mean_return"].as_f64().unwrap());
    assert!(same_through_json(got, want), "{got} vs {want}");
    // A wrong interpreter fails the run before any thread starts, naming it.
    std::fs::write(&cfg, std::fs::read_to_string(&cfg).unwrap().replace(&py, "/nonexistent/python3")).unwrap();
    let o = uada(&["run", cfg.to_str().unwrap(), "--out", dir.join("bad").to_str().unwrap(), "--quiet"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot start Python `/nonexistent/python3`"));
}

#[test]
fn shipped_checkpoints_score_what_they_recorded_and_pipelines_and_experiments_validate() {
    let Some(py) = gym_python("shipped_checkpoints_score_what_they_recorded_and_pipelines_validate") else { return };
    // (checkpoint, environment, the kernel that evaluated it when it was
    // saved, the share its return may move by on another kernel or CPU)
    let shipped = [
        ("hopper-td3-medium", "Hopper-v5", Kernel::Avx512, 0.05),
        ("hopper-td3-expert", "Hopper-v5", Kernel::Avx512, 0.05),
        ("halfcheetah-td3-medium", "HalfCheetah-v5", Kernel::GemmCrate, 0.2),
        ("halfcheetah-td3-expert", "HalfCheetah-v5", Kernel::GemmCrate, 0.05),
        // trained and saved on AVX2; the medium one falls in
        // some episodes, so another kernel may move its mean a long way
        ("walker2d-td3-medium", "Walker2d-v5", Kernel::Avx2, 0.5),
        ("walker2d-td3-expert", "Walker2d-v5", Kernel::Avx2, 0.05),
    ];
    for (name, env, saved_on, tol) in shipped {
        let ck = PathBuf::from(format!("data/mujoco/{name}.safetensors"));
        let c = uada::nn::Checkpoint::load(&ck).unwrap();
        let stored: f64 = c.meta_parse("eval_return").unwrap();
        let episodes = c.meta("eval_episodes").unwrap().to_string();
        let seed = c.meta("eval_seed").unwrap().to_string();
        // Evaluated on the kernel that saved it, the return is the same bit
        // for bit: our AVX-512 kernel sums in the same order on every CPU
        // that has it; the gemm crate (chosen with UADA_NO_AVX512 and
        // UADA_NO_AVX2) blocks by the CPU's cache sizes, so its bits hold
        // only on CPUs with the cache sizes of the one (without AVX-512)
        // that saved the HalfCheetah policies; the test expects them on
        // every CPU without AVX-512. Another kernel rounds differently and
        // the dynamics amplify it, hence each tolerance (HalfCheetah's
        // medium policy flips over in one of its ten episodes on the gemm
        // crate and in none on AVX2).
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_uada"));
        cmd.args(["eval", "--checkpoint", ck.to_str().unwrap(), "--episodes", &episodes, "--seed", &seed, "--json", "--python", &py]);
        cmd.env_remove("UADA_NO_AVX512").env_remove("UADA_NO_AVX2");
        match saved_on {
            Kernel::GemmCrate => {
                cmd.env("UADA_NO_AVX512", "1").env("UADA_NO_AVX2", "1");
            }
            Kernel::Avx2 => {
                cmd.env("UADA_NO_AVX512", "1");
            }
            Kernel::Avx512 => {}
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["env"], env);
        let got = v["mean_return"].as_f64().unwrap();
        let same = match saved_on {
            Kernel::GemmCrate => !Kernel::Avx512.supported(),
            k => k.supported(),
        };
        if same {
            assert!(same_through_json(got, stored), "{name}: {got} vs {stored}");
        } else {
            assert!((got - stored).abs() <= tol * stored.abs(), "{name}: {got} vs recorded {stored}");
        }
    }
    for p in ["pipelines/hopper-medium-td3bc.toml", "pipelines/hopper-medium-td3bc-uada.toml"] {
        let o = Command::new(env!("CARGO_BIN_EXE_uada")).args(["validate", p]).env("UADA_PYTHON", &py).output().unwrap();
        assert!(o.status.success(), "{p}: {}", String::from_utf8_lossy(&o.stderr));
    }
    // every shipped experiment builds and checks all its cells
    let mut n = 0;
    for entry in std::fs::read_dir("pipelines/experiments").unwrap() {
        let spec = entry.unwrap().path();
        if spec.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let o = Command::new(env!("CARGO_BIN_EXE_uada"))
            .args(["experiment", spec.to_str().unwrap(), "--dry-run"])
            .env("UADA_PYTHON", &py)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}: {}", spec.display(), String::from_utf8_lossy(&o.stderr));
        n += 1;
    }
    assert!(n >= 5, "{n} experiment specs");
}
