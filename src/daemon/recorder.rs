//! The flight recorder: one JSON line per decision tick into a size-bounded file, and what
//! happens when the file cannot take them (a full disk, a failing card).
//!
//! Each line goes to the kernel in one `write` as soon as it exists (no user-space buffer),
//! so a killed process loses at most the line in progress. A write that gets only part of
//! a line in (the disk filled up mid-line) is taken back by truncating the file to the last
//! whole line, so the log never holds a torn line in its middle. When the file would pass
//! `max_bytes` it is rotated like logrotate does: `F` → `F.1` → … → `F.keep`, the oldest
//! dropped, so the recorder never fills the companion computer's disk.
//!
//! A line that cannot be written waits in memory, in order, with the ones after it; every
//! new record first retries the oldest waiting line, so when space returns the backlog is
//! written in the order it was recorded. The backlog is bounded ([`BACKLOG_RECORDS`]): past
//! that the oldest waiting record is dropped and counted lost, as are those still waiting
//! when the daemon exits. Flying matters more than the log: nothing here blocks or fails
//! the daemon, it tells the shell when writing stops and starts again ([`Health`]).

use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use super::config::Recorder as Settings;
use super::record::TickRecord;

/// Records kept in memory while the file cannot take them: an hour of 1 Hz ticks, a few MB.
pub const BACKLOG_RECORDS: usize = 3600;

/// Where the recorder's lines go: the rotating file, or a test's stand-in.
pub trait Sink {
    /// Appends one whole line, or nothing of it, and says why not.
    fn append(&mut self, line: &[u8]) -> io::Result<()>;
}

/// The recorder file, rotated at `max_bytes`.
pub struct RotatingFile {
    path: PathBuf,
    max_bytes: u64,
    keep: u32,
    file: File,
    size_bytes: u64,
}

fn open(path: &Path) -> io::Result<(File, u64)> {
    let file = OpenOptions::new().create(true).append(true).open(path)?;
    let size = file.metadata()?.len();
    Ok((file, size))
}

fn numbered(path: &Path, n: u32) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(format!(".{n}"));
    PathBuf::from(s)
}

impl RotatingFile {
    /// Opens (appending to) the recorder file, creating its directory if needed.
    pub fn open(settings: &Settings) -> io::Result<RotatingFile> {
        if let Some(dir) = settings.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let (file, size_bytes) = open(&settings.path)?;
        Ok(RotatingFile {
            path: settings.path.clone(),
            max_bytes: settings.max_bytes,
            keep: settings.keep,
            file,
            size_bytes,
        })
    }

    fn rotate(&mut self) -> io::Result<()> {
        let oldest = numbered(&self.path, self.keep);
        if oldest.exists() {
            std::fs::remove_file(&oldest)?;
        }
        for n in (1..self.keep).rev() {
            let from = numbered(&self.path, n);
            if from.exists() {
                std::fs::rename(&from, numbered(&self.path, n + 1))?;
            }
        }
        std::fs::rename(&self.path, numbered(&self.path, 1))?;
        (self.file, self.size_bytes) = open(&self.path)?;
        Ok(())
    }
}

impl Sink for RotatingFile {
    fn append(&mut self, line: &[u8]) -> io::Result<()> {
        if self.size_bytes > 0 && self.size_bytes + line.len() as u64 > self.max_bytes {
            self.rotate()?;
        }
        let written = self.file.write(line)?;
        if written < line.len() {
            // Part of the line went in before the disk filled: take it back, so that the
            // retry appends the whole line after the last whole one.
            self.file.set_len(self.size_bytes).map_err(|e| {
                io::Error::new(
                    e.kind(),
                    format!(
                        "{} of {} bytes written and the torn line could not be truncated: {e}",
                        written,
                        line.len()
                    ),
                )
            })?;
            return Err(io::Error::new(
                io::ErrorKind::StorageFull,
                format!("{written} of {} bytes written", line.len()),
            ));
        }
        self.size_bytes += line.len() as u64;
        Ok(())
    }
}

/// What the recorder did, for the daemon's summary.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecorderStats {
    /// Records written to the file.
    pub written: u64,
    /// Records never written: dropped from a full backlog, or still waiting at exit.
    pub lost: u64,
    /// Records waiting in memory now.
    pub waiting: usize,
    /// The most that ever waited.
    pub waiting_peak: usize,
    /// Times writing stopped (each is reported once).
    pub outages: u64,
}

/// A change in whether the recorder can write, to be reported once.
#[derive(Debug)]
pub enum Health {
    /// Writing stopped: the first error of an outage.
    Failing(io::Error),
    /// Writing works again and the backlog is on disk; `lost` records did not make it.
    Recovered { written: usize, lost: u64 },
}

/// The flight recorder: records to lines, lines to the sink, a backlog while it fails.
pub struct Recorder<S = RotatingFile> {
    sink: S,
    path: PathBuf,
    backlog: VecDeque<Vec<u8>>,
    backlog_max: usize,
    stats: RecorderStats,
    /// Since the current outage began: records written out of the backlog, and lost.
    outage: Option<(usize, u64)>,
}

impl Recorder<RotatingFile> {
    /// The recorder file of `settings`, opened for appending.
    pub fn open(settings: &Settings) -> io::Result<Recorder> {
        Ok(Recorder::new(
            RotatingFile::open(settings)?,
            &settings.path,
            BACKLOG_RECORDS,
        ))
    }
}

impl<S: Sink> Recorder<S> {
    /// A recorder writing to `sink` (named `path` in reports), keeping up to `backlog_max`
    /// records in memory while it fails.
    pub fn new(sink: S, path: &Path, backlog_max: usize) -> Recorder<S> {
        Recorder {
            sink,
            path: path.to_path_buf(),
            backlog: VecDeque::new(),
            backlog_max: backlog_max.max(1),
            stats: RecorderStats::default(),
            outage: None,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn stats(&self) -> RecorderStats {
        RecorderStats {
            waiting: self.backlog.len(),
            ..self.stats.clone()
        }
    }

    /// Records one tick: queues its line behind any waiting ones and writes what it can.
    /// Returns a change of health, if this record brought one.
    pub fn record(&mut self, record: &TickRecord) -> Option<Health> {
        let mut line = match serde_json::to_vec(record) {
            Ok(line) => line,
            Err(e) => {
                // Not reachable with the record's plain fields (NaN becomes null); counted
                // and reported like a failed write, never a panic.
                self.stats.lost += 1;
                return self.fail(io::Error::other(e), 1);
            }
        };
        line.push(b'\n');
        self.backlog.push_back(line);
        let health = self.flush();
        if self.backlog.len() > self.backlog_max {
            self.backlog.pop_front();
            self.stats.lost += 1;
            if let Some((_, lost)) = self.outage.as_mut() {
                *lost += 1;
            }
        }
        self.stats.waiting_peak = self.stats.waiting_peak.max(self.backlog.len());
        health
    }

    /// Writes waiting lines, oldest first, until one fails or none is left.
    fn flush(&mut self) -> Option<Health> {
        while let Some(line) = self.backlog.front() {
            if let Err(e) = self.sink.append(line) {
                return self.fail(e, 0);
            }
            self.backlog.pop_front();
            self.stats.written += 1;
            if let Some((written, _)) = self.outage.as_mut() {
                *written += 1;
            }
        }
        self.outage
            .take()
            .map(|(written, lost)| Health::Recovered { written, lost })
    }

    /// An outage begins with `e` (reported), or goes on (not reported again); `lost` records
    /// are counted against it.
    fn fail(&mut self, e: io::Error, lost: u64) -> Option<Health> {
        if let Some((_, lost_so_far)) = self.outage.as_mut() {
            *lost_so_far += lost;
            return None;
        }
        self.outage = Some((0, lost));
        self.stats.outages += 1;
        Some(Health::Failing(e))
    }

    /// At exit: one last try, then whatever still waits is lost.
    pub fn finish(&mut self) -> RecorderStats {
        let _ = self.flush();
        self.stats.lost += self.backlog.len() as u64;
        self.backlog.clear();
        self.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::record::WatchdogRecord;

    fn record(t_s: f64) -> TickRecord {
        TickRecord {
            t_s,
            late_s: 0.0,
            advisory: false,
            mode: Some("AUTO.MISSION".into()),
            armed: true,
            mission_item: None,
            own: None,
            own_local: None,
            own_up_m: None,
            tracks: vec![],
            threat: None,
            observation: None,
            node: None,
            action: None,
            setpoint: None,
            control: "idle",
            passive: None,
            watchdog: WatchdogRecord {
                telemetry_age_s: None,
                link_age_s: None,
                tripped: None,
            },
            rejected: Default::default(),
            notices: vec![],
        }
    }

    #[test]
    fn lines_are_written_at_once_and_rotation_bounds_the_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("logs/flight.jsonl");
        let settings = Settings {
            path: path.clone(),
            max_bytes: 4096,
            keep: 2,
        };
        let mut r = Recorder::open(&settings).unwrap();
        assert!(r.record(&record(0.0)).is_none());
        let text = std::fs::read_to_string(&path).unwrap();
        let line: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
        assert_eq!(line["mode"], "AUTO.MISSION");
        for i in 1..200 {
            assert!(r.record(&record(f64::from(i))).is_none());
        }
        for p in [path.clone(), numbered(&path, 1), numbered(&path, 2)] {
            let len = std::fs::metadata(&p).unwrap().len();
            assert!(len <= 4096, "{} is {len} bytes", p.display());
        }
        assert!(!numbered(&path, 3).exists(), "keep = 2");
        let last = std::fs::read_to_string(&path).unwrap();
        assert!(last.lines().last().unwrap().contains("\"t_s\":199.0"));
        assert_eq!(r.finish().written, 200);
    }

    /// A disk that is full while `full` says so, and takes part of a line when it fills up.
    struct Disk {
        bytes: Vec<u8>,
        full: bool,
    }

    fn disk(full: bool) -> Disk {
        Disk {
            bytes: vec![],
            full,
        }
    }

    impl Sink for &mut Disk {
        fn append(&mut self, line: &[u8]) -> io::Result<()> {
            if self.full {
                return Err(io::Error::from(io::ErrorKind::StorageFull));
            }
            self.bytes.extend_from_slice(line);
            Ok(())
        }
    }

    #[test]
    fn a_full_disk_is_reported_once_and_the_backlog_is_written_in_order_when_space_returns() {
        let mut disk = disk(false);
        let mut r = Recorder::new(&mut disk, Path::new("/var/log/px4-cas/flight.jsonl"), 5);
        assert!(r.record(&record(0.0)).is_none());
        r.sink.full = true;
        assert!(
            matches!(r.record(&record(1.0)), Some(Health::Failing(e)) if e.kind() == io::ErrorKind::StorageFull)
        );
        for t in 2..=6 {
            assert!(
                r.record(&record(f64::from(t))).is_none(),
                "reported once, not per line"
            );
        }
        // Records 1–6 waited; the backlog holds 5, so record 1 was dropped.
        assert_eq!((r.stats().waiting, r.stats().lost), (5, 1));
        r.sink.full = false;
        match r.record(&record(7.0)) {
            Some(Health::Recovered { written, lost }) => assert_eq!((written, lost), (6, 1)),
            other => panic!("{other:?}"),
        }
        let stats = r.finish();
        assert_eq!(
            stats,
            RecorderStats {
                written: 7,
                lost: 1,
                waiting: 0,
                waiting_peak: 5,
                outages: 1
            }
        );
        let text = String::from_utf8(disk.bytes.clone()).unwrap();
        let times: Vec<f64> = text
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()["t_s"]
                    .as_f64()
                    .unwrap()
            })
            .collect();
        assert_eq!(times, [0.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
        let params = crate::encounter::params::ModelParams::default();
        let analysis = crate::bench::analysis::analyze(&text, &params).unwrap();
        assert_eq!((analysis.lines, analysis.truncated), (7, None));
    }

    #[test]
    fn records_still_waiting_at_exit_are_counted_lost() {
        let mut disk = disk(true);
        let mut r = Recorder::new(&mut disk, Path::new("/dev/full"), 100);
        assert!(matches!(r.record(&record(0.0)), Some(Health::Failing(_))));
        r.record(&record(1.0));
        let stats = r.finish();
        assert_eq!((stats.written, stats.lost, stats.outages), (0, 2, 1));
    }

    #[test]
    fn dev_full_refuses_every_line_without_tearing_one() {
        let settings = Settings {
            path: "/dev/full".into(),
            max_bytes: 4096,
            keep: 1,
        };
        let mut file = RotatingFile::open(&settings).unwrap();
        let e = file.append(b"{}\n").unwrap_err();
        assert_eq!(e.raw_os_error(), Some(libc::ENOSPC), "{e}");
    }
}
