//! The tokio shell around the state machine: links, timers, signals, the recorder file and
//! systemd notification — and nothing else (ARCHITECTURE.md rule 2).
//!
//! One task per link receives raw frames (the mavlink crate's `recv_raw()` is cancel-safe
//! in practice) and one writer task per link sends, fed by a channel, because `send_raw()`
//! is not cancel-safe. The main loop is the only owner of the [`Daemon`] and of the
//! [`Gate`]: each frame passes the gate (signature, allowed sender) with the wall time, then
//! goes to the daemon with the monotonic time since start; every outgoing message is
//! encoded (and signed) by the gate. The daemon is polled every [`POLL_PERIOD`]. A SIGTERM
//! or SIGINT hands OFFBOARD back first ([`Daemon::shutdown`]: to the mission, or after the
//! manoeuvre against a near intruder, bounded by `offboard.shutdown_finish_s` and
//! `offboard.shutdown_timeout_s`), then the writers drain, the recorder is already flushed
//! line by line, and `run` returns.
//!
//! A recorder that cannot write (a full disk) does not stop the daemon: it is reported once
//! as an error log line and a STATUSTEXT when writing stops and once when it works again,
//! its backlog waits in memory (`daemon::recorder`), and the summary counts what was lost.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use mavlink::dialects::common::{MavMessage, MavSeverity};
use mavlink::{AsyncMavConnection, MAVLinkMessageRaw, MavlinkVersion};
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};

use super::config::DaemonConfig;
use super::gate::{Gate, LinkCounters, TRAFFIC_MESSAGE_IDS};
use super::machine::{Daemon, Dest, Outputs};
use super::messages::StatusTexts;
use super::px4_settings::SettingsReport;
use super::recorder::{Health, Recorder, RecorderStats, BACKLOG_RECORDS};
use super::traffic::Rejections;
use crate::encounter::policy::EncounterPolicy;

/// How often the state machine is polled: 50 Hz, so the 10 Hz setpoint stream keeps its
/// rate within one poll and the 0.5 s watchdog acts within 20 ms of its deadline.
pub const POLL_PERIOD: Duration = Duration::from_millis(20);

/// Messages waiting for a link's writer before new ones are dropped (a stalled serial
/// link must not stall the daemon).
const WRITE_QUEUE: usize = 256;

/// The receive channel to the main loop, shared by every link's receiver.
const RECEIVE_QUEUE: usize = 1024;

/// Slots of the receive channel that ADS-B traffic may not take: kept for the autopilot's
/// telemetry, HEARTBEATs and acks (docs/safety.md, "Bounded resources").
const TELEMETRY_RESERVE: usize = 256;

/// What the daemon did, for `px4-cas run --json`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Summary {
    /// Messages handed to the state machine (the frames every gate let through).
    pub received: u64,
    pub sent: u64,
    pub dropped: u64,
    /// Traffic messages (ADSB_VEHICLE, Remote ID) shed before the main loop because the
    /// receive queue was busy.
    pub traffic_shed: u64,
    /// What the traffic table refused, by reason.
    pub rejected: Rejections,
    /// PX4's failsafe settings as last read, and their hazards.
    pub px4_settings: SettingsReport,
    pub ticks: u64,
    pub notices: u64,
    pub settled_on_exit: bool,
    pub recorder: String,
    /// Per link, in the order of the configuration (the autopilot first).
    pub links: Vec<LinkCounters>,
    /// Recorder lines written and lost (ticks = written + lost).
    pub records: RecorderStats,
}

struct Received {
    link: usize,
    frame: MAVLinkMessageRaw,
}

/// The wall time, for signatures (their timestamps count from 2015 in UTC).
fn wall_time() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
}

type Link = Arc<mavlink::AsyncConnection<MavMessage>>;

async fn connect(address: &str) -> Result<Link> {
    let mut link = mavlink::connect_async::<MavMessage>(address)
        .await
        .with_context(|| format!("opening link {address}"))?;
    link.set_protocol_version(MavlinkVersion::V2);
    Ok(Arc::new(link))
}

/// Receives raw frames from `link` until the channel closes; errors are logged and skipped.
///
/// Under a flood the main loop falls behind and the channel fills. Traffic is shed first:
/// traffic (ADSB_VEHICLE, OPEN_DRONE_ID_LOCATION, OPEN_DRONE_ID_BASIC_ID:
/// [`TRAFFIC_MESSAGE_IDS`]) never waits and never takes the last [`TELEMETRY_RESERVE`] slots (it is
/// dropped and counted in `shed`), so this task keeps draining the socket and the kernel
/// does not drop the autopilot's telemetry for us; everything else waits for a slot.
async fn receive(
    link: usize,
    address: String,
    connection: Link,
    to: mpsc::Sender<Received>,
    shed: Arc<AtomicU64>,
) {
    loop {
        match connection.recv_raw().await {
            Ok(frame) => {
                if let Some(waits) = offer_traffic(&to, Received { link, frame }, &shed) {
                    if to.send(waits).await.is_err() {
                        return;
                    }
                }
            }
            Err(e) => {
                tracing::debug!(link, %address, error = %e, "receive error");
                // A dead serial port or a closed TCP peer would otherwise spin.
                tokio::time::sleep(POLL_PERIOD).await;
            }
        }
    }
}

/// Queues a traffic frame ([`TRAFFIC_MESSAGE_IDS`]) without waiting, or sheds and counts it when the channel is
/// down to its [`TELEMETRY_RESERVE`]; gives back any other frame, which is to wait. (Shed
/// before the gate: a flood costs no signature checks.)
fn offer_traffic(
    to: &mpsc::Sender<Received>,
    received: Received,
    shed: &AtomicU64,
) -> Option<Received> {
    if !TRAFFIC_MESSAGE_IDS.contains(&received.frame.message_id()) {
        return Some(received);
    }
    if to.capacity() <= TELEMETRY_RESERVE || to.try_send(received).is_err() {
        shed.fetch_add(1, Ordering::Relaxed);
    }
    None
}

/// Sends the frames that arrive on `from` until the channel closes.
async fn write(link: Link, mut from: mpsc::Receiver<MAVLinkMessageRaw>) {
    while let Some(frame) = from.recv().await {
        if let Err(e) = link.send_raw(&frame).await {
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
    writers: Vec<mpsc::Sender<MAVLinkMessageRaw>>,
    gate: Gate,
    recorder: Recorder,
    summary: Summary,
    /// The recorder's reports made before anyone was heard (a `udpin` link has nowhere to
    /// send yet: at start-up a full disk is found before PX4 talks), sent once someone is.
    held: Vec<MavMessage>,
    /// Numbers the shell's own chunked STATUSTEXTs (the recorder's reports).
    texts: StatusTexts,
}

impl Dispatch {
    fn send(&mut self, to: Dest, message: &MavMessage) {
        let unix = wall_time();
        let links = match to {
            Dest::Autopilot => 0..1,
            Dest::All => 0..self.writers.len(),
        };
        for link in links {
            let frame = self.gate.encode(link, unix, message);
            match self.writers[link].try_send(frame) {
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
        for message in self.texts.encode(severity, &text) {
            if self.summary.received > 0 {
                self.send(Dest::All, &message);
            } else {
                self.held.push(message);
            }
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
    let gate = Gate::new(&config).map_err(anyhow::Error::msg)?;
    let (to_core, mut received) = mpsc::channel::<Received>(RECEIVE_QUEUE);
    let shed = Arc::new(AtomicU64::new(0));
    let mut writers = vec![];
    let mut tasks = vec![];
    for (index, link) in config.links.all().enumerate() {
        let address = &link.address;
        let connection = connect(address).await?;
        let (tx, rx) = mpsc::channel(WRITE_QUEUE);
        writers.push(tx);
        tasks.push(tokio::spawn(write(connection.clone(), rx)));
        tokio::spawn(receive(
            index,
            address.clone(),
            connection,
            to_core.clone(),
            shed.clone(),
        ));
        tracing::info!(link = index, %address, signing = ?link.signing, "link open");
    }
    drop(to_core);

    let mut daemon = Daemon::new(&config, policy);
    let mut dispatch = Dispatch {
        writers,
        gate,
        summary: Summary {
            recorder: recorder.path().display().to_string(),
            ..Summary::default()
        },
        recorder,
        held: vec![],
        texts: StatusTexts::default(),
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

    let mut stop_signal = "";
    loop {
        tokio::select! {
            Some(r) = received.recv() => {
                if let Ok((sender, message)) = dispatch.gate.admit(r.link, wall_time(), &r.frame) {
                    dispatch.summary.received += 1;
                    daemon.handle(start.elapsed(), sender, &message, &mut out);
                }
            }
            _ = poll.tick() => {
                daemon.poll(start.elapsed(), &mut out);
                systemd.pet(Instant::now());
                if let Some(line) = dispatch.gate.report(start.elapsed().as_secs_f64()) {
                    tracing::warn!("frames dropped or unsigned: {line}");
                }
            }
            _ = sigterm.recv(), if stop_by.is_none() => {
                stop_signal = "SIGTERM";
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
                let plan = daemon.shutdown(start.elapsed(), &mut out);
                tracing::info!(?plan, "SIGTERM: handing back and stopping");
                stop_by = Some(Instant::now() + Duration::from_secs_f64(plan.budget_s(config.offboard.shutdown_timeout_s)));
            }
            _ = sigint.recv(), if stop_by.is_none() => {
                stop_signal = "SIGINT";
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
                let plan = daemon.shutdown(start.elapsed(), &mut out);
                tracing::info!(?plan, "SIGINT: handing back and stopping");
                stop_by = Some(Instant::now() + Duration::from_secs_f64(plan.budget_s(config.offboard.shutdown_timeout_s)));
            }
        }
        dispatch.take(&mut out);
        if let Some(deadline) = stop_by {
            let settled = daemon.settled();
            if settled || Instant::now() >= deadline {
                dispatch.summary.settled_on_exit = settled;
                let why = if settled {
                    stop_signal.to_string()
                } else {
                    format!("{stop_signal}, hand-back unconfirmed")
                };
                daemon.farewell(&why, &mut out);
                dispatch.take(&mut out);
                if !settled {
                    tracing::error!("shutdown timeout: PX4 did not confirm the mode handed back to; its offboard-loss failsafe takes over");
                }
                break;
            }
        }
    }
    // Let the writers send what is queued (bounded: a stuck link does not hold the exit).
    let Dispatch {
        writers,
        gate,
        mut summary,
        mut recorder,
        ..
    } = dispatch;
    summary.traffic_shed = shed.load(Ordering::Relaxed);
    summary.rejected = daemon.traffic.rejected();
    summary.px4_settings = daemon.settings.report();
    summary.links = gate.counters();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::signing;
    use mavlink::dialects::common::{
        ADSB_VEHICLE_DATA, ATTITUDE_DATA, OPEN_DRONE_ID_BASIC_ID_DATA, OPEN_DRONE_ID_LOCATION_DATA,
    };
    use mavlink::MavHeader;

    fn from_px4(message: MavMessage) -> Received {
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        Received {
            link: 0,
            frame: MAVLinkMessageRaw::V2(signing::frame(header, &message, None)),
        }
    }

    #[test]
    fn traffic_is_shed_before_it_takes_the_telemetry_reserve() {
        let (to, _main_loop) = mpsc::channel::<Received>(RECEIVE_QUEUE);
        let shed = AtomicU64::new(0);
        // ADS-B and Remote ID alike.
        let traffic = |k: usize| {
            from_px4(match k % 3 {
                0 => MavMessage::ADSB_VEHICLE(ADSB_VEHICLE_DATA::default()),
                1 => MavMessage::OPEN_DRONE_ID_LOCATION(OPEN_DRONE_ID_LOCATION_DATA::default()),
                _ => MavMessage::OPEN_DRONE_ID_BASIC_ID(OPEN_DRONE_ID_BASIC_ID_DATA::default()),
            })
        };
        for k in 0..RECEIVE_QUEUE {
            assert!(
                offer_traffic(&to, traffic(k), &shed).is_none(),
                "never waits"
            );
        }
        let queued = RECEIVE_QUEUE - to.capacity();
        assert_eq!(queued, RECEIVE_QUEUE - TELEMETRY_RESERVE);
        assert_eq!(shed.load(Ordering::Relaxed), TELEMETRY_RESERVE as u64);
        // Telemetry is given back to wait for a slot, and the reserve has room for it.
        let attitude = from_px4(MavMessage::ATTITUDE(ATTITUDE_DATA::default()));
        let waits = offer_traffic(&to, attitude, &shed).expect("telemetry waits");
        assert!(to.try_send(waits).is_ok());
    }
}
