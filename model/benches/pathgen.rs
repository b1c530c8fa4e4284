//! The four paper paths (2, 4, 6, 8 mm) at 0.1° resolution: one after another on
//! one core, and one path per core as `rdb-traj gen` does. Criterion reports the
//! distribution; compare the two groups in the same run, not with other machines.

use criterion::{criterion_group, criterion_main, Criterion};
use model::{generate, PathSpec, Robot};
use std::time::Duration;

fn paper_paths(c: &mut Criterion) {
    let robot = Robot::default_rdb();
    let specs: Vec<PathSpec> = [2.0, 4.0, 6.0, 8.0].map(PathSpec::new).into();
    let mut g = c.benchmark_group("paper_paths_0.1deg");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(20))
        .warm_up_time(Duration::from_secs(2));
    g.bench_function("sequential", |b| {
        b.iter(|| {
            specs
                .iter()
                .map(|s| generate(&robot, s, |_, _| {}).samples.len())
                .sum::<usize>()
        })
    });
    g.bench_function("one_path_per_core", |b| {
        let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
        let chunks: Vec<Vec<PathSpec>> = (0..workers)
            .map(|w| specs.iter().skip(w).step_by(workers).copied().collect())
            .collect();
        b.iter(|| {
            std::thread::scope(|sc| {
                let hs: Vec<_> = chunks
                    .iter()
                    .map(|chunk| {
                        sc.spawn(|| {
                            chunk
                                .iter()
                                .map(|s| generate(&robot, s, |_, _| {}).samples.len())
                                .sum::<usize>()
                        })
                    })
                    .collect();
                hs.into_iter().map(|h| h.join().unwrap()).sum::<usize>()
            })
        })
    });
    g.finish();
    // One CG evaluation with its Jacobian, the solver's unit of work.
    let kin = model::Kinematics::new(&robot);
    c.bench_function("cg_jacobian", |b| {
        b.iter(|| kin.cg_jacobian(&std::hint::black_box([2.1, 2.0, 2.2]), 1))
    });
}

criterion_group!(benches, paper_paths);
criterion_main!(benches);
