//! The CSV export: documented columns in order (docs/ipc.md, "CSV columns"),
//! one row per cycle, `NaN` for non-finite numbers, booleans 0/1, mode by name.

use ipc::{CycleTiming, State};
use rdb_log::read::{csv_columns, export_csv};
use rdb_log::writer::RunFile;

const HEADER: &str = "run_id,cycle,t_ns,t_run_ns,t,mode,mode_code,\
theta_ref_0,theta_ref_1,theta_ref_2,theta_meas_0,theta_meas_1,theta_meas_2,\
error_0,error_1,error_2,duty_0,duty_1,duty_2,kp_0,kp_1,kp_2,\
motor_current_a,magnet_current_a,motor_power_w,magnet_power_w,motor_energy_j,magnet_energy_j,\
phi_ref,psi,travel_mm,has_truth,phi_true,magnets,fault_flags,missed_ticks,samples_lost,\
board_seq,board_time_us,board_last_command_seq,raw_pots_0,raw_pots_1,raw_pots_2,\
raw_motor_shunt,raw_magnet_shunt,board_status,cmd_duty_0,cmd_duty_1,cmd_duty_2,\
board_received,board_lost,link_crc_errors,link_frame_errors,link_board_resets,link_reconnects,\
read_outcome,read_error,write_error,\
latency_periods,latency_us,latency_count,board_clock_offset_us,board_clock_drift_ppm,\
wake_latency_ns,read_ns,update_ns,write_ns,publish_ns";

fn state() -> State {
    State {
        run_id: 7,
        cycle: 41,
        t_ns: 1_000_000_000,
        t_run_ns: 41_000_000,
        theta_ref: [0.5, -0.25, 1e-7],
        theta_meas: [0.1, f64::NAN, 2.0],
        error: [0.4, f64::INFINITY, f64::NEG_INFINITY],
        motor_current_a: 1.5,
        magnet_current_a: 0.0,
        motor_power_w: -0.0,
        magnet_power_w: 12.0,
        motor_energy_j: 3.25,
        magnet_energy_j: 1e22,
        phi_ref: 0.125,
        psi: 0.1 + 0.2,
        travel_mm: 8.0,
        phi_true: 0.75,
        timing: CycleTiming {
            wake_latency_ns: 15_000,
            read_ns: 20,
            update_ns: 30,
            write_ns: 40,
            publish_ns: 50,
        },
        missed_ticks: 2,
        samples_lost: 3,
        duty: [0.5, -1.0, 0.1],
        kp: [4.0, 4.0, 4.0],
        fault_flags: 5,
        board_seq: 99,
        board_time_us: 123_456,
        board_last_command_seq: 98,
        raw_pots: [0, 2048, 4095],
        raw_motor_shunt: 11,
        raw_magnet_shunt: 12,
        board_status: 0x8001,
        cmd_duty: [-32768, 0, 32767],
        mode: ipc::Mode::Running as u8,
        magnets: 1,
        has_truth: 1,
        board_received: 2,
        board_lost: 1,
        link_crc_errors: 3,
        link_frame_errors: 4,
        link_board_resets: 5,
        link_reconnects: 6,
        read_outcome: 2,
        read_error: 4,
        write_error: 4,
        latency_us: 1234.0,
        board_clock_offset_us: f64::NAN,
        board_clock_drift_ppm: -0.5,
        latency_periods: 2,
        latency_count: 40,
    }
}

#[test]
fn export_pins_the_header_and_a_row() {
    let dir = kit::dir::temp_dir("log-csv");
    let mut f = RunFile::create(&dir, "csv").unwrap();
    let s = state();
    f.write_state(&s).unwrap();
    f.write_state(&State {
        cycle: 42,
        mode: 200,
        has_truth: 0,
        ..s
    })
    .unwrap();
    let mcap = f.finish(Default::default(), "csv").unwrap();
    let csv = dir.join("run.csv");
    assert_eq!(export_csv(&mcap, &csv).unwrap(), 2);
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    assert_eq!(lines[0], HEADER);
    assert_eq!(csv_columns().join(","), HEADER);
    assert_eq!(
        lines[1],
        "7,41,1000000000,41000000,0.041,Running,2,\
         0.5,-0.25,1e-7,0.1,NaN,2.0,0.4,NaN,NaN,0.5,-1.0,0.10000000149011612,4.0,4.0,4.0,\
         1.5,0.0,-0.0,12.0,3.25,1e+22,\
         0.125,0.30000000000000004,8.0,1,0.75,1,5,2,3,\
         99,123456,98,0,2048,4095,11,12,32769,-32768,0,32767,\
         2,1,3,4,5,6,2,4,4,\
         2,1234.0,40,NaN,-0.5,\
         15000,20,30,40,50"
    );
    let row2: Vec<&str> = lines[2].split(',').collect();
    let col = |name: &str| HEADER.split(',').position(|c| c == name).unwrap();
    assert_eq!(row2[col("mode")], "Unknown");
    assert_eq!(row2[col("mode_code")], "200");
    assert_eq!(row2[col("has_truth")], "0");
}

/// Before: `rdb-log export run.mcap --csv ./run.mcap` wrote the CSV over
/// the recording. Refused (exit 2) by name, through `./` and a symlink, and
/// the recording is left as it was.
#[test]
fn export_refuses_a_csv_that_is_the_run_file_itself() {
    let dir = kit::dir::temp_dir("log-csv-self");
    let mut f = RunFile::create(&dir, "csv").unwrap();
    f.write_state(&state()).unwrap();
    let mcap = f.finish(Default::default(), "csv").unwrap();
    let bytes = std::fs::read(&mcap).unwrap();
    let link = dir.join("link.csv");
    std::os::unix::fs::symlink(&mcap, &link).unwrap();
    let dotted = mcap
        .parent()
        .unwrap()
        .join(".")
        .join(mcap.file_name().unwrap());
    for csv in [&mcap, &dotted, &link] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rdb-log"))
            .arg("export")
            .arg(&mcap)
            .arg("--csv")
            .arg(csv)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", csv.display());
        assert!(
            err.contains(&format!("--csv {}: is the run file", csv.display())),
            "{err}"
        );
        assert_eq!(std::fs::read(&mcap).unwrap(), bytes, "{}", csv.display());
    }
    assert!(export_csv(&mcap, &dotted).is_err());
}

/// Before: the CSV was written in place, so a disk that filled up during
/// an export over an existing CSV left it cut short. Now it goes through a
/// temporary file and a rename: the old CSV stays whole and no temporary
/// file is left. The full disk is RLIMIT_FSIZE (writes past 32 KiB fail
/// with EFBIG; SIGXFSZ ignored so the write returns the error).
#[test]
fn an_export_that_runs_out_of_space_leaves_the_old_csv_whole() {
    let dir = kit::dir::temp_dir("log-csv-full");
    let mut f = RunFile::create(&dir, "csv").unwrap();
    for cycle in 0..1000 {
        f.write_state(&State { cycle, ..state() }).unwrap();
    }
    let mcap = f.finish(Default::default(), "csv").unwrap();
    let csv = dir.join("run.csv");
    std::fs::write(&csv, "the old export\n").unwrap();
    let o = std::process::Command::new("sh")
        .arg("-c")
        .arg("trap '' XFSZ; ulimit -f 64 && exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_rdb-log"))
        .arg("export")
        .arg(&mcap)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(&csv.display().to_string()), "{err}");
    let kept = std::fs::read_to_string(&csv).unwrap();
    assert!(kept == "the old export\n", "cut: {} bytes", kept.len());
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names.len(), 2, "no temporary file left: {names:?}");
    // Without the limit it replaces the old CSV.
    assert_eq!(export_csv(&mcap, &csv).unwrap(), 1000);
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 1001);
}
