//! The bench's tokio shell: UDP links on 127.0.0.1 that lock onto the first peer they hear,
//! as PX4's do, around a sans-IO core (the vehicle or the injector) — and nothing else.
//!
//! A link starts sending to its configured remote (PX4 SITL's `-o` port), if it has one;
//! the first datagram it receives fixes the peer for good, and from then on everything goes
//! there (MAVLINK.md, "Seen on real PX4 SITL"). Messages from other addresses are still
//! read, as PX4 reads them. One task per socket receives; the main loop owns the core,
//! hands it each message with the monotonic time since start, polls it every
//! `poll_period`, and sends what it returns. It ends when the core is finished, at the
//! deadline, or on SIGTERM/SIGINT.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use tokio::net::UdpSocket;
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};

use crate::daemon::Sender;

/// A sans-IO core the shell drives. Links are numbered as in the slice given to [`run`].
pub trait Core {
    fn handle(
        &mut self,
        now: Duration,
        link: usize,
        from: Sender,
        message: &MavMessage,
        out: &mut Vec<(usize, MavMessage)>,
    );
    fn poll(&mut self, now: Duration, out: &mut Vec<(usize, MavMessage)>);
    /// True when the core's work is done and the shell may return.
    fn finished(&self) -> bool;
}

/// One UDP link.
#[derive(Clone, Debug)]
pub struct LinkSpec {
    /// Its name in errors, e.g. "onboard".
    pub name: &'static str,
    pub bind: SocketAddr,
    /// Where to send before any peer has been heard.
    pub remote: Option<SocketAddr>,
}

/// Why [`run`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Ended {
    Finished,
    Deadline,
    Signal,
}

struct Datagram {
    link: usize,
    from: SocketAddr,
    frames: Vec<(MavHeader, MavMessage)>,
}

async fn receive(link: usize, socket: Arc<UdpSocket>, to: mpsc::Sender<Datagram>) {
    let mut buf = vec![0u8; 65_536];
    loop {
        let Ok((n, from)) = socket.recv_from(&mut buf).await else {
            // ICMP "port unreachable" surfaces here on Linux; the peer may come later.
            tokio::time::sleep(Duration::from_millis(5)).await;
            continue;
        };
        // A datagram may carry several frames (PX4 packs them).
        let mut reader = MavlinkReader::new(&buf[..n]);
        let mut frames = vec![];
        while let Ok(frame) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
            frames.push(frame);
        }
        if to.send(Datagram { link, from, frames }).await.is_err() {
            return;
        }
    }
}

/// Binds every link and runs `core` until it is finished, `deadline` passes, or a signal.
pub async fn run<C: Core>(
    core: &mut C,
    links: &[LinkSpec],
    ids: Sender,
    poll_period: Duration,
    deadline: Option<Duration>,
) -> Result<Ended> {
    let mut sockets = vec![];
    let (to_core, mut received) = mpsc::channel::<Datagram>(1024);
    for (index, spec) in links.iter().enumerate() {
        let socket = UdpSocket::bind(spec.bind).await.with_context(|| {
            format!(
                "binding the {} link to UDP {}: the port is in use (PX4 SITL, another bench \
                 vehicle or injector?) — pick another port",
                spec.name, spec.bind
            )
        })?;
        let socket = Arc::new(socket);
        tokio::spawn(receive(index, socket.clone(), to_core.clone()));
        sockets.push(socket);
    }
    drop(to_core);
    let mut peers: Vec<Option<SocketAddr>> = vec![None; links.len()];
    let mut sequence = vec![0u8; links.len()];
    let mut sigterm = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
    let mut sigint = signal(SignalKind::interrupt()).context("installing the SIGINT handler")?;
    let mut poll = tokio::time::interval(poll_period);
    poll.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let start = Instant::now();
    let mut out = vec![];
    let mut buf = vec![];
    loop {
        tokio::select! {
            Some(d) = received.recv() => {
                peers[d.link].get_or_insert(d.from);
                for (header, message) in &d.frames {
                    let Ok(system_id) = u8::try_from(header.system_id) else { continue };
                    let from = Sender { system_id, component_id: header.component_id };
                    core.handle(start.elapsed(), d.link, from, message, &mut out);
                }
            }
            _ = poll.tick() => core.poll(start.elapsed(), &mut out),
            _ = sigterm.recv() => return Ok(Ended::Signal),
            _ = sigint.recv() => return Ok(Ended::Signal),
        }
        for (link, message) in out.drain(..) {
            let Some(to) = peers[link].or(links[link].remote) else {
                continue;
            };
            let header = MavHeader {
                system_id: ids.system_id.into(),
                component_id: ids.component_id,
                sequence: sequence[link],
            };
            sequence[link] = sequence[link].wrapping_add(1);
            buf.clear();
            if mavlink::write_v2_msg(&mut buf, header, &message).is_ok() {
                // Refused while nobody listens there yet: PX4 keeps sending too.
                let _ = sockets[link].send_to(&buf, to).await;
            }
        }
        if core.finished() {
            return Ok(Ended::Finished);
        }
        if deadline.is_some_and(|d| start.elapsed() >= d) {
            return Ok(Ended::Deadline);
        }
    }
}
