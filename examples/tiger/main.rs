//! The Tiger problem solved with px4-cas's MCVI from *outside* the crate, and measured
//! against its exact optimum: the example that shows the generic solver on a problem it
//! was not written for, with the solver's default parameters (nothing here is tuned to
//! Tiger).
//!
//! * `model.rs` — the problem family, written against the public `Pomdp` trait only;
//! * `exact.rs` — an exact solver for two-state POMDPs, the oracle;
//! * `compare.rs` — solve, evaluate by independent simulation, compare with the oracle
//!   (shared with `tests/suite/tiger_family.rs`).
//!
//! `cargo run --release --example tiger -- --json` solves the classic instance and prints
//! the bounds, the simulated value of the solved graph, the exact optimum (about 19.37) and
//! their ratio; `--family` does the same for every variant of `model::family()` (with
//! `--json`, as an array of those objects, each with its `name`). Human output goes to
//! stderr. Each solve stops at `SolverParams::default().time_limit_s`.

mod compare;
mod exact;
mod model;

use std::time::Instant;

use px4_cas::pomdp::mcvi::{Control, Progress, SolverParams};

use compare::{solve_and_compare, Report};
use model::Tiger;

/// Solves one variant, tracing progress to stderr unless `quiet`, and stopping the solve
/// once it has run longer than `params.time_limit_s`.
fn run(name: &str, tiger: &Tiger, params: &SolverParams, quiet: bool) -> Report {
    let started = Instant::now();
    let mut observer = |p: &Progress| {
        if !quiet && p.iteration.is_multiple_of(10) {
            eprintln!(
                "{name}: {:.1}s iteration {:>4}  lower {:>8.3}  upper {:>8.3}  nodes {} beliefs {} backups {}",
                started.elapsed().as_secs_f64(),
                p.iteration,
                p.lower_bound,
                p.upper_bound,
                p.nodes,
                p.beliefs,
                p.backups
            );
        }
        if started.elapsed().as_secs_f64() > params.time_limit_s {
            Control::Stop
        } else {
            Control::Continue
        }
    };
    solve_and_compare(tiger, params, &mut observer)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Some(bad) = args.iter().find(|a| *a != "--json" && *a != "--family") {
        eprintln!("unknown argument {bad:?}; usage: tiger [--family] [--json]");
        std::process::exit(2);
    }
    let json = args.iter().any(|a| a == "--json");
    let family = args.iter().any(|a| a == "--family");
    let params = SolverParams::default();
    if !family {
        let r = run("classic", &Tiger::classic(), &params, json);
        if json {
            println!(
                "{}",
                serde_json::to_string(&r).expect("a report serialises")
            );
        } else {
            eprintln!(
                "solved in {:.2} s: bounds [{:.3}, {:.3}], {} nodes; simulated value {:.3} ± {:.3} ({} runs); exact optimum {:.3}, ratio {:.4}",
                r.seconds, r.lower_bound, r.upper_bound, r.nodes, r.value, r.ci95, r.runs, r.exact, r.ratio
            );
        }
        return;
    }
    let mut reports = Vec::new();
    for (name, tiger) in model::family() {
        let report = Report {
            name: Some(name.clone()),
            ..run(&name, &tiger, &params, json)
        };
        if !json {
            eprintln!("{}", report.row());
        }
        reports.push(report);
    }
    if json {
        println!(
            "{}",
            serde_json::to_string(&reports).expect("reports serialise")
        );
    } else {
        eprintln!("{}", Report::header());
        for r in &reports {
            eprintln!("{}", r.row());
        }
    }
}
