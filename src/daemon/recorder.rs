//! The flight recorder file: one JSON line per decision tick, size-bounded.
//!
//! Each line goes to the kernel in one `write` as soon as it exists (no user-space buffer),
//! so a killed process loses at most the line in progress. When the file would pass
//! `max_bytes` it is rotated like logrotate does: `F` → `F.1` → … → `F.keep`, the oldest
//! dropped, so the recorder never fills the companion computer's disk.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use super::config::Recorder as Settings;
use super::record::TickRecord;

pub struct Recorder {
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

impl Recorder {
    /// Opens (appending to) the recorder file, creating its directory if needed.
    pub fn open(settings: &Settings) -> io::Result<Recorder> {
        if let Some(dir) = settings.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let (file, size_bytes) = open(&settings.path)?;
        Ok(Recorder {
            path: settings.path.clone(),
            max_bytes: settings.max_bytes,
            keep: settings.keep,
            file,
            size_bytes,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one record as one line.
    pub fn write(&mut self, record: &TickRecord) -> io::Result<()> {
        let mut line = serde_json::to_vec(record).map_err(io::Error::other)?;
        line.push(b'\n');
        if self.size_bytes > 0 && self.size_bytes + line.len() as u64 > self.max_bytes {
            self.rotate()?;
        }
        self.file.write_all(&line)?;
        self.size_bytes += line.len() as u64;
        Ok(())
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
        r.write(&record(0.0)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let line: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
        assert_eq!(line["mode"], "AUTO.MISSION");
        for i in 1..200 {
            r.write(&record(f64::from(i))).unwrap();
        }
        for p in [path.clone(), numbered(&path, 1), numbered(&path, 2)] {
            let len = std::fs::metadata(&p).unwrap().len();
            assert!(len <= 4096, "{} is {len} bytes", p.display());
        }
        assert!(!numbered(&path, 3).exists(), "keep = 2");
        let last = std::fs::read_to_string(&path).unwrap();
        assert!(last.lines().last().unwrap().contains("\"t_s\":199.0"));
    }
}
