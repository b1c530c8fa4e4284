//! Sustained logging rate of rdb-log's writer (JSON + zstd MCAP), without
//! IPC: how many cycles per second one core can record, and bytes per cycle.
//! rdbd produces 1000 cycles/s; the margin is the ratio.
//!
//! `cargo bench -p rdb-log --bench logging_rate` (BENCH_CYCLES, default
//! 200000; BENCH_CHUNK_KIB, default the writer's chunk size, to compare
//! chunk sizes).

use std::time::Instant;

use contract::{write_json, StateMessage, TimingMessage};
use ipc::State;
use rdb_log::writer::{FileOptions, RunFile, CHUNK_SIZE};

fn main() {
    let n: u64 = std::env::var("BENCH_CYCLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200_000);
    let chunk_size = std::env::var("BENCH_CHUNK_KIB")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .map_or(CHUNK_SIZE, |k| k * 1024);
    let dir = kit::dir::temp_dir("log-bench");
    let opts = FileOptions {
        chunk_size,
        ..FileOptions::default()
    };
    let mut f = RunFile::create_with(&dir, "bench", opts).unwrap();
    let mut s = State {
        run_id: 1,
        mode: 2,
        kp: [4.0; 3],
        ..State::default()
    };
    let t0 = Instant::now();
    let mut worst = 0u128;
    for c in 0..n {
        let t = c as f64 * 1e-3;
        s.cycle = c;
        s.t_ns = 1_000_000_000 + c * 1_000_000;
        s.t_run_ns = c * 1_000_000;
        for j in 0..3 {
            s.theta_ref[j] = 0.5 * ((1.0 + j as f64) * t).sin();
            s.theta_meas[j] = s.theta_ref[j] - 0.001 * (t * 7.0).cos();
            s.error[j] = s.theta_ref[j] - s.theta_meas[j];
            s.duty[j] = (4.0 * s.error[j]) as f32;
            s.raw_pots[j] = (2048.0 + 1000.0 * s.theta_meas[j]) as u16;
        }
        s.phi_ref = 0.2 * t;
        s.psi = s.phi_ref - 1e-4 * t.sin();
        s.motor_power_w = 7.0 + (3.0 * t).sin();
        s.motor_energy_j += s.motor_power_w * 1e-3;
        s.timing.wake_latency_ns = 15_000 + (c * 7919) % 20_000;
        let w0 = Instant::now();
        f.write_state(&s).unwrap();
        worst = worst.max(w0.elapsed().as_nanos());
    }
    let path = f.finish(Default::default(), "bench").unwrap();
    let dt = t0.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).unwrap().len();
    // A state and a timing message per cycle, each with a 31-byte record header.
    let mut json = Vec::new();
    write_json(&StateMessage::from(&s), &mut json).unwrap();
    let mut raw = json.len() + 31;
    write_json(&TimingMessage::from(&s), &mut json).unwrap();
    raw += json.len() + 31;
    println!(
        "chunks of {} KiB: {raw} bytes per cycle uncompressed, {:.0} cycles per chunk \
         (what a kill -9 loses at most)",
        chunk_size / 1024,
        chunk_size as f64 / raw as f64
    );
    println!(
        "rdb-log writer: {n} cycles in {dt:.2} s = {:.0} cycles/s ({:.1}x the 1 kHz stream), \
         {:.0} bytes/cycle on disk ({:.1} MB per 10 min at 1 kHz), worst single write {:.1} ms (a chunk's compression)",
        n as f64 / dt,
        n as f64 / dt / 1000.0,
        bytes as f64 / n as f64,
        bytes as f64 / n as f64 * 600_000.0 / 1e6,
        worst as f64 / 1e6
    );
}
