//! The screen, rendered into ratatui's TestBackend.

use ipc::{Mode, State};
use ratatui::backend::TestBackend;
use ratatui::Terminal;
use rdb_mon::model::Model;
use rdb_mon::ui::{draw, View};

fn screen(model: &Model, now_ns: u64, confirm: bool) -> String {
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
