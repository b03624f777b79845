//! Criterion benchmarks: one step of the encounter model, and one MCVI backup at an entry
//! belief of a partly solved encounter graph. Figures are in docs/solver.md.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use px4_cas::encounter::params::ModelParams;
use px4_cas::encounter::EncounterModel;
use px4_cas::pomdp::mcvi::{Mcvi, SolverParams};
use px4_cas::pomdp::Pomdp;
use px4_cas::rng::{stream, Purpose};

fn model_step(c: &mut Criterion) {
    let model = EncounterModel::new(ModelParams::default()).expect("default model");
    let s = model.sample_initial_state(&mut stream(1, Purpose::InitialBelief, &[0]));
    let mut rng = stream(1, Purpose::Evaluation, &[0]);
    c.bench_function("encounter step", |b| {
        b.iter(|| black_box(model.step(black_box(&s), 0, &mut rng)))
    });
}

fn mcvi_backup(c: &mut Criterion) {
    let model = EncounterModel::new(ModelParams::default()).expect("default model");
    let params = SolverParams {
        initial_particles: 512,
        particles: 256,
        max_belief_depth: 10,
        candidate_pool: 6,
        ..SolverParams::default()
    };
    let mut solver = Mcvi::new(&model, &params);
    for _ in 0..10 {
        solver.trial();
    }
    let mut group = c.benchmark_group("mcvi");
    group.sample_size(10);
    group.bench_function(
        "backup at an entry belief (256 particles, after 10 trials)",
        |b| b.iter(|| solver.backup_entry(0)),
    );
    group.finish();
}

criterion_group!(benches, model_step, mcvi_backup);
criterion_main!(benches);
