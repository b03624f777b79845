//! MAVLink 2 message signing (mavlink.io/en/guide/message_signing.html), sans-IO.
//!
//! The mavlink crate can sign and check on the connection itself, but then it drops every
//! bad frame silently and we could not count what an attacker tried. So the shell receives
//! raw frames and asks a [`Verifier`] (one per link) what each one is, and frames going out
//! are signed by a [`Signer`] before `send_raw`. Both take the wall time as a parameter
//! ([`timestamp_10us`]), so the tests drive them with a simulated clock. The SHA-256 itself
//! is the crate's (`MAVLinkV2MessageRaw::calculate_signature`).
//!
//! The key comes from a file ([`Key::read`]) that only its owner may read.

use std::collections::HashMap;
use std::fmt;
use std::io::{Read as _, Write as _};
use std::os::unix::fs::{OpenOptionsExt as _, PermissionsExt as _};
use std::path::Path;
use std::time::Duration;

use mavlink::consts::v2::{IFLAG_SIGNED, SIGNATURE_TIMESTAMP_SIZE, SIGNATURE_VALUE_SIZE};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, Message};

/// 2015-01-01 00:00 UTC, the signing epoch, in seconds since the Unix epoch.
pub const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;

/// A new stream whose first timestamp is more than this far behind the newest timestamp
/// (60 s in 10 µs units) is a replay (the spec's rule).
pub const NEW_STREAM_WINDOW_10US: u64 = 6_000_000;

/// Streams (link id, system id, component id) a verifier remembers. Only frames with a
/// valid signature create an entry, so only key holders can fill the table; when it is full
/// a new stream is refused ([`Check::StreamsFull`]) rather than an old one forgotten
/// (forgetting one would reopen a 60 s replay window for it).
pub const MAX_STREAMS: usize = 256;

const TIMESTAMP_MAX_10US: u64 = (1 << 48) - 1;

/// A signing timestamp: 10 µs units since 2015-01-01 00:00 UTC, from the wall time as a
/// duration since the Unix epoch (0 before 2015, saturating at 48 bits).
pub fn timestamp_10us(unix: Duration) -> u64 {
    let micros = unix
        .as_micros()
        .saturating_sub(u128::from(SIGNING_EPOCH_UNIX_S) * 1_000_000);
    u64::try_from(micros / 10).map_or(TIMESTAMP_MAX_10US, |t| t.min(TIMESTAMP_MAX_10US))
}

/// `message` as a MAVLink 2 frame with `header`, signed by `signer` at `now_10us` if given.
pub fn frame<M: Message>(
    header: MavHeader,
    message: &M,
    signer: Option<(&mut Signer, u64)>,
) -> MAVLinkV2MessageRaw {
    let mut frame = MAVLinkV2MessageRaw::new();
    match signer {
        Some((signer, now_10us)) => {
            frame.serialize_message_for_signing(header, message);
            signer.sign(now_10us, &mut frame);
        }
        None => frame.serialize_message(header, message),
    }
    frame
}

/// A 32-byte secret key. Its `Debug` never shows the bytes.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; 32]);

impl fmt::Debug for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Key(<secret>)")
    }
}

/// What a key file may hold.
const KEY_FORMATS: &str = "32 raw bytes, PX4's 40-byte mavlink-signing-key.bin (key, then \
    timestamp), or 64 hexadecimal characters";

impl Key {
    pub fn new(bytes: [u8; 32]) -> Key {
        Key(bytes)
    }

    /// Parses a key file's contents: 32 raw bytes; 40 bytes as PX4 stores its key (the key,
    /// then an 8-byte timestamp, ignored); or 64 hex characters (surrounding whitespace,
    /// such as a final newline, allowed).
    pub fn parse(contents: &[u8]) -> Result<Key, String> {
        if let Some(raw) = contents
            .get(..32)
            .filter(|_| matches!(contents.len(), 32 | 40))
        {
            let mut key = [0u8; 32];
            key.copy_from_slice(raw);
            return Ok(Key(key));
        }
        let text = contents.trim_ascii();
        let mut key = [0u8; 32];
        let hex = |c: u8| char::from(c).to_digit(16);
        if text.len() == 64 {
            for (byte, pair) in key.iter_mut().zip(text.chunks(2)) {
                let (Some(hi), Some(lo)) = (hex(pair[0]), hex(pair[1])) else {
                    return Err(format!(
                        "64 characters but not all hexadecimal; expected {KEY_FORMATS}"
                    ));
                };
                *byte = (hi * 16 + lo) as u8;
            }
            return Ok(Key(key));
        }
        Err(format!("{} bytes; expected {KEY_FORMATS}", contents.len()))
    }

    /// Reads a key file, refusing one that is missing, that group or others may access
    /// (mode & 0o077 ≠ 0), or that does not hold a key; each error names the file and the fix.
    pub fn read(path: &Path) -> Result<Key, String> {
        let shown = path.display();
        let create = format!(
            "create one with `px4-cas key generate --out {shown}` (or `head -c 32 \
             /dev/urandom > {shown} && chmod 600 {shown}`) and give the autopilot the same key \
             (docs/safety.md)"
        );
        let metadata =
            std::fs::metadata(path).map_err(|e| format!("key file {shown}: {e}; {create}"))?;
        let mode = metadata.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(format!(
                "key file {shown}: group or others may access it (mode {mode:04o}); \
                 run `chmod 600 {shown}`"
            ));
        }
        let contents =
            std::fs::read(path).map_err(|e| format!("key file {shown}: {e}; {create}"))?;
        Key::parse(&contents).map_err(|e| format!("key file {shown}: {e}"))
    }

    /// Writes a new random key (32 bytes from /dev/urandom) to `path`, created with mode
    /// 0600 and never over an existing file.
    pub fn generate(path: &Path) -> Result<(), String> {
        let shown = path.display();
        let mut key = [0u8; 32];
        std::fs::File::open("/dev/urandom")
            .and_then(|mut r| r.read_exact(&mut key))
            .map_err(|e| format!("reading /dev/urandom: {e}"))?;
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)
            .and_then(|mut f| f.write_all(&key))
            .map_err(|e| format!("writing the key file {shown}: {e}"))
    }

    fn signature(&self, frame: &MAVLinkV2MessageRaw) -> [u8; SIGNATURE_VALUE_SIZE] {
        let mut signature = [0u8; SIGNATURE_VALUE_SIZE];
        frame.calculate_signature(&self.0, &mut signature);
        signature
    }
}

/// Signs outgoing frames of one link.
#[derive(Debug)]
pub struct Signer {
    key: Key,
    link_id: u8,
    /// The last timestamp used: every frame gets a later one.
    last_10us: u64,
}

impl Signer {
    pub fn new(key: Key, link_id: u8) -> Signer {
        Signer {
            key,
            link_id,
            last_10us: 0,
        }
    }

    /// Signs `frame` (serialized with `serialize_message_for_signing`, so its signed flag
    /// is set) at `now_10us` ([`timestamp_10us`] of the wall time, or later): the timestamp
    /// is `now_10us` or one more than the previous frame's, whichever is later.
    pub fn sign(&mut self, now_10us: u64, frame: &mut MAVLinkV2MessageRaw) {
        let timestamp = now_10us
            .max(self.last_10us.saturating_add(1))
            .min(TIMESTAMP_MAX_10US);
        self.last_10us = timestamp;
        *frame.signature_link_id_mut() = self.link_id;
        frame
            .signature_timestamp_bytes_mut()
            .copy_from_slice(&timestamp.to_le_bytes()[..SIGNATURE_TIMESTAMP_SIZE]);
        let signature = self.key.signature(frame);
        frame.signature_value_mut().copy_from_slice(&signature);
    }
}

/// What a received frame is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Check {
    /// Signed with our key, and newer than anything seen on its stream.
    Accepted,
    /// No signature.
    Unsigned,
    /// A signature that is not our key's over this frame: forged, corrupted, another key.
    BadSignature,
    /// A valid signature with a timestamp not after the last one accepted on its stream, or
    /// a new stream more than 60 s behind the newest timestamp.
    Replayed,
    /// A valid, new stream while [`MAX_STREAMS`] are already remembered.
    StreamsFull,
}

/// Checks incoming frames of one link.
#[derive(Debug)]
pub struct Verifier {
    key: Key,
    /// Last accepted timestamp per (link id, system id, component id).
    streams: HashMap<(u8, u32, u8), u64>,
    /// The newest timestamp accepted on any stream.
    newest_10us: u64,
}

impl Verifier {
    pub fn new(key: Key) -> Verifier {
        Verifier {
            key,
            streams: HashMap::new(),
            newest_10us: 0,
        }
    }

    /// The newest timestamp accepted so far (a signer on the same link stays after it).
    pub fn newest_10us(&self) -> u64 {
        self.newest_10us
    }

    /// Classifies `frame` at wall time `now_10us`. The signature is checked first, so a
    /// frame without our key never touches the stream table; "newest" for the 60 s rule is
    /// the later of `now_10us` and the newest timestamp accepted, as the spec has it.
    pub fn check(&mut self, now_10us: u64, frame: &MAVLinkV2MessageRaw) -> Check {
        if frame.incompatibility_flags() & IFLAG_SIGNED == 0 {
            return Check::Unsigned;
        }
        if self.key.signature(frame) != frame.signature_value() {
            return Check::BadSignature;
        }
        let timestamp = frame.signature_timestamp();
        let stream = (
            frame.signature_link_id(),
            frame.system_id(),
            frame.component_id(),
        );
        let reference = now_10us.max(self.newest_10us);
        match self.streams.get(&stream) {
            Some(&last) if timestamp <= last => return Check::Replayed,
            None if timestamp.saturating_add(NEW_STREAM_WINDOW_10US) < reference => {
                return Check::Replayed
            }
            None if self.streams.len() >= MAX_STREAMS => return Check::StreamsFull,
            _ => {}
        }
        self.streams.insert(stream, timestamp);
        self.newest_10us = self.newest_10us.max(timestamp);
        Check::Accepted
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};
    use mavlink::{SigningConfig, SigningData};

    const KEY: [u8; 32] = [42; 32];
    /// 2026-01-01 00:00 UTC, the simulated clock's start.
    const T0: Duration = Duration::from_secs(1_767_225_600);

    fn header(system_id: u32) -> MavHeader {
        MavHeader {
            system_id,
            component_id: 1,
            sequence: 7,
        }
    }

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0x0404_0000,
            ..Default::default()
        })
    }

    fn unsigned() -> MAVLinkV2MessageRaw {
        frame(header(1), &heartbeat(), None)
    }

    fn signed(signer: &mut Signer, at: Duration) -> MAVLinkV2MessageRaw {
        frame(header(1), &heartbeat(), Some((signer, timestamp_10us(at))))
    }

    #[test]
    fn timestamps_count_10us_from_2015() {
        assert_eq!(timestamp_10us(Duration::from_secs(SIGNING_EPOCH_UNIX_S)), 0);
        assert_eq!(
            timestamp_10us(Duration::from_secs(SIGNING_EPOCH_UNIX_S + 1)),
            100_000
        );
        assert_eq!(timestamp_10us(Duration::from_secs(0)), 0, "before 2015");
        assert_eq!(timestamp_10us(Duration::MAX), TIMESTAMP_MAX_10US);
    }

    #[test]
    fn signed_frames_are_accepted_once_and_in_order() {
        let mut signer = Signer::new(Key::new(KEY), 3);
        let mut verifier = Verifier::new(Key::new(KEY));
        let now = timestamp_10us(T0);
        let first = signed(&mut signer, T0);
        assert_eq!(first.signature_link_id(), 3);
        assert_eq!(first.signature_timestamp(), now);
        assert_eq!(verifier.check(now, &first), Check::Accepted);
        assert_eq!(
            verifier.check(now, &first),
            Check::Replayed,
            "the same frame again"
        );
        let later = signed(&mut signer, T0 + Duration::from_millis(20));
        // A frame signed earlier on the same stream, arriving after a later one.
        let mut older_signer = Signer::new(Key::new(KEY), 3);
        let older = signed(&mut older_signer, T0 + Duration::from_millis(10));
        assert_eq!(verifier.check(now, &later), Check::Accepted);
        assert_eq!(
            verifier.check(now, &older),
            Check::Replayed,
            "older timestamp"
        );
        assert_eq!(verifier.newest_10us(), later.signature_timestamp());
    }

    #[test]
    fn timestamps_strictly_increase_even_when_the_clock_does_not() {
        let mut signer = Signer::new(Key::new(KEY), 0);
        let a = signed(&mut signer, T0);
        let b = signed(&mut signer, T0);
        let c = signed(&mut signer, T0 - Duration::from_secs(5));
        assert!(a.signature_timestamp() < b.signature_timestamp());
        assert!(b.signature_timestamp() < c.signature_timestamp());
    }

    #[test]
    fn tampered_forged_and_unsigned_frames_are_told_apart() {
        let mut signer = Signer::new(Key::new(KEY), 0);
        let mut verifier = Verifier::new(Key::new(KEY));
        let now = timestamp_10us(T0);
        let mut tampered = signed(&mut signer, T0);
        tampered.as_mut_slice()[10] ^= 1; // the first payload byte
        assert_eq!(verifier.check(now, &tampered), Check::BadSignature);
        let mut forger = Signer::new(Key::new([7; 32]), 0);
        let forged = signed(&mut forger, T0);
        assert_eq!(
            verifier.check(now, &forged),
            Check::BadSignature,
            "wrong key"
        );
        assert_eq!(verifier.check(now, &unsigned()), Check::Unsigned);
        // None of them created a stream: the genuine frame is still new.
        assert_eq!(
            verifier.check(now, &signed(&mut signer, T0)),
            Check::Accepted
        );
    }

    #[test]
    fn a_new_stream_a_minute_behind_is_a_replay() {
        let mut verifier = Verifier::new(Key::new(KEY));
        let now = timestamp_10us(T0);
        let mut old = Signer::new(Key::new(KEY), 0);
        let stale = signed(&mut old, T0 - Duration::from_secs(61));
        assert_eq!(verifier.check(now, &stale), Check::Replayed);
        let mut recent = Signer::new(Key::new(KEY), 1);
        let fresh = signed(&mut recent, T0 - Duration::from_secs(59));
        assert_eq!(verifier.check(now, &fresh), Check::Accepted);
    }

    #[test]
    fn the_stream_table_is_bounded() {
        let mut verifier = Verifier::new(Key::new(KEY));
        let now = timestamp_10us(T0);
        let frame_from = |link_id: u8, system_id: u32| {
            let mut signer = Signer::new(Key::new(KEY), link_id);
            frame(header(system_id), &heartbeat(), Some((&mut signer, now)))
        };
        for link_id in 0..=u8::MAX {
            let frame = frame_from(link_id, 1);
            assert_eq!(verifier.check(now, &frame), Check::Accepted, "{link_id}");
        }
        assert_eq!(MAX_STREAMS, 256);
        assert_eq!(verifier.check(now, &frame_from(0, 2)), Check::StreamsFull);
        // Known streams go on.
        let mut frame = frame_from(0, 1);
        Signer::new(Key::new(KEY), 0).sign(now + 1, &mut frame);
        assert_eq!(verifier.check(now, &frame), Check::Accepted);
    }

    #[test]
    fn interoperates_with_the_crates_signing() {
        // The crate reads the wall clock itself, so this test does too.
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap();
        let theirs = SigningData::from_config(SigningConfig::new(KEY, 5, true, false));
        let mut frame = MAVLinkV2MessageRaw::new();
        frame.serialize_message_for_signing(header(1), &heartbeat());
        theirs.sign_message(&mut frame);
        let mut verifier = Verifier::new(Key::new(KEY));
        assert_eq!(
            verifier.check(timestamp_10us(unix), &frame),
            Check::Accepted,
            "theirs accepted by ours"
        );
        let mut signer = Signer::new(Key::new(KEY), 6);
        let ours = signed(&mut signer, unix);
        let checker = SigningData::from_config(SigningConfig::new(KEY, 0, false, false));
        assert!(checker.verify_signature(&ours), "ours accepted by theirs");
        let mut forger = Signer::new(Key::new([1; 32]), 6);
        assert!(!checker.verify_signature(&signed(&mut forger, unix)));
    }

    #[test]
    fn key_files() {
        assert_eq!(Key::parse(&KEY), Ok(Key::new(KEY)));
        let mut px4 = KEY.to_vec();
        px4.extend_from_slice(&123u64.to_le_bytes());
        assert_eq!(Key::parse(&px4), Ok(Key::new(KEY)), "PX4's file");
        let hex = format!("{}\n", "2a".repeat(32));
        assert_eq!(Key::parse(hex.as_bytes()), Ok(Key::new(KEY)));
        assert_eq!(Key::parse("2A".repeat(32).as_bytes()), Ok(Key::new(KEY)));
        let e = Key::parse(b"short").unwrap_err();
        assert!(e.starts_with("5 bytes; expected 32 raw bytes"), "{e}");
        let e = Key::parse("zz".repeat(32).as_bytes()).unwrap_err();
        assert!(e.contains("not all hexadecimal"), "{e}");
        assert_eq!(format!("{:?}", Key::new(KEY)), "Key(<secret>)");

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("key");
        let e = Key::read(&path).unwrap_err();
        assert!(
            e.contains("No such file") && e.contains("head -c 32 /dev/urandom"),
            "{e}"
        );
        std::fs::write(&path, KEY).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Key::read(&path).unwrap_err();
        assert!(e.contains("mode 0644") && e.contains("chmod 600"), "{e}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(Key::read(&path), Ok(Key::new(KEY)));

        let fresh = dir.path().join("fresh");
        Key::generate(&fresh).unwrap();
        let mode = std::fs::metadata(&fresh).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        assert_eq!(std::fs::read(&fresh).unwrap().len(), 32);
        assert!(Key::read(&fresh).is_ok());
        let e = Key::generate(&fresh).unwrap_err();
        assert!(e.contains("exists"), "never over an existing key: {e}");
    }
}
