//! `rdb-traj scene`: the robot as rdb-bridge's and rdb-log's scene channel
//! draws it (`model::scene`), rendered to a PNG: the pose rolled to its CG
//! offset angle ψ standing on the ground, the reference pose (the same
//! joint angles rolled to φ) ghosted 250 mm to its right as in the scene,
//! the feet, the joints, the CG and its offset vector, the ground's marks.
//! The pictures in docs/img/ are made with it (docs/foxglove.md).

use clap::Args;
use model::scene::{
    ground_ticks, measured_pose, pose, RobotPose, GROUND_TICK_MM, REFERENCE_OFFSET_MM,
};
use model::{Kinematics, Robot, Vector2};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Pixels per mm.
const SCALE: f64 = 3.0;

/// What to draw.
#[derive(Args, Debug)]
pub struct SceneArgs {
    /// `closed` (the closed ring: every joint at θ_nom), an L_max in mm (8),
    /// a rolling trajectory name (8mm_10dps) or a path file (CSV).
    pub what: String,
    /// Rolling angle, degrees: a path's sample nearest to it is drawn; the
    /// closed ring is drawn rolled to it (default: its rest angle ψ).
    #[arg(long, value_name = "DEG")]
    pub phi: Option<f64>,
    /// The PNG to write.
    #[arg(long, value_name = "PNG", default_value = "out/scene.png")]
    pub out: PathBuf,
}

/// The joint angles and rolling angles of one picture, and its title.
struct Picture {
    theta: [f64; 3],
    /// Rolling angle of the pose on the left (ψ: where the CG is above the
    /// contact), measured in frame c of the link grounded at `phi`.
    psi: f64,
    /// Rolling angle of the ghosted reference (φ).
    phi: f64,
    title: String,
}

/// Runs `rdb-traj scene`; `path_of` finds a named path.
pub fn run(
    robot: &Robot,
    args: &SceneArgs,
    path_of: impl Fn(&str) -> Result<model::JointPath, Box<dyn std::error::Error>>,
) -> Result<(), Box<dyn std::error::Error>> {
    let kin = Kinematics::new(robot);
    if let Some(p) = args.phi {
        if !p.is_finite() {
            return Err(format!("--phi {p}: not a number of degrees").into());
        }
    }
    let picture = if args.what == "closed" {
        let theta = [robot.theta_nom; 3];
        let rest = kin.cg_offset(&theta, 0).angle;
        let phi = args
            .phi
            .map_or(rest, |p| p.to_radians().rem_euclid(std::f64::consts::TAU));
        Picture {
            theta,
            psi: kin.cg_offset_at(&theta, phi).angle,
            phi,
            title: "The closed ring (θ = θ_nom)".into(),
        }
    } else {
        let path = path_of(&args.what)?;
        let want = args
            .phi
            .unwrap_or(120.0)
            .to_radians()
            .rem_euclid(std::f64::consts::TAU);
        let s = path
            .samples
            .iter()
            .min_by(|a, b| (a.phi - want).abs().total_cmp(&(b.phi - want).abs()))
            .ok_or_else(|| format!("{}: the path has no samples", args.what))?;
        Picture {
            theta: s.theta,
            psi: s.psi,
            phi: s.phi,
            title: format!(
                "Path L_max = {} mm at φ = {:.1}°",
                path.spec.l_max,
                s.phi.to_degrees()
            ),
        }
    };
    let drawn = measured_pose(&kin, &picture.theta, picture.psi, picture.phi, 0.0)
        .ok_or_else(|| format!("{}: an angle is not finite", args.what))?;
    let reference = pose(&kin, &picture.theta, picture.phi, REFERENCE_OFFSET_MM)
        .ok_or_else(|| format!("{}: an angle is not finite", args.what))?;
    draw(
        &drawn,
        &reference,
        &picture.title,
        kin.rolling_radius(),
        &args.out,
    )
    .map_err(|e| format!("--out {}: {e}", args.out.display()))?;
    files::outln!(
        "wrote {} (θ = {:.2}° {:.2}° {:.2}°, ψ = {:.2}°, L = {:.3} mm)",
        args.out.display(),
        picture.theta[0].to_degrees(),
        picture.theta[1].to_degrees(),
        picture.theta[2].to_degrees(),
        drawn.offset.angle.to_degrees(),
        drawn.offset.length
    )?;
    Ok(())
}

fn xy(p: &Vector2<f64>) -> (f64, f64) {
    (p.x, p.y)
}

/// One pose's outlines, feet, joints, CG and offset vector.
fn draw_pose<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    p: &RobotPose,
    colour: RGBAColor,
    ink: RGBAColor,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    for outline in &p.links {
        chart.draw_series(std::iter::once(Polygon::new(
            outline.iter().map(xy).collect::<Vec<_>>(),
            colour.mix(0.12),
        )))?;
        chart.draw_series(std::iter::once(PathElement::new(
            outline.iter().map(xy).collect::<Vec<_>>(),
            colour.stroke_width(2),
        )))?;
    }
    for foot in &p.feet {
        chart.draw_series(std::iter::once(PathElement::new(
            foot.iter().map(xy).collect::<Vec<_>>(),
            ink.stroke_width(5),
        )))?;
    }
    for j in &p.joints {
        chart.draw_series(std::iter::once(Circle::new(xy(j), 5, ink.filled())))?;
    }
    // The rolling centre, and the offset vector from it to the CG.
    let c = p.centre;
    chart.draw_series(std::iter::once(Cross::new(xy(&c), 5, ink.stroke_width(1))))?;
    // True to scale, as in the scene channel: 0.4 mm in the closed ring.
    let v = p.offset_vector();
    let tip = c + v;
    let red = RGBAColor(200, 20, 20, ink.3);
    chart.draw_series(std::iter::once(PathElement::new(
        vec![xy(&c), xy(&tip)],
        red.stroke_width(2),
    )))?;
    if v.norm() > 1e-9 {
        let back = -v.normalize() * v.norm().min(3.0);
        let side = Vector2::new(-back.y, back.x) * 0.5;
        for h in [tip + back + side, tip + back - side] {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![xy(&tip), xy(&h)],
                red.stroke_width(2),
            )))?;
        }
    }
    chart.draw_series(std::iter::once(Circle::new(xy(&p.cg), 3, red.filled())))?;
    Ok(())
}

/// Draws the picture into `file`.
fn draw(
    drawn: &RobotPose,
    reference: &RobotPose,
    title: &str,
    r: f64,
    file: &Path,
) -> Result<(), Box<dyn std::error::Error>> {
    let (x0, x1) = (-150.0, REFERENCE_OFFSET_MM + 150.0);
    let (y0, y1) = (-25.0, 2.0 * r + 45.0);
    let (caption, legend) = (60u32, 70u32);
    let size = (
        ((x1 - x0) * SCALE) as u32 + 20,
        ((y1 - y0) * SCALE) as u32 + caption + legend,
    );
    if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let root = BitMapBackend::new(file, size).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(size.1 - legend);
    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 26))
        .margin(10)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let grey = RGBColor(110, 110, 110);
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(x0, 0.0), (x1, 0.0)],
        grey.stroke_width(2),
    )))?;
    for x in ground_ticks(r, drawn.phi, x0, x1, GROUND_TICK_MM) {
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(x, 0.0), (x, -8.0)],
            grey.stroke_width(1),
        )))?;
    }
    draw_pose(
        &mut chart,
        reference,
        RGBAColor(128, 128, 128, 0.45),
        RGBAColor(128, 128, 128, 0.45),
    )?;
    draw_pose(
        &mut chart,
        drawn,
        RGBAColor(26, 115, 217, 1.0),
        RGBAColor(38, 38, 38, 1.0),
    )?;
    let label = |p: &RobotPose, name: &str| {
        format!(
            "{name}: θ {:.1}° {:.1}° {:.1}°, rolled to {:.2}°, L {:.3} mm, ψ {:.2}°, link {} on the ground",
            p.theta[0].to_degrees(),
            p.theta[1].to_degrees(),
            p.theta[2].to_degrees(),
            p.phi.to_degrees(),
            p.offset.length,
            p.offset.angle.to_degrees(),
            p.grounded
        )
    };
    let font = ("sans-serif", 17).into_font();
    bottom.draw(&Text::new(
        label(drawn, "left, at ψ (as measured)"),
        (14, 4),
        font.clone(),
    ))?;
    bottom.draw(&Text::new(
        label(reference, "right, ghosted, at φ (the reference)"),
        (14, 26),
        font.clone(),
    ))?;
    bottom.draw(&Text::new(
        format!("links as outlines (rim arc and chord), feet black, joints dots, + rolling centre, red: CG and its offset vector from the centre (true to scale); ground marks every 50 mm; 1 mm = {SCALE} px"),
        (14, 48),
        font,
    ))?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_size(file: &Path) -> (u32, u32) {
        let b = std::fs::read(file).unwrap();
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{} is a PNG", file.display());
        let be = |i: usize| u32::from_be_bytes(b[i..i + 4].try_into().unwrap());
        (be(16), be(20))
    }

    #[test]
    fn the_closed_ring_is_drawn_and_a_bad_angle_named() {
        let dir = kit::dir::temp_dir("traj-scene");
        let out = dir.join("ring.png");
        let robot = Robot::default_rdb();
        let none = |w: &str| -> Result<model::JointPath, Box<dyn std::error::Error>> {
            Err(format!("no path {w}").into())
        };
        let args = SceneArgs {
            what: "closed".into(),
            phi: None,
            out: out.clone(),
        };
        run(&robot, &args, none).unwrap();
        // 550 mm by 2R + 70 mm at 3 px/mm, with the caption and the legend.
        let (w, h) = png_size(&out);
        assert_eq!(w, (550.0 * SCALE) as u32 + 20);
        assert!(h > 600 && h < 1000, "{h}");
        let args = SceneArgs {
            what: "closed".into(),
            phi: Some(f64::NAN),
            out: out.clone(),
        };
        assert!(run(&robot, &args, none)
            .unwrap_err()
            .to_string()
            .contains("--phi NaN"));
        let args = SceneArgs {
            what: "9".into(),
            phi: None,
            out,
        };
        assert_eq!(
            run(&robot, &args, none).unwrap_err().to_string(),
            "no path 9"
        );
    }
}
