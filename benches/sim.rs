//! Criterion benchmarks of the simulator: one random-intruder encounter flown by each
//! controller on each vehicle model. The unequipped ideal flight is the baseline the others
//! are reported against (docs/experiments.md), since this machine's speed varies.

use std::path::Path;
use std::sync::Arc;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use px4_cas::encounter::policy::EncounterPolicy;
use px4_cas::sim::flight::{ControllerKind, Simulator, VehicleModel};
use px4_cas::sim::params::SimParams;
use px4_cas::sim::scenario::Scenario;

fn simulator(vehicle: VehicleModel) -> Simulator {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let policy = Arc::new(
        EncounterPolicy::load(&root.join("policies/default.json")).expect("shipped policy"),
    );
    let text = std::fs::read_to_string(root.join("config/sim.toml")).expect("shipped sim.toml");
    let params: SimParams = toml::from_str(&text).expect("valid sim.toml");
    Simulator::new(policy.model.clone(), params, vehicle, Some(policy))
}

fn flights(c: &mut Criterion) {
    let mut group = c.benchmark_group("sim random encounter");
    for vehicle in VehicleModel::ALL {
        let sim = simulator(vehicle);
        for controller in ControllerKind::ALL {
            let mut i = 0u64;
            group.bench_function(format!("{vehicle} {controller}"), |b| {
                b.iter(|| {
                    i += 1;
                    black_box(sim.encounter(Scenario::Random, 1, i % 4096, controller, false))
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, flights);
criterion_main!(benches);
