//! The bench rig: the daemon, the vehicle and the injector started as processes of this
//! binary on free 127.0.0.1 ports, for `px4-cas demo`, the end-to-end tests and the fault
//! suite (which also kills a process outright, [`Reaped::kill`], and starts the daemon
//! again on the same configuration, [`Rig::restart_daemon`]).
//!
//! Processes rather than tasks in one runtime, because that is how they meet in the field:
//! three programs, three sockets, nothing shared but UDP — and the daemon is exactly
//! `px4-cas run --config F`. Every child is held by a [`Reaped`] guard, so an error, a
//! panic in a test or a ctrl-c still kills and reaps it, and asks the kernel to stop it
//! if the rig dies outright (`PR_SET_PDEATHSIG`).
//!
//! The daemon decides once per second on its own clock; where the encounter falls in that
//! second changes what the sensor sees (docs/bench.md, "decision phase"). The rig starts
//! the mission at a chosen phase of the daemon's clock, read from the timestamp of its
//! "running" log line, so that a flight is repeatable.

use std::io::Read as _;
use std::net::UdpSocket;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{bail, Context, Result};

use crate::sim::scenario::Scenario;

/// Kills and reaps a child on drop.
pub struct Reaped {
    child: Option<Child>,
    name: &'static str,
}

impl Reaped {
    fn new(name: &'static str, child: Child) -> Reaped {
        Reaped {
            child: Some(child),
            name,
        }
    }

    /// Exited already?
    pub fn exited(&mut self) -> bool {
        self.child
            .as_mut()
            .is_none_or(|c| c.try_wait().ok().flatten().is_some())
    }

    /// Its peak resident memory so far (VmHWM of /proc/PID/status), KiB.
    pub fn peak_rss_kib(&self) -> Option<u64> {
        let pid = self.child.as_ref()?.id();
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))?
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()
    }

    /// SIGKILL at once, as a crash or the OOM killer would, and reap it.
    pub fn kill(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// SIGTERM, as `systemctl stop` sends, without waiting for it to exit.
    pub fn terminate(&mut self) {
        if let Some(child) = self.child.as_ref() {
            terminate(child);
        }
    }

    /// SIGTERM, then up to `grace` to exit, then SIGKILL; returns its stdout.
    pub fn stop(&mut self, grace: Duration) -> String {
        let Some(mut child) = self.child.take() else {
            return String::new();
        };
        if child.try_wait().ok().flatten().is_none() {
            terminate(&child);
            let until = Instant::now() + grace;
            while child.try_wait().ok().flatten().is_none() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(10));
            }
            if child.try_wait().ok().flatten().is_none() {
                eprintln!("the {} did not stop on SIGTERM; killing it", self.name);
                let _ = child.kill();
            }
        }
        let mut stdout = String::new();
        if let Some(mut out) = child.stdout.take() {
            let _ = out.read_to_string(&mut stdout);
        }
        let _ = child.wait();
        stdout
    }
}

/// SIGTERM to a child not reaped yet.
fn terminate(child: &Child) {
    if let Ok(pid) = i32::try_from(child.id()) {
        // SAFETY: kill(2) on a pid we spawned and have not reaped yet.
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The UDP ports of one rig, all on 127.0.0.1.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Ports {
    /// The daemon's autopilot link (PX4 SITL: 14540).
    pub daemon: u16,
    /// The vehicle's onboard link (14580).
    pub onboard: u16,
    /// The vehicle's ground-station link (18570).
    pub vehicle_gcs: u16,
    /// The injector, where a ground station listens (14550).
    pub gcs: u16,
}

impl Ports {
    /// `base`, `base + 1`, … checked free; or four free ports from the kernel.
    pub fn choose(base: Option<u16>) -> Result<Ports> {
        let names = [
            "the daemon's autopilot link",
            "the vehicle's onboard link",
            "the vehicle's ground-station link",
            "the injector",
        ];
        let mut ports = [0u16; 4];
        let mut held = vec![];
        for (i, name) in names.iter().enumerate() {
            let want = base.map_or(0, |b| b.saturating_add(i as u16));
            let socket = UdpSocket::bind(("127.0.0.1", want)).with_context(|| {
                format!(
                    "UDP 127.0.0.1:{want} for {name} is in use (PX4 SITL or another demo?); \
                     pass another --base-port, or none to use free ports"
                )
            })?;
            ports[i] = socket.local_addr()?.port();
            held.push(socket);
        }
        Ok(Ports {
            daemon: ports[0],
            onboard: ports[1],
            vehicle_gcs: ports[2],
            gcs: ports[3],
        })
    }
}

/// What to fly.
#[derive(Clone, Debug)]
pub struct RigSpec {
    /// The px4-cas binary.
    pub exe: PathBuf,
    /// The daemon's configuration to start from (links and recorder are replaced).
    pub config: PathBuf,
    pub out_dir: PathBuf,
    pub scenario: Scenario,
    pub seed: u64,
    pub ports: Ports,
    /// Where in the daemon's decision period the mission starts, s.
    pub phase_s: f64,
    /// Extra arguments for the vehicle (fault hooks).
    pub vehicle_args: Vec<String>,
    /// Extra arguments for the injector (e.g. `--flood-per-s N`).
    pub injector_args: Vec<String>,
    /// The vehicle gives up after this long.
    pub max_s: f64,
    /// The daemon's recorder file (`None`: `flight.jsonl` in `out_dir`).
    pub recorder: Option<PathBuf>,
}

/// The three processes of a flight.
pub struct Rig {
    pub daemon: Reaped,
    pub vehicle: Reaped,
    pub injector: Reaped,
    pub log: PathBuf,
    pub started: Instant,
    exe: PathBuf,
    out_dir: PathBuf,
    /// Daemons started so far (a restart logs to `daemon.N.log`).
    daemons: u32,
}

/// Seconds since midnight UTC of an RFC 3339 timestamp as tracing prints it.
fn seconds_of_day(stamp: &str) -> Option<f64> {
    let time = stamp.split('T').nth(1)?.trim_end_matches('Z');
    let mut parts = time.split(':');
    let h: f64 = parts.next()?.parse().ok()?;
    let m: f64 = parts.next()?.parse().ok()?;
    let s: f64 = parts.next()?.parse().ok()?;
    Some(h * 3600.0 + m * 60.0 + s)
}

fn now_seconds_of_day() -> f64 {
    let t = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64();
    t.rem_euclid(86_400.0)
}

/// Absolute, from the current directory.
fn absolute(p: &Path) -> Result<PathBuf> {
    Ok(std::env::current_dir()
        .context("reading the current directory")?
        .join(p))
}

/// The daemon's configuration for this rig: `template` with the rig's link and recorder,
/// and its policy paths made absolute.
fn daemon_config(spec: &RigSpec, log: &Path) -> Result<String> {
    let text = std::fs::read_to_string(&spec.config).with_context(|| {
        format!(
            "reading the daemon configuration {} (run from the repository root, or pass --config)",
            spec.config.display()
        )
    })?;
    let mut value: toml::Value = text
        .parse()
        .with_context(|| format!("parsing {}", spec.config.display()))?;
    let table = value
        .as_table_mut()
        .context("the configuration is not a TOML table")?;
    let section = |t: &mut toml::Table, name: &str| -> Result<toml::Table> {
        Ok(match t.remove(name) {
            Some(toml::Value::Table(s)) => s,
            None => toml::Table::new(),
            Some(_) => bail!("{}: [{name}] is not a table", spec.config.display()),
        })
    };
    let mut links = section(table, "links")?;
    let mut autopilot = section(&mut links, "autopilot")?;
    autopilot.insert(
        "address".into(),
        format!("udpin:127.0.0.1:{}", spec.ports.daemon).into(),
    );
    links.insert("autopilot".into(), autopilot.into());
    links.insert("extra".into(), toml::Value::Array(vec![]));
    table.insert("links".into(), links.into());
    let mut recorder = section(table, "recorder")?;
    recorder.insert("path".into(), log.display().to_string().into());
    table.insert("recorder".into(), recorder.into());
    let mut policy = section(table, "policy")?;
    for key in ["file", "model"] {
        if let Some(toml::Value::String(p)) = policy.get(key) {
            if !p.is_empty() {
                let abs = absolute(Path::new(p))?;
                policy.insert(key.into(), abs.display().to_string().into());
            }
        }
    }
    table.insert("policy".into(), policy.into());
    Ok(toml::to_string(&value)?)
}

fn spawn(
    name: &'static str,
    exe: &Path,
    args: &[String],
    stderr: &Path,
    stdout: bool,
) -> Result<Reaped> {
    let err =
        std::fs::File::create(stderr).with_context(|| format!("creating {}", stderr.display()))?;
    let mut command = Command::new(exe);
    // SAFETY: prctl(2) is async-signal-safe; between fork and exec nothing else runs.
    unsafe {
        command.pre_exec(|| {
            // If the rig itself is killed outright, the kernel stops the child too.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let child = command
        .args(args)
        .stdin(Stdio::null())
        .stdout(if stdout {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting the {name} ({})", exe.display()))?;
    Ok(Reaped::new(name, child))
}

/// Starts `px4-cas run --json --config CONFIG` logging to `log`, and waits until it runs;
/// returns it and the seconds of day of its "running" line.
fn start_daemon(exe: &Path, config: &Path, log: &Path) -> Result<(Reaped, Option<f64>)> {
    let started = Instant::now();
    let mut daemon = spawn(
        "daemon",
        exe,
        &[
            "run".into(),
            "--json".into(),
            "--config".into(),
            config.display().to_string(),
        ],
        log,
        true,
    )?;
    loop {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        if let Some(line) = text.lines().find(|l| l.contains("px4-cas running")) {
            let sod = line.split_whitespace().next().and_then(seconds_of_day);
            return Ok((daemon, sod));
        }
        if daemon.exited() || started.elapsed() > Duration::from_secs(10) {
            bail!(
                "the daemon did not start; its log ({}):\n{text}",
                log.display()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

impl Rig {
    /// Starts the daemon, waits until it runs, then the vehicle and the injector.
    pub fn start(spec: &RigSpec) -> Result<Rig> {
        std::fs::create_dir_all(&spec.out_dir)
            .with_context(|| format!("creating {}", spec.out_dir.display()))?;
        let out = |f: &str| spec.out_dir.join(f);
        let log = spec.recorder.clone().unwrap_or_else(|| out("flight.jsonl"));
        if spec.recorder.is_none() {
            let _ = std::fs::remove_file(&log);
        }
        let config = out("px4-cas.toml");
        std::fs::write(&config, daemon_config(spec, &log)?)
            .with_context(|| format!("writing {}", config.display()))?;
        let started = Instant::now();
        let (daemon, ready_sod) = start_daemon(&spec.exe, &config, &out("daemon.log"))?;
        // The vehicle boots half a period after a daemon tick, so that its 1 Hz HEARTBEAT
        // (which confirms every mode change) arrives mid-period, not at the decision; the
        // mission starts at a whole number of the daemon's seconds plus the phase, at least
        // two seconds after boot (telemetry and home reach everyone first).
        let ready = ready_sod.unwrap_or_else(now_seconds_of_day);
        let boot = ready + (now_seconds_of_day() - ready + 0.5).ceil() - 0.5;
        std::thread::sleep(Duration::from_secs_f64(
            (boot - now_seconds_of_day()).clamp(0.0, 1.0),
        ));
        let now = now_seconds_of_day();
        let start_after_s = (boot + 2.5 + spec.phase_s - now).max(0.0);
        let p = spec.ports;
        let vehicle_args = command_line(
            &[
                "vehicle",
                "--json",
                "--exit-when-done",
                "--onboard-port",
                &p.onboard.to_string(),
                "--onboard-remote",
                &p.daemon.to_string(),
                "--gcs-port",
                &p.vehicle_gcs.to_string(),
                "--gcs-remote",
                &p.gcs.to_string(),
                "--start-after-s",
                &format!("{start_after_s:.4}"),
                "--max-s",
                &format!("{}", spec.max_s),
            ],
            &spec.vehicle_args,
        );
        let vehicle = spawn(
            "vehicle",
            &spec.exe,
            &vehicle_args,
            &out("vehicle.log"),
            true,
        )?;
        let injector_args = command_line(
            &[
                "inject",
                "--json",
                "--scenario",
                spec.scenario.name(),
                "--seed",
                &spec.seed.to_string(),
                "--gcs-port",
                &p.gcs.to_string(),
            ],
            &spec.injector_args,
        );
        let injector = spawn(
            "injector",
            &spec.exe,
            &injector_args,
            &out("inject.log"),
            true,
        )?;
        Ok(Rig {
            daemon,
            vehicle,
            injector,
            log,
            started,
            exe: spec.exe.clone(),
            out_dir: spec.out_dir.clone(),
            daemons: 1,
        })
    }

    /// Starts the daemon again with the same configuration (its recorder appends to the
    /// same log), as systemd restarts it after a crash; the old one must have exited (or
    /// been killed: [`Reaped::kill`]). Logs to `daemon.N.log`; returns that path.
    pub fn restart_daemon(&mut self) -> Result<PathBuf> {
        anyhow::ensure!(self.daemon.exited(), "the daemon is still running");
        self.daemons += 1;
        let log = self.out_dir.join(format!("daemon.{}.log", self.daemons));
        let config = self.out_dir.join("px4-cas.toml");
        (self.daemon, _) = start_daemon(&self.exe, &config, &log)?;
        Ok(log)
    }

    /// Waits until the vehicle exits (mission done or its `--max-s`), `deadline` passes or
    /// `cancelled` says so; true if the vehicle exited on its own.
    pub fn wait_vehicle(&mut self, deadline: Duration, cancelled: &dyn Fn() -> bool) -> bool {
        loop {
            if self.vehicle.exited() {
                return true;
            }
            if self.started.elapsed() >= deadline || cancelled() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Stops everything (vehicle, injector, then the daemon, which hands back first) and
    /// returns their JSON summaries (null where a process printed none).
    pub fn finish(mut self) -> Finished {
        let grace = Duration::from_secs(5);
        let parse = |s: String| serde_json::from_str(&s).unwrap_or(serde_json::Value::Null);
        let vehicle = parse(self.vehicle.stop(grace));
        let injector = parse(self.injector.stop(grace));
        let daemon_peak_rss_kib = self.daemon.peak_rss_kib();
        let daemon = parse(self.daemon.stop(grace));
        Finished {
            daemon_peak_rss_kib,
            vehicle,
            injector,
            daemon,
            wall_s: self.started.elapsed().as_secs_f64(),
            log: self.log.clone(),
        }
    }
}

/// The processes' own accounts of a flight.
#[derive(Clone, Debug)]
pub struct Finished {
    pub vehicle: serde_json::Value,
    pub injector: serde_json::Value,
    pub daemon: serde_json::Value,
    /// The daemon's peak resident memory (VmHWM) just before it was stopped, KiB.
    pub daemon_peak_rss_kib: Option<u64>,
    pub wall_s: f64,
    pub log: PathBuf,
}

/// A child's arguments: the rig's own, then the spec's extra ones (fault hooks, a flood).
fn command_line(own: &[&str], extra: &[String]) -> Vec<String> {
    own.iter()
        .map(|s| s.to_string())
        .chain(extra.iter().cloned())
        .collect()
}

/// p-th quantile (0–1) of `v` by nearest rank; `None` when empty.
pub fn quantile(v: &[f64], p: f64) -> Option<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(f64::total_cmp);
    let rank = ((p * s.len() as f64).ceil() as usize).clamp(1, s.len());
    Some(s[rank - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_and_quantiles() {
        assert_eq!(seconds_of_day("2026-12-14T22:11:10.5Z"), Some(79_870.5));
        assert_eq!(seconds_of_day("garbage"), None);
        let v = [3.0, 1.0, 2.0, 4.0];
        assert_eq!(quantile(&v, 0.5), Some(2.0));
        assert_eq!(quantile(&v, 0.99), Some(4.0));
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn ports_in_use_are_refused_clearly() {
        let taken = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = taken.local_addr().unwrap().port();
        let e = Ports::choose(Some(port)).unwrap_err().to_string();
        assert!(
            e.contains(&format!("127.0.0.1:{port}")) && e.contains("in use"),
            "{e}"
        );
        let p = Ports::choose(None).unwrap();
        assert!(p.daemon != p.onboard && p.gcs != 0);
    }
}
