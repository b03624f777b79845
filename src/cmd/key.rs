//! `px4-cas key generate --out F`: a new MAVLink 2 signing key for `[links.*] key_file`.
//!
//! Written with mode 0600 from the start (a `head -c 32 /dev/urandom > F` is readable by
//! others until the `chmod`), and never over an existing file, so a key in use cannot be
//! lost by a slip. docs/safety.md says how to give PX4 the same key.

use std::path::PathBuf;

use anyhow::Result;
use px4_cas::daemon::signing::Key;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Write 32 random bytes, readable by their owner only, as a new signing key.
    Generate {
        /// The key file to create (it must not exist).
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(command: Command) -> Result<()> {
    let Command::Generate { out } = command;
    Key::generate(&out).map_err(anyhow::Error::msg)?;
    eprintln!(
        "{}: a new 32-byte signing key (mode 0600); give PX4 the same key (docs/safety.md)",
        out.display()
    );
    Ok(())
}
