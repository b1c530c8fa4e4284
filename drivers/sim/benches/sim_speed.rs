//! How fast SimBoard runs in batch mode: one `read()` + `write()` is one
//! simulated millisecond (physics substeps, the board endpoint, encoding and
//! decoding both ways). criterion reports the time per simulated second;
//! the real-time factor (simulated seconds per wall second) is 1 s divided by
//! that. The target is ≥ 100× real time, i.e. < 10 ms per simulated second.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use drivers::protocol::Magnets;
use drivers::{Board, Calibration, RawCommand};
use sim::SimBoard;
use std::hint::black_box;
use std::time::Instant;

/// One simulated second of a P loop holding a non-nominal shape (the robot
/// rolls meanwhile), as the daemon would drive it.
fn one_simulated_second(b: &mut SimBoard, cal: &Calibration, target: &[f64; 3]) {
    let mut theta = [0.0; 3];
    for _ in 0..1000 {
        if let Some(s) = b.read().expect("sim read") {
            theta = cal.joint_angles(s.pots);
        }
        let duty =
            [0, 1, 2].map(|j| ((target[j] - theta[j]) * 30_000.0).clamp(-6000.0, 6000.0) as i16);
        b.write(&RawCommand {
            duty,
            magnets: Magnets::NONE,
        })
        .expect("sim write");
    }
}

fn bench(c: &mut Criterion) {
    let cal = Calibration::default();
    let target = [120f64, 130.0, 110.0].map(f64::to_radians);
    let mut group = c.benchmark_group("simboard");
    group.throughput(Throughput::Elements(1000)); // cycles (simulated ms)
    group.sample_size(20);
    group.bench_function("one_simulated_second", |bench| {
        let mut b = SimBoard::default_rdb(1);
        bench.iter(|| one_simulated_second(black_box(&mut b), &cal, &target));
    });
    group.finish();

    // The headline number, printed plainly: 20 simulated seconds.
    let mut b = SimBoard::default_rdb(2);
    let t0 = Instant::now();
    for _ in 0..20 {
        one_simulated_second(&mut b, &cal, &target);
    }
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "simboard real-time factor: {:.0}x (20 simulated s in {:.3} wall s)",
        20.0 / wall,
        wall
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
