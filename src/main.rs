//! `px4-cas`: the command line. Parses arguments, calls the library, prints; nothing else.
//! Each subcommand lives in `cmd/`; results go to stdout (`--json` for machines), human
//! output and progress to stderr.

mod cmd;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "px4-cas",
    version,
    about = "Collision avoidance for small PX4 drones: solve, check and fly an MCVI policy graph"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve the encounter model with MCVI and write a policy file.
    Solve(cmd::solve::Args),
    /// Inspect, check, draw or evaluate a policy file.
    #[command(subcommand)]
    Policy(cmd::policy::Command),
    /// Simulate encounters: the paper's experiments, campaigns, the crossing sweep.
    #[command(subcommand)]
    Sim(cmd::sim::Command),
    /// Run the flight daemon: fly the policy over MAVLink (until SIGTERM/SIGINT).
    Run(cmd::run::Args),
    /// Check a daemon configuration file and the policy it names.
    #[command(subcommand)]
    Config(cmd::config::Command),
    /// Make a MAVLink 2 signing key file for a link's key_file.
    #[command(subcommand)]
    Key(cmd::key::Command),
    /// The bench's stand-in PX4: modes, offboard rules, a multicopter, PX4 SITL's ports.
    Vehicle(cmd::vehicle::Args),
    /// The ground station's synthetic intruder: a simulator scenario flown as ADSB_VEHICLE.
    Inject(cmd::inject::Args),
    /// Fly the whole system end to end: daemon, bench vehicle and intruder, in real time.
    Demo(cmd::demo::Args),
    /// The paper's metrics, a mode timeline and an SVG from a flight recorder log or PX4's ULog.
    Analyze(cmd::analyze::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Solve(args) => cmd::solve::run(args),
        Command::Policy(command) => cmd::policy::run(command),
        Command::Sim(command) => cmd::sim::run(command),
        Command::Run(args) => cmd::run::run(args),
        Command::Config(command) => cmd::config::run(command),
        Command::Key(command) => cmd::key::run(command),
        Command::Vehicle(args) => cmd::vehicle::run(args),
        Command::Inject(args) => cmd::inject::run(args),
        Command::Demo(args) => cmd::demo::run(args),
        Command::Analyze(args) => cmd::analyze::run(args),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
