//! A PNG like the paper's Fig. 4: for each path, the joint angles and the CG
//! offset length against the CG offset angle, and the CG path about the centre
//! of the rolling circle.

use model::JointPath;
use plotters::prelude::*;
use std::path::Path;

const JOINT_COLOURS: [RGBColor; 3] = [
    RGBColor(0, 90, 200),
    RGBColor(220, 60, 30),
    RGBColor(20, 150, 60),
];

/// Draws one row per path into `file` (PNG).
pub fn fig4(paths: &[JointPath], file: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let rows = paths.len().max(1) as u32;
    let root = BitMapBackend::new(file, (1500, 420 * rows)).into_drawing_area();
    root.fill(&WHITE)?;
    for (row, path) in root.split_evenly((rows as usize, 1)).iter().zip(paths) {
        let (left, cg_area) = row.split_horizontally(1080);
        let (joints_area, length_area) = left.split_vertically(250);
        let l_max = path.spec.l_max;
        let phi: Vec<f64> = path.samples.iter().map(|s| s.phi.to_degrees()).collect();

        let (lo, hi) = path
            .samples
            .iter()
            .flat_map(|s| s.theta.iter().map(|t| t.to_degrees()))
            .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        let mut joints = ChartBuilder::on(&joints_area)
            .caption(
                format!("Joint paths, Max. CG Offset Length {l_max} mm"),
                ("sans-serif", 20),
            )
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..360f64, (lo - 2.0)..(hi + 2.0))?;
        joints
            .configure_mesh()
            .x_desc("CG offset angle ψ = φ (°)")
            .y_desc("θ (°)")
            .draw()?;
        for (j, &c) in JOINT_COLOURS.iter().enumerate() {
            joints
                .draw_series(LineSeries::new(
                    phi.iter()
                        .zip(&path.samples)
                        .map(|(&p, s)| (p, s.theta[j].to_degrees())),
                    c.stroke_width(2),
                ))?
                .label(format!("θ{}", j + 1))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
        }
        joints
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;

        let mut length = ChartBuilder::on(&length_area)
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..360f64, 0f64..(l_max * 1.15))?;
        length
            .configure_mesh()
            .x_desc("CG offset angle (°)")
            .y_desc("L (mm)")
            .draw()?;
        length
            .draw_series(LineSeries::new(
                phi.iter().zip(&path.samples).map(|(&p, s)| (p, s.length)),
                BLACK.stroke_width(2),
            ))?
            .label("L")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(2)));
        // Samples where ψ = φ could not be met, in red.
        length
            .draw_series(
                path.samples
                    .iter()
                    .filter(|s| !s.feasible())
                    .map(|s| Circle::new((s.phi.to_degrees(), s.length), 2, RED.filled())),
            )?
            .label("ψ = φ not met")
            .legend(|(x, y)| Circle::new((x + 9, y), 3, RED.filled()));
        length
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;

        let r = l_max * 1.2;
        let mut cg = ChartBuilder::on(&cg_area)
            .caption("CG path in frame c", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(28)
            .y_label_area_size(40)
            .build_cartesian_2d(-r..r, -r..r)?;
        cg.configure_mesh()
            .x_desc("x_c (mm)")
            .y_desc("y_c (mm)")
            .draw()?;
        cg.draw_series(LineSeries::new(
            path.samples
                .iter()
                .map(|s| (s.length * s.psi.sin(), -s.length * s.psi.cos())),
            BLACK.stroke_width(2),
        ))?;
        cg.draw_series(std::iter::once(Circle::new((0.0, 0.0), 3, BLACK.filled())))?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::{generate, PathSpec, Robot};

    /// Width and height from a PNG's IHDR chunk (bytes 16..24).
    fn png_size(bytes: &[u8]) -> (u32, u32) {
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
        let be = |b: &[u8]| u32::from_be_bytes(b.try_into().unwrap());
        (be(&bytes[16..20]), be(&bytes[20..24]))
    }

    #[test]
    fn fig4_writes_one_row_per_path() {
        let robot = Robot::default_rdb();
        let coarse = |l| PathSpec {
            step_deg: 5.0,
            ..PathSpec::new(l)
        };
        let paths = [
            generate(&robot, &coarse(2.0), |_, _| {}),
            generate(&robot, &coarse(8.0), |_, _| {}),
        ];
        let dir = kit::dir::temp_dir("traj-fig4");
        let file = dir.join("fig4.png");
        fig4(&paths, &file).unwrap();
        let bytes = std::fs::read(&file).unwrap();
        assert_eq!(png_size(&bytes), (1500, 2 * 420));
    }

    #[test]
    fn fig4_into_a_missing_directory_is_an_error() {
        let robot = Robot::default_rdb();
        let path = generate(
            &robot,
            &PathSpec {
                step_deg: 10.0,
                ..PathSpec::new(4.0)
            },
            |_, _| {},
        );
        let file = Path::new("/nonexistent-rdb-traj-dir/fig4.png");
        assert!(fig4(&[path], file).is_err());
    }
}
