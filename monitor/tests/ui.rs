//! The screen, rendered into ratatui's TestBackend.

use ipc::{Mode, State};
use ratatui::backend::TestBackend;
use ratatui::Terminal;
use rdb_mon::model::Model;
use rdb_mon::ui::{draw, View};

fn screen(model: &Model, now_ns: u64, confirm: bool) -> String {
    screen_of(model, now_ns, confirm, None)
}

fn screen_of(model: &Model, now_ns: u64, confirm: bool, estop_only: Option<&[String]>) -> String {
    let mut t = Terminal::new(TestBackend::new(160, 48)).unwrap();
    t.draw(|f| {
        draw(
            f,
            &View {
                model,
                now_ns,
                prefix: "rdb",
                status: "pause: accepted",
                confirm_estop: confirm,
                joint: None,
                estop_only,
            },
        )
    })
    .unwrap();
    let buf = t.backend().buffer().clone();
    let mut s = String::new();
    for y in 0..buf.area.height {
        for x in 0..buf.area.width {
            s.push_str(buf[(x, y)].symbol());
        }
        s.push('\n');
    }
    s
}

fn model_with(n: u64, has_truth: bool) -> Model {
    let mut m = Model::new(10.0);
    for c in 0..n {
        let t = c as f64 * 1e-3;
        m.push(&State {
            run_id: 1,
            cycle: c,
            t_ns: 1_000_000_000 + c * 1_000_000,
            t_run_ns: c * 1_000_000,
            theta_ref: [t.sin(), t.cos(), t],
            theta_meas: [t.sin() * 0.9, t.cos(), t],
            phi_ref: t,
            psi: t * 0.99,
            phi_true: t * 1.01,
            has_truth: has_truth as u8,
            mode: Mode::Running as u8,
            kp: [4.0; 3],
            ..State::default()
        });
    }
    m
}

#[test]
fn a_monitor_without_the_state_shows_why_and_its_estop_key() {
    let full = rdb_mon::app::state_full("rdb/state", "ExceedsMaxSupportedSubscribers").unwrap();
    let lines = rdb_mon::app::estop_only_lines(&full, Ok(()));
    let s = screen_of(&Model::new(10.0), 0, false, Some(&lines));
    let flat = s.replace('│', " ");
    let flat = flat.split_whitespace().collect::<Vec<_>>().join(" ");
    for l in &lines {
        assert!(flat.contains(l.as_str()), "{l:?} not on the screen:\n{s}");
    }
    assert!(s.contains("e E-STOP  q quit"), "{s}");
    assert!(
        !s.contains("ref vs meas"),
        "no plots without the state:\n{s}"
    );
    let s = screen_of(&Model::new(10.0), 0, true, Some(&lines));
    assert!(s.contains("Send? y/n"), "{s}");
}

#[test]
fn live_screen_shows_plots_mode_and_no_stale() {
    let m = model_with(3000, true);
    let now = m.latest.unwrap().t_ns + 10_000_000;
    let s = screen(&m, now, false);
    for needle in [
        "θ1 ref vs meas",
        "θ3 ref vs meas",
        "joint errors",
        "φ_ref vs ψ",
        "power",
        "loop timing",
        "Running",
        "pause: accepted",
        "q quit",
    ] {
        assert!(s.contains(needle), "missing {needle:?}\n{s}");
    }
    assert!(!s.contains("STALE"));
    assert!(
        m.history.len() <= 601 && m.history.len() >= 500,
        "decimated: {}",
        m.history.len()
    );
}

#[test]
fn stale_and_estop_confirmation_are_shown() {
    let m = model_with(100, false);
    let now = m.latest.unwrap().t_ns + 500_000_000;
    let s = screen(&m, now, true);
    assert!(s.contains("STALE"), "{s}");
    assert!(s.contains("E-STOP"), "{s}");
    let empty = screen(&Model::new(10.0), 0, false);
    assert!(empty.contains("waiting for rdbd"), "{empty}");
}

#[test]
fn the_robot_panel_draws_measured_and_reference_with_angles_in_degrees() {
    let deg = f64::to_radians;
    let mut m = Model::new(10.0);
    m.push(&State {
        run_id: 1,
        cycle: 5,
        t_ns: 1_000_000_000,
        theta_meas: [deg(118.0), deg(125.0), deg(121.0)],
        psi: deg(100.0),
        theta_ref: [deg(119.0), deg(124.5), deg(121.5)],
        phi_ref: deg(101.0),
        mode: Mode::Running as u8,
        ..State::default()
    });
    let s = screen(&m, 1_010_000_000, false);
    for needle in [
        "robot (default): measured, reference grey",
        "meas θ 118.0° 125.0° 121.0°  ψ 100.0°",
        "ref θ 119.0° 124.5° 121.5°  φ 101.0°",
        "θ1 ref vs meas (°)",
        "φ_ref vs ψ (°)",
    ] {
        assert!(s.contains(needle), "missing {needle:?}\n{s}");
    }
    // The outlines are drawn: braille dots in the panel's rows.
    let braille = |line: &str| {
        line.chars()
            .filter(|c| ('\u{2801}'..='\u{28ff}').contains(c))
            .count()
    };
    let rows: Vec<&str> = s.lines().collect();
    let at = rows
        .iter()
        .position(|l| l.contains("robot (default)"))
        .unwrap();
    let dots: usize = rows[at + 1..rows.len() - 2]
        .iter()
        .map(|l| braille(l))
        .sum();
    assert!(dots > 100, "{dots} braille cells\n{s}");

    // No measurement: the reference alone, and it says so.
    let mut m2 = Model::new(10.0);
    m2.push(&State {
        theta_meas: [f64::NAN; 3],
        theta_ref: [deg(120.0); 3],
        ..State::default()
    });
    let s = screen(&m2, 0, false);
    assert!(
        s.contains("meas: no measurement") && s.contains("ref θ 120.0°"),
        "{s}"
    );
}

#[test]
fn the_robot_panel_keeps_mm_square_and_shows_both_robots() {
    use model::scene::REFERENCE_OFFSET_MM;
    use ratatui::layout::Rect;
    use rdb_mon::ui::robot_bounds;
    let kin = model::Kinematics::new(&model::Robot::default_rdb());
    let r = kin.rolling_radius();
    for area in [
        Rect::new(0, 0, 96, 20),
        Rect::new(0, 0, 60, 30),
        Rect::new(0, 0, 200, 12),
    ] {
        let (x, y) = robot_bounds(area, r);
        let per_col = (x[1] - x[0]) / f64::from(area.width - 2);
        let per_half_row = (y[1] - y[0]) / f64::from(2 * (area.height - 2));
        assert!(
            (per_col - per_half_row).abs() < 1e-9,
            "{area:?}: {per_col} vs {per_half_row}"
        );
        for (phi, at) in [(0.0, 0.0), (100f64.to_radians(), REFERENCE_OFFSET_MM)] {
            let p = model::scene::pose(&kin, &[2.1; 3], phi, at).unwrap();
            let (lo, hi) = p.bounds();
            assert!(
                lo.x >= x[0] && hi.x <= x[1] && lo.y >= y[0] && hi.y <= y[1],
                "{area:?}"
            );
        }
    }
}
