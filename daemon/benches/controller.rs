//! Cost of one controller update (the pure part of a cycle), and of the whole
//! loop body on the simulated board in batch mode.

use criterion::{criterion_group, criterion_main, Criterion};
use daemon::config::Config;
use daemon::controller::{Controller, Measurement};
use model::{Robot, Trajectory};

fn bench(c: &mut Criterion) {
    let robot = Robot::default_rdb();
    let traj: Trajectory = traj::load(
        "8mm_10dps",
        &robot,
        &traj::PathCache::disabled(),
        model::Objective::MinArticulation,
    )
    .unwrap()
    .trajectory;
    let config = Config::default_config();
    let start = robot.nominal_joints();
    // A controller already in Running (a perfect servo follows its reference).
    let running = || {
        let mut c = Controller::new(&traj, &config, &robot, daemon::run::PERIOD_NS);
        let mut m = Measurement {
            fresh: true,
            theta: start,
            motor_current: 0.2,
            ..Measurement::default()
        };
        for tick in 0..100 {
            m.theta = c.update(&m, tick).theta_ref;
        }
        (c, m)
    };
    c.bench_function("controller_update_running", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            let mut done = 0;
            while done < iters {
                // 30 000 updates stay inside the 36 s path's Running phase.
                let (mut ctl, m) = running();
                let n = (iters - done).min(30_000);
                let t = std::time::Instant::now();
                for k in 0..n {
                    std::hint::black_box(ctl.update(std::hint::black_box(&m), 100 + k));
                }
                total += t.elapsed();
                done += n;
            }
            total
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
