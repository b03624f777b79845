//! The tokio shell around the state machine: links, timers, signals, the recorder file and
//! systemd notification — and nothing else (ARCHITECTURE.md rule 2).
//!
//! One task per link receives (the mavlink crate's `recv()` is cancel-safe in practice) and
//! one writer task per link sends, fed by a channel, because `send()` is not cancel-safe.
//! The main loop is the only owner of the [`Daemon`]: it hands it each message with the
//! monotonic time since start and polls it every [`POLL_PERIOD`]. A SIGTERM or SIGINT hands
//! OFFBOARD back to the mission first (bounded by `offboard.shutdown_timeout_s`), then the
//! writers drain, the recorder is already flushed line by line, and `run` returns.
//!
//! A recorder that cannot write (a full disk) does not stop the daemon: it is reported once
//! as an error log line and a STATUSTEXT when writing stops and once when it works again,
//! its backlog waits in memory (`daemon::recorder`), and the summary counts what was lost.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use mavlink::dialects::common::{MavMessage, MavSeverity};
use mavlink::{AsyncMavConnection, MavHeader, MavlinkVersion};
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};

use super::config::DaemonConfig;
use super::machine::{Daemon, Dest, Outputs, Sender};
use super::messages::statustext;
use super::recorder::{Health, Recorder, RecorderStats, BACKLOG_RECORDS};
use crate::encounter::policy::EncounterPolicy;

/// How often the state machine is polled: 50 Hz, so the 10 Hz setpoint stream keeps its
/// rate within one poll and the 0.5 s watchdog acts within 20 ms of its deadline.
pub const POLL_PERIOD: Duration = Duration::from_millis(20);

/// Messages waiting for a link's writer before new ones are dropped (a stalled serial
/// link must not stall the daemon).
const WRITE_QUEUE: usize = 256;

/// What the daemon did, for `px4-cas run --json`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Summary {
    pub received: u64,
    pub sent: u64,
    pub dropped: u64,
    pub ticks: u64,
    pub notices: u64,
    pub settled_on_exit: bool,
    pub recorder: String,
    /// Recorder lines written and lost (ticks = written + lost).
    pub records: RecorderStats,
}

struct Received {
    sender: Sender,
    message: MavMessage,
}

type Link = Arc<mavlink::AsyncConnection<MavMessage>>;

async fn connect(address: &str) -> Result<Link> {
    let mut link = mavlink::connect_async::<MavMessage>(address)
        .await
        .with_context(|| format!("opening link {address}"))?;
    link.set_protocol_version(MavlinkVersion::V2);
    Ok(Arc::new(link))
}

/// Receives from `link` until the channel closes; errors are logged and skipped.
async fn receive(index: usize, address: String, link: Link, to: mpsc::Sender<Received>) {
    loop {
        match link.recv().await {
            Ok((header, message)) => {
                let Ok(system_id) = u8::try_from(header.system_id) else {
                    continue;
                };
                let sender = Sender {
                    system_id,
                    component_id: header.component_id,
                };
                if to.send(Received { sender, message }).await.is_err() {
                    return;
                }
            }
            Err(e) => {
                tracing::debug!(link = index, %address, error = %e, "receive error");
                // A dead serial port or a closed TCP peer would otherwise spin.
                tokio::time::sleep(POLL_PERIOD).await;
            }
        }
    }
}

/// Sends what arrives on `from` until the channel closes.
async fn write(link: Link, header: MavHeader, mut from: mpsc::Receiver<MavMessage>) {
    while let Some(message) = from.recv().await {
        if let Err(e) = link.send(&header, &message).await {
            tracing::debug!(error = %e, "send error");
        }
    }
}

fn log_notice(severity: MavSeverity, text: &str) {
    match severity {
        MavSeverity::MAV_SEVERITY_EMERGENCY
        | MavSeverity::MAV_SEVERITY_ALERT
        | MavSeverity::MAV_SEVERITY_CRITICAL
        | MavSeverity::MAV_SEVERITY_ERROR => tracing::error!("{text}"),
        MavSeverity::MAV_SEVERITY_WARNING => tracing::warn!("{text}"),
        _ => tracing::info!("{text}"),
    }
}

/// The shell's side of one batch of outputs.
struct Dispatch {
    writers: Vec<mpsc::Sender<MavMessage>>,
    recorder: Recorder,
    summary: Summary,
    /// The recorder's reports made before anyone was heard (a `udpin` link has nowhere to
    /// send yet: at start-up a full disk is found before PX4 talks), sent once someone is.
    held: Vec<MavMessage>,
}

impl Dispatch {
    fn send(&mut self, to: Dest, message: &MavMessage) {
        let links = match to {
            Dest::Autopilot => &self.writers[..1],
            Dest::All => &self.writers[..],
        };
        for w in links {
            match w.try_send(message.clone()) {
                Ok(()) => self.summary.sent += 1,
                Err(_) => self.summary.dropped += 1,
            }
        }
    }

    fn take(&mut self, out: &mut Outputs) {
        if self.summary.received > 0 {
            for message in std::mem::take(&mut self.held) {
                self.send(Dest::All, &message);
            }
        }
        for o in out.messages.drain(..) {
            self.send(o.to, &o.message);
        }
        for n in out.notices.drain(..) {
            self.summary.notices += 1;
            log_notice(n.severity, &n.text);
        }
        for r in out.records.drain(..) {
            self.summary.ticks += 1;
            if let Some(health) = self.recorder.record(&r) {
                self.report(health);
            }
        }
    }

    /// Says once, loudly, that the recorder stopped writing, and once that it works again.
    fn report(&mut self, health: Health) {
        let path = self.recorder.path().display().to_string();
        let (severity, text) = match health {
            Health::Failing(e) => {
                tracing::error!(
                    %path,
                    error = %e,
                    "flight recorder cannot write; flying on, keeping up to {BACKLOG_RECORDS} \
                     records in memory until it can"
                );
                (
                    MavSeverity::MAV_SEVERITY_ERROR,
                    "CAS: recorder write failed, flying on".to_string(),
                )
            }
            Health::Recovered { written, lost } => {
                tracing::warn!(
                    %path,
                    "flight recorder writing again: {written} waiting records written, {lost} lost"
                );
                (
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("CAS: recorder writing again, {lost} lost"),
                )
            }
        };
        let message = statustext(severity, &text);
        if self.summary.received > 0 {
            self.send(Dest::All, &message);
        } else {
            self.held.push(message);
        }
    }
}

/// Tells systemd we are alive, at half its watchdog period (no-op without NOTIFY_SOCKET).
struct SystemdWatchdog {
    every: Option<Duration>,
    last: Instant,
}

impl SystemdWatchdog {
    fn new() -> SystemdWatchdog {
        SystemdWatchdog {
            every: sd_notify::watchdog_enabled().map(|d| d / 2),
            last: Instant::now(),
        }
    }

    fn pet(&mut self, now: Instant) {
        if let Some(every) = self.every {
            if now - self.last >= every {
                self.last = now;
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
            }
        }
    }
}

/// Runs the daemon until SIGTERM/SIGINT.
pub async fn run(config: DaemonConfig, policy: Arc<EncounterPolicy>) -> Result<Summary> {
    let recorder = Recorder::open(&config.recorder).with_context(|| {
        format!(
            "opening the flight recorder {}",
            config.recorder.path.display()
        )
    })?;
    let addresses: Vec<String> = std::iter::once(config.links.autopilot.clone())
        .chain(config.links.extra.iter().cloned())
        .collect();
    let header = MavHeader {
        system_id: config.identity.system_id.into(),
        component_id: config.identity.component_id,
        sequence: 0,
    };
    let (to_core, mut received) = mpsc::channel::<Received>(1024);
    let mut writers = vec![];
    let mut tasks = vec![];
    for (index, address) in addresses.iter().enumerate() {
        let link = connect(address).await?;
        let (tx, rx) = mpsc::channel(WRITE_QUEUE);
        writers.push(tx);
        tasks.push(tokio::spawn(write(link.clone(), header, rx)));
        tokio::spawn(receive(index, address.clone(), link, to_core.clone()));
        tracing::info!(link = index, %address, "link open");
    }
    drop(to_core);

    let mut daemon = Daemon::new(&config, policy);
    let mut dispatch = Dispatch {
        writers,
        summary: Summary {
            recorder: recorder.path().display().to_string(),
            ..Summary::default()
        },
        recorder,
        held: vec![],
    };
    let mut out = Outputs::default();
    let mut sigterm = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
    let mut sigint = signal(SignalKind::interrupt()).context("installing the SIGINT handler")?;
    let mut poll = tokio::time::interval(POLL_PERIOD);
    poll.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut systemd = SystemdWatchdog::new();
    let start = Instant::now();
    let mut stop_by: Option<Instant> = None;
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
    tracing::info!(mode = ?config.mode, "px4-cas running");

    loop {
        tokio::select! {
            Some(r) = received.recv() => {
                dispatch.summary.received += 1;
                daemon.handle(start.elapsed(), r.sender, &r.message, &mut out);
            }
            _ = poll.tick() => {
                daemon.poll(start.elapsed(), &mut out);
                systemd.pet(Instant::now());
            }
            _ = sigterm.recv(), if stop_by.is_none() => {
                stop_by = Some(Instant::now() + Duration::from_secs_f64(config.offboard.shutdown_timeout_s));
                tracing::info!("SIGTERM: handing back and stopping");
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
                daemon.shutdown(start.elapsed(), &mut out);
            }
            _ = sigint.recv(), if stop_by.is_none() => {
                stop_by = Some(Instant::now() + Duration::from_secs_f64(config.offboard.shutdown_timeout_s));
                tracing::info!("SIGINT: handing back and stopping");
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
                daemon.shutdown(start.elapsed(), &mut out);
            }
        }
        dispatch.take(&mut out);
        if let Some(deadline) = stop_by {
            let settled = daemon.settled();
            if settled || Instant::now() >= deadline {
                dispatch.summary.settled_on_exit = settled;
                if !settled {
                    tracing::error!("shutdown timeout: PX4 did not confirm the mission mode; its offboard-loss failsafe takes over");
                }
                break;
            }
        }
    }
    // Let the writers send what is queued (bounded: a stuck link does not hold the exit).
    let Dispatch {
        writers,
        mut summary,
        mut recorder,
        ..
    } = dispatch;
    drop(writers);
    summary.records = recorder.finish();
    if summary.records.lost > 0 {
        tracing::error!(
            path = %recorder.path().display(),
            "flight recorder: {} of {} records could not be written",
            summary.records.lost,
            summary.ticks
        );
    }
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_millis(500), t).await;
    }
    tracing::info!(?summary, "px4-cas stopped");
    Ok(summary)
}
