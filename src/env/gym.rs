//! The Gymnasium bridge: any Gymnasium environment with Box spaces, stepped
//! in a Python child process.
//!
//! The child runs `gym/bridge.py`, which is compiled into the binary and
//! started as `PYTHON -c <script> ENV_ID K`, so there is nothing of ours to
//! install: only Python with `gymnasium` (and `mujoco` for the MuJoCo
//! tasks). One child holds K environments and steps any subset of them per
//! request, so an evaluation's K episodes cost one round trip per step.
//!
//! Framing (both directions): `u32 length (LE) | payload`. Requests are
//! `R` (reset environments with seeds, passed to `reset(seed=…)`), `S`
//! (step environments with f32 actions) and `Q`; replies are `H` (a JSON
//! hello with dims, bounds and `max_episode_steps`, sent once), `O` (f64
//! observations, f64 rewards, one byte per flag) and `E` (an error, after
//! which the child exits). Observations cross the pipe as f64 and become
//! f32 here, the precision of uada's transition files.
//!
//! Failure behaviour: a missing interpreter or module, an unknown id or a
//! non-Box space is an error before the first step; a child that dies is an
//! error carrying the tail of its stderr; a reply slower than
//! [`REPLY_TIMEOUT`] (or [`HELLO_TIMEOUT`] at start) is an error, never a
//! hang; a non-finite observation or reward is an error naming the step.
//! Replies are read on the caller's thread with `poll(2)` bounding each wait
//! (no reader thread: a step costs one write and one read). The caller spins
//! for up to [`SPIN`] before sleeping: on idle cores, sleeping costs a
//! wake-up per step, which can halve the bridge's rate at K = 10 (`uada
//! bench --bridge-only` measures the bridge against direct Gymnasium; see
//! results/bench/README.md).
//! The child ends when its stdin closes (so it cannot outlive a killed
//! parent by more than one step) and is killed when the bridge is dropped.

use std::io::{Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use std::os::fd::AsRawFd;
use std::process::ChildStdout;
use std::time::Instant;

use super::spec::{EnvSpec, Step, VecEnv, ENV_NAMES};
use crate::error::{Error, Result};

/// The helper script run by the child.
pub const BRIDGE_SCRIPT: &str = include_str!("gym/bridge.py");

/// How long the child may take to import Gymnasium and build its environments.
pub const HELLO_TIMEOUT: Duration = Duration::from_secs(120);
/// How long one reset or step request may take.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(60);
/// How long a wait for a reply spins before sleeping in `poll(2)`.
pub const SPIN: Duration = Duration::from_micros(2000);
/// Bytes of the child's stderr kept for error messages.
const STDERR_TAIL: usize = 4096;

/// The command that installs what the bridge needs, for error messages.
pub fn install_hint(python: &str) -> String {
    format!("{python} -m pip install \"gymnasium[mujoco]\"")
}

/// K Gymnasium environments in one Python child.
pub struct GymBridge {
    id: String,
    spec: EnvSpec,
    k: usize,
    python: String,
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: ChildStdout,
    /// Bytes read from stdout not yet returned as a frame.
    inbox: Vec<u8>,
    stderr: Arc<Mutex<Vec<u8>>>,
    /// Steps taken per environment, for error messages.
    steps: Vec<u64>,
    buf: Vec<u8>,
}

#[derive(serde::Deserialize)]
struct Hello {
    obs_dim: usize,
    act_dim: usize,
    /// Bounds; `null` marks an unbounded end.
    obs_low: Vec<Option<f64>>,
    obs_high: Vec<Option<f64>>,
    act_low: Vec<Option<f64>>,
    act_high: Vec<Option<f64>>,
    max_episode_steps: Option<usize>,
}

impl GymBridge {
    /// Starts a child with `k` environments `id` under interpreter `python`.
    pub fn spawn(id: &str, k: usize, python: &str) -> Result<GymBridge> {
        let err = |m: String| Error::Env { env: id.to_string(), message: m };
        let mut child = Command::new(python)
            .arg("-c")
            .arg(BRIDGE_SCRIPT)
            .arg(id)
            .arg(k.max(1).to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                err(format!(
                    "cannot start Python `{python}` for the Gymnasium bridge: {e}; name an interpreter \
                     with --python, UADA_PYTHON or `[eval] python`, and install Gymnasium into it with: {}",
                    install_hint(python)
                ))
            })?;
        let stdout = child.stdout.take().expect("piped stdout");
        let mut stderr_pipe = child.stderr.take().expect("piped stderr");
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let tail = stderr.clone();
        std::thread::Builder::new()
            .name("gym-stderr".into())
            .spawn(move || {
                let mut chunk = [0u8; 4096];
                while let Ok(n) = stderr_pipe.read(&mut chunk) {
                    if n == 0 {
                        break;
                    }
                    let mut t = tail.lock().unwrap_or_else(|p| p.into_inner());
                    t.extend_from_slice(&chunk[..n]);
                    if t.len() > 2 * STDERR_TAIL {
                        let cut = t.len() - STDERR_TAIL;
                        t.drain(..cut);
                    }
                }
            })
            .map_err(|e| err(format!("cannot start the bridge's stderr reader: {e}")))?;
        let stdin = child.stdin.take();
        let mut bridge = GymBridge {
            id: id.to_string(),
            spec: EnvSpec::default(),
            k: k.max(1),
            python: python.to_string(),
            child,
            stdin,
            stdout,
            inbox: Vec::new(),
            stderr,
            steps: vec![0; k.max(1)],
            buf: Vec::new(),
        };
        let hello = bridge.reply(b'H', HELLO_TIMEOUT, "start")?;
        let h: Hello = serde_json::from_slice(&hello).map_err(|e| err(format!("the bridge's hello is not valid: {e}")))?;
        let max_episode_steps = h
            .max_episode_steps
            .ok_or_else(|| err("has no time limit (`max_episode_steps` is None); uada needs one to end episodes".into()))?;
        if h.obs_low.len() != h.obs_dim || h.act_low.len() != h.act_dim || h.act_high.len() != h.act_dim {
            return Err(err("the bridge's hello has bounds of the wrong length".into()));
        }
        let end = |v: &[Option<f64>], inf: f64| v.iter().map(|x| x.unwrap_or(inf)).collect::<Vec<f64>>();
        let (act_low, act_high) = (end(&h.act_low, f64::NEG_INFINITY), end(&h.act_high, f64::INFINITY));
        if act_low.iter().chain(&act_high).any(|v| !v.is_finite()) {
            return Err(err(format!("action space Box({:?}, {:?}) is unbounded; uada needs finite action bounds", act_low, act_high)));
        }
        bridge.spec = EnvSpec {
            id: id.to_string(),
            obs_dim: h.obs_dim,
            act_dim: h.act_dim,
            obs_low: end(&h.obs_low, f64::NEG_INFINITY),
            obs_high: end(&h.obs_high, f64::INFINITY),
            act_low: act_low.iter().map(|&v| v as f32).collect(),
            act_high: act_high.iter().map(|&v| v as f32).collect(),
            max_episode_steps,
        };
        Ok(bridge)
    }

    /// Renames the environments (the id the user wrote, with its prefix).
    pub fn set_id(&mut self, id: &str) {
        self.id = id.to_string();
        self.spec.id = id.to_string();
    }

    fn error(&self, message: String) -> Error {
        Error::Env { env: self.id.clone(), message }
    }

    /// Waits (briefly) for the child to exit, then describes how it ended.
    fn death_report(&mut self) -> String {
        let mut status = None;
        for _ in 0..100 {
            if let Ok(Some(s)) = self.child.try_wait() {
                status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // Give the stderr reader a moment to take the last bytes.
        std::thread::sleep(Duration::from_millis(50));
        let tail = self.stderr.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let text = String::from_utf8_lossy(&tail[tail.len().saturating_sub(STDERR_TAIL)..]).trim().to_string();
        let how = match status {
            Some(s) => format!("exited ({s})"),
            None => "stopped answering".into(),
        };
        if text.is_empty() {
            format!("the Gymnasium bridge ({}) {how}", self.python)
        } else {
            format!("the Gymnasium bridge ({}) {how}; its stderr:\n{text}", self.python)
        }
    }

    /// Reads the next frame, expecting tag `want`; `E` frames and child
    /// death become errors naming `what` the parent was waiting for.
    fn reply(&mut self, want: u8, timeout: Duration, what: &str) -> Result<Vec<u8>> {
        let frame = match self.read_frame(timeout) {
            Ok(Some(f)) => f,
            Ok(None) => {
                let report = self.death_report();
                return Err(self.error(format!("{report} (while waiting for {what})")));
            }
            Err(()) => {
                let _ = self.child.kill();
                let report = self.death_report();
                return Err(self.error(format!("no reply within {} s to {what}; the child was killed. {report}", timeout.as_secs())));
            }
        };
        let (&tag, body) = frame.split_first().ok_or_else(|| self.error("the bridge sent an empty frame".into()))?;
        if tag == b'E' {
            let msg = String::from_utf8_lossy(body).to_string();
            let _ = self.child.wait();
            return Err(self.explain(&msg));
        }
        if tag != want {
            return Err(self.error(format!("the bridge sent frame `{}` where `{}` was expected", tag as char, want as char)));
        }
        Ok(body.to_vec())
    }

    /// The next whole frame from the child's stdout, read on this thread:
    /// `Ok(None)` at end of file (the child exited or closed it), `Err(())`
    /// when nothing complete arrived within `timeout`. `poll(2)` bounds each
    /// wait, so there is no reader thread and no hop per step.
    fn read_frame(&mut self, timeout: Duration) -> std::result::Result<Option<Vec<u8>>, ()> {
        let deadline = Instant::now() + timeout;
        let mut chunk = [0u8; 65536];
        loop {
            if self.inbox.len() >= 4 {
                let len = u32::from_le_bytes(self.inbox[..4].try_into().expect("4 bytes")) as usize;
                if self.inbox.len() >= 4 + len {
                    let frame = self.inbox[4..4 + len].to_vec();
                    self.inbox.drain(..4 + len);
                    return Ok(Some(frame));
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(());
            }
            let mut fds = libc::pollfd { fd: self.stdout.as_raw_fd(), events: libc::POLLIN, revents: 0 };
            // Spin (non-blocking polls) for a short while first: a reply
            // usually comes within a millisecond, and sleeping in poll(2)
            // costs a wake-up per step on an idle machine.
            let spin_until = Instant::now() + SPIN;
            let mut ready = 0;
            while ready == 0 && Instant::now() < spin_until {
                // SAFETY: one valid pollfd for the duration of the call.
                ready = unsafe { libc::poll(&mut fds, 1, 0) };
                std::hint::spin_loop();
            }
            if ready == 0 {
                let ms = left.as_millis().clamp(1, i32::MAX as u128) as i32;
                // SAFETY: as above.
                ready = unsafe { libc::poll(&mut fds, 1, ms) };
            }
            if ready < 0 {
                if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                return Ok(None);
            }
            if ready == 0 {
                continue;
            }
            match self.stdout.read(&mut chunk) {
                Ok(0) => return Ok(None),
                Ok(n) => self.inbox.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(_) => return Ok(None),
            }
        }
    }

    /// Turns the child's `kind:detail` error into a message saying what to do.
    fn explain(&self, msg: &str) -> Error {
        let (kind, detail) = msg.split_once(':').unwrap_or(("", msg));
        let py = &self.python;
        let message = match kind {
            "missing" => {
                let (module, why) = detail.split_once(':').unwrap_or((detail, ""));
                format!("Python `{py}` cannot use `{module}` ({}); install it with: {}", why.trim(), install_hint(py))
            }
            "unknown" => format!("unknown environment: not built in ({}) and Gymnasium says: {}", ENV_NAMES.join(", "), detail.trim()),
            "space" => detail.trim().to_string(),
            _ => format!("the Gymnasium bridge failed: {}", detail.trim()),
        };
        self.error(message)
    }

    fn send(&mut self) -> Result<()> {
        let frame = std::mem::take(&mut self.buf);
        let res = match self.stdin.as_mut() {
            Some(w) => w.write_all(&frame).and_then(|_| w.flush()),
            None => Err(std::io::Error::new(std::io::ErrorKind::BrokenPipe, "stdin closed")),
        };
        self.buf = frame;
        if res.is_err() {
            let report = self.death_report();
            return Err(self.error(report));
        }
        Ok(())
    }

    fn begin(&mut self, tag: u8, n: usize) {
        self.buf.clear();
        self.buf.extend_from_slice(&[0; 4]);
        self.buf.push(tag);
        self.buf.extend_from_slice(&(n as u32).to_le_bytes());
    }

    fn finish(&mut self) {
        let len = (self.buf.len() - 4) as u32;
        self.buf[..4].copy_from_slice(&len.to_le_bytes());
    }

    fn check_index(&self, idx: &[usize]) -> Result<()> {
        match idx.iter().find(|&&i| i >= self.k) {
            Some(i) => Err(self.error(format!("environment index {i} out of range (the bridge holds {})", self.k))),
            None => Ok(()),
        }
    }
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

impl VecEnv for GymBridge {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn len(&self) -> usize {
        self.k
    }

    fn reset(&mut self, idx: &[usize], seeds: &[u64]) -> Result<Vec<f32>> {
        assert_eq!(idx.len(), seeds.len(), "one seed per environment");
        self.check_index(idx)?;
        self.begin(b'R', idx.len());
        for (&i, &s) in idx.iter().zip(seeds) {
            self.buf.extend_from_slice(&(i as u32).to_le_bytes());
            self.buf.extend_from_slice(&s.to_le_bytes());
        }
        self.finish();
        self.send()?;
        let body = self.reply(b'O', REPLY_TIMEOUT, "a reset")?;
        let od = self.spec.obs_dim;
        if body.len() != idx.len() * od * 8 {
            return Err(self.error(format!("reset reply of {} bytes, expected {}", body.len(), idx.len() * od * 8)));
        }
        let obs: Vec<f32> = (0..idx.len() * od).map(|e| f64_at(&body, e * 8) as f32).collect();
        for (j, &i) in idx.iter().enumerate() {
            self.steps[i] = 0;
            if let Some(d) = obs[j * od..(j + 1) * od].iter().position(|v| !v.is_finite()) {
                return Err(self.error(format!("reset with seed {} returned a non-finite observation (dimension {d})", seeds[j])));
            }
        }
        Ok(obs)
    }

    fn step(&mut self, idx: &[usize], actions: &[f32]) -> Result<Vec<Step>> {
        let (od, ad) = (self.spec.obs_dim, self.spec.act_dim);
        assert_eq!(actions.len(), idx.len() * ad, "one action row per environment");
        self.check_index(idx)?;
        if let Some(e) = actions.iter().position(|v| !v.is_finite()) {
            return Err(self.error(format!(
                "non-finite action {} for environment {} at step {}",
                actions[e],
                idx[e / ad],
                self.steps[idx[e / ad]]
            )));
        }
        self.begin(b'S', idx.len());
        for &i in idx {
            self.buf.extend_from_slice(&(i as u32).to_le_bytes());
        }
        for &a in actions {
            self.buf.extend_from_slice(&a.to_le_bytes());
        }
        self.finish();
        self.send()?;
        let body = self.reply(b'O', REPLY_TIMEOUT, "a step")?;
        let row = od * 8 + 10;
        if body.len() != idx.len() * row {
            return Err(self.error(format!("step reply of {} bytes, expected {}", body.len(), idx.len() * row)));
        }
        let mut out = Vec::with_capacity(idx.len());
        for (j, &i) in idx.iter().enumerate() {
            let b = &body[j * row..(j + 1) * row];
            let obs: Vec<f32> = (0..od).map(|d| f64_at(b, d * 8) as f32).collect();
            let reward = f64_at(b, od * 8);
            self.steps[i] += 1;
            if !reward.is_finite() || obs.iter().any(|v| !v.is_finite()) {
                return Err(self.error(format!(
                    "step {} of environment {i} returned a non-finite {} (reward {reward}, observation {:?})",
                    self.steps[i],
                    if reward.is_finite() { "observation" } else { "reward" },
                    obs
                )));
            }
            out.push(Step { obs, reward, terminated: b[od * 8 + 8] != 0, truncated: b[od * 8 + 9] != 0 });
        }
        Ok(out)
    }
}

impl Drop for GymBridge {
    fn drop(&mut self) {
        if let Some(mut w) = self.stdin.take() {
            let _ = w.write_all(&[1, 0, 0, 0, b'Q']);
        }
        for _ in 0..50 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
