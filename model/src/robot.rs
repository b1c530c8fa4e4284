//! The robot description: Table 1 of the paper plus what the paper leaves open
//! (Δθ_allow, foot clearance, joint limits), loaded from TOML and validated.

use crate::gait::{self, GaitKind, GaitParams, GaitStep};
use serde::Deserialize;
use thiserror::Error;

/// The robot description shipped with rdbd (`robots/rdb.toml`).
pub const DEFAULT_ROBOT_TOML: &str = include_str!("../../robots/rdb.toml");

/// One link of the chain (Table 1, i = 0..3). Units: mm, g.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// DH length a_i: from the joint before the link to the joint after it.
    pub a: f64,
    /// Mass m_i.
    pub mass: f64,
    /// CG of the link in its own frame i (at the link's distal end).
    pub cg: [f64; 2],
}

/// A validated robot description. Angles in radians, lengths in mm, masses in g.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    pub name: String,
    pub links: [Link; 4],
    pub theta_nom: f64,
    pub delta_theta_allow: f64,
    pub foot_length: f64,
    pub closed_ring_gap: f64,
    pub joint_min: [f64; 3],
    pub joint_max: [f64; 3],
    pub joint_max_speed: f64,
    /// The walking gaits' poses and settle times (`[gaits]`).
    pub gaits: GaitParams,
}

/// Why a robot description was rejected. Each message names the key at fault.
#[derive(Debug, Error)]
pub enum RobotError {
    #[error("robot description is not valid TOML or has missing/unknown keys: {0}")]
    Parse(#[from] toml::de::Error),
    #[error(
        "robot description needs exactly 4 [[link]] tables (links 0..3 of Table 1), found {0}"
    )]
    LinkCount(usize),
    #[error("{key} must be a finite number > 0, got {value}")]
    NotPositive { key: String, value: f64 },
    #[error("{key} must be finite, got {value}")]
    NotFinite { key: String, value: f64 },
    #[error(
        "joints: joint {joint} limits [{min}, {max}] deg do not contain theta_nom_deg = {nom}"
    )]
    LimitsExcludeNominal {
        joint: usize,
        min: f64,
        max: f64,
        nom: f64,
    },
    #[error("{key} = {value:?}: {why}")]
    GaitPose {
        key: String,
        value: [f64; 3],
        why: String,
    },
    #[error("{key} must be a finite number >= 0 (seconds), got {value}")]
    NotNonNegative { key: String, value: f64 },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotFile {
    name: String,
    theta_nom_deg: f64,
    delta_theta_allow_deg: f64,
    link: Vec<LinkFile>,
    feet: FeetFile,
    joints: JointsFile,
    /// Optional as a whole: descriptions written before the table existed
    /// (and the runs recorded with them) walk the shipped gaits.
    gaits: Option<GaitsFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkFile {
    a_mm: f64,
    mass_g: f64,
    cg_mm: [f64; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FeetFile {
    length_mm: f64,
    closed_ring_gap_mm: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GaitsFile {
    flip: FlipFile,
    inchworm: InchwormFile,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FlipFile {
    landing_deg: [f64; 3],
    move_settle_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InchwormFile {
    stretch_deg: [f64; 3],
    move_settle_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointsFile {
    min_deg: [f64; 3],
    max_deg: [f64; 3],
    max_speed_dps: f64,
}

/// The key of a gait's pose in `[gaits.<name>]`.
fn gait_pose_key(kind: GaitKind) -> &'static str {
    match kind {
        GaitKind::Flip => "landing_deg",
        GaitKind::Inchworm => "stretch_deg",
    }
}

fn positive(key: &str, value: f64) -> Result<f64, RobotError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(RobotError::NotPositive {
            key: key.to_string(),
            value,
        })
    }
}

fn finite(key: &str, value: f64) -> Result<f64, RobotError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(RobotError::NotFinite {
            key: key.to_string(),
            value,
        })
    }
}

impl Robot {
    /// The shipped default (`robots/rdb.toml`), which also matches the simulator.
    pub fn default_rdb() -> Robot {
        Robot::from_toml_str(DEFAULT_ROBOT_TOML).expect("the shipped robots/rdb.toml is valid")
    }

    /// Parses and validates a robot description.
    pub fn from_toml_str(text: &str) -> Result<Robot, RobotError> {
        let file: RobotFile = toml::from_str(text)?;
        if file.link.len() != 4 {
            return Err(RobotError::LinkCount(file.link.len()));
        }
        let mut links = [Link {
            a: 0.0,
            mass: 0.0,
            cg: [0.0; 2],
        }; 4];
        for (i, (slot, l)) in links.iter_mut().zip(&file.link).enumerate() {
            *slot = Link {
                a: positive(&format!("link[{i}].a_mm"), l.a_mm)?,
                mass: positive(&format!("link[{i}].mass_g"), l.mass_g)?,
                cg: [
                    finite(&format!("link[{i}].cg_mm[0]"), l.cg_mm[0])?,
                    finite(&format!("link[{i}].cg_mm[1]"), l.cg_mm[1])?,
                ],
            };
        }
        let nom = finite("theta_nom_deg", file.theta_nom_deg)?;
        positive("delta_theta_allow_deg", file.delta_theta_allow_deg)?;
        positive("feet.length_mm", file.feet.length_mm)?;
        finite("feet.closed_ring_gap_mm", file.feet.closed_ring_gap_mm)?;
        positive("joints.max_speed_dps", file.joints.max_speed_dps)?;
        for j in 0..3 {
            let (min, max) = (
                finite(&format!("joints.min_deg[{j}]"), file.joints.min_deg[j])?,
                finite(&format!("joints.max_deg[{j}]"), file.joints.max_deg[j])?,
            );
            if !(min < nom && nom < max) {
                return Err(RobotError::LimitsExcludeNominal {
                    joint: j + 1,
                    min,
                    max,
                    nom,
                });
            }
        }
        let gaits = match file.gaits {
            Some(g) => g,
            None => toml::from_str::<RobotFile>(DEFAULT_ROBOT_TOML)?
                .gaits
                .expect("the shipped robots/rdb.toml has [gaits]"),
        };
        let robot = Robot {
            name: file.name,
            links,
            theta_nom: nom.to_radians(),
            delta_theta_allow: file.delta_theta_allow_deg.to_radians(),
            foot_length: file.feet.length_mm,
            closed_ring_gap: file.feet.closed_ring_gap_mm,
            joint_min: file.joints.min_deg.map(f64::to_radians),
            joint_max: file.joints.max_deg.map(f64::to_radians),
            joint_max_speed: file.joints.max_speed_dps.to_radians(),
            gaits: GaitParams {
                flip: GaitStep {
                    pose: gaits.flip.landing_deg.map(f64::to_radians),
                    move_settle: gaits.flip.move_settle_s,
                },
                inchworm: GaitStep {
                    pose: gaits.inchworm.stretch_deg.map(f64::to_radians),
                    move_settle: gaits.inchworm.move_settle_s,
                },
            },
        };
        robot.check_gaits(
            [gaits.flip.landing_deg, gaits.inchworm.stretch_deg],
            [gaits.flip.move_settle_s, gaits.inchworm.move_settle_s],
        )?;
        Ok(robot)
    }

    /// Each gait's pose within the joint limits and walkable
    /// ([`gait::pose_problem`]), each settle time ≥ 0; `deg` and `settle`
    /// as the file gave them (flip, inchworm), for the messages.
    fn check_gaits(&self, deg: [[f64; 3]; 2], settle: [f64; 2]) -> Result<(), RobotError> {
        for (i, kind) in [GaitKind::Flip, GaitKind::Inchworm].into_iter().enumerate() {
            let pose_key = format!("gaits.{}.{}", kind.name(), gait_pose_key(kind));
            let settle_key = format!("gaits.{}.move_settle_s", kind.name());
            if !(settle[i].is_finite() && settle[i] >= 0.0) {
                return Err(RobotError::NotNonNegative {
                    key: settle_key,
                    value: settle[i],
                });
            }
            let pose_error = |why: String| RobotError::GaitPose {
                key: pose_key.clone(),
                value: deg[i],
                why,
            };
            for j in 0..3 {
                let (min, max) = (self.joint_min[j], self.joint_max[j]);
                let theta = self.gaits.of(kind).pose[j];
                if !(min <= theta && theta <= max) {
                    return Err(pose_error(format!(
                        "joint {} at {}° is outside its limits [{:.1}, {:.1}]° (joints.min_deg, joints.max_deg)",
                        j + 1,
                        deg[i][j],
                        min.to_degrees(),
                        max.to_degrees()
                    )));
                }
            }
            if let Some(why) = gait::pose_problem(self, kind, &self.gaits.of(kind).pose) {
                return Err(pose_error(why));
            }
        }
        Ok(())
    }

    /// Total mass m_t.
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum()
    }

    /// All three joints at θ_nom: the closed "perfect circle" ring.
    pub fn nominal_joints(&self) -> [f64; 3] {
        [self.theta_nom; 3]
    }

    /// Radius of the rolling circle: circumradius of the triangle O₀O₁O₂ of the
    /// nominal ring (R = a₁/√3 for the equilateral RDB).
    pub fn rolling_radius(&self) -> f64 {
        self.links[1].a / 3f64.sqrt()
    }

    /// Serialises back to the TOML format (for run metadata and cache keys).
    pub fn to_toml_string(&self) -> String {
        let mut s = format!(
            "name = {:?}\ntheta_nom_deg = {}\ndelta_theta_allow_deg = {}\n",
            self.name,
            self.theta_nom.to_degrees(),
            self.delta_theta_allow.to_degrees()
        );
        for l in &self.links {
            s += &format!(
                "\n[[link]]\na_mm = {}\nmass_g = {}\ncg_mm = [{}, {}]\n",
                l.a, l.mass, l.cg[0], l.cg[1]
            );
        }
        s += &format!(
            "\n[feet]\nlength_mm = {}\nclosed_ring_gap_mm = {}\n",
            self.foot_length, self.closed_ring_gap
        );
        let deg = |v: [f64; 3]| v.map(f64::to_degrees);
        s += &format!(
            "\n[joints]\nmin_deg = {:?}\nmax_deg = {:?}\nmax_speed_dps = {}\n",
            deg(self.joint_min),
            deg(self.joint_max),
            self.joint_max_speed.to_degrees()
        );
        for kind in [GaitKind::Flip, GaitKind::Inchworm] {
            let g = self.gaits.of(kind);
            s += &format!(
                "\n[gaits.{}]\n{} = {:?}\nmove_settle_s = {}\n",
                kind.name(),
                gait_pose_key(kind),
                g.pose.map(f64::to_degrees),
                g.move_settle
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_robot_holds_table_1() {
        let r = Robot::default_rdb();
        assert_eq!(r.links.map(|l| l.a), [84.0, 167.0, 167.0, 84.0]);
        assert_eq!(r.links.map(|l| l.mass), [182.0, 363.0, 376.0, 209.0]);
        assert_eq!(r.links[2].cg, [-90.0, -18.0]);
        assert_eq!(r.total_mass(), 1130.0);
        assert!((r.rolling_radius() - 96.417).abs() < 1e-3);
    }

    #[test]
    fn round_trips_through_toml() {
        let r = Robot::default_rdb();
        let again = Robot::from_toml_str(&r.to_toml_string()).unwrap();
        assert_eq!(r.links, again.links);
        assert!((r.theta_nom - again.theta_nom).abs() < 1e-12);
        assert_eq!(r.closed_ring_gap, again.closed_ring_gap);
    }

    fn err_of(edit: impl Fn(String) -> String) -> String {
        Robot::from_toml_str(&edit(DEFAULT_ROBOT_TOML.to_string()))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn unknown_key_is_named() {
        let e = err_of(|s| s.replace("length_mm = 48.0", "length_mm = 48.0\nlenght_mm = 3"));
        assert!(e.contains("lenght_mm"), "{e}");
    }

    #[test]
    fn missing_key_is_named() {
        let e = err_of(|s| s.replace("delta_theta_allow_deg = 30.0", ""));
        assert!(e.contains("delta_theta_allow_deg"), "{e}");
    }

    #[test]
    fn non_positive_mass_is_named() {
        let e = err_of(|s| s.replacen("mass_g = 363.0", "mass_g = -1.0", 1));
        assert!(e.contains("link[1].mass_g"), "{e}");
        let e = err_of(|s| s.replacen("a_mm = 84.0", "a_mm = 0.0", 1));
        assert!(e.contains("link[0].a_mm"), "{e}");
    }

    #[test]
    fn limits_excluding_nominal_are_rejected() {
        let e = err_of(|s| {
            s.replace(
                "max_deg = [210.0, 210.0, 210.0]",
                "max_deg = [210.0, 100.0, 210.0]",
            )
        });
        assert!(e.contains("joint 2"), "{e}");
    }

    #[test]
    fn gait_poses_outside_the_joint_limits_are_named() {
        let e = err_of(|s| {
            s.replace(
                "landing_deg = [0.0, 0.0, 0.0]",
                "landing_deg = [0.0, 250.0, -250.0]",
            )
        });
        assert!(e.contains("gaits.flip.landing_deg"), "{e}");
        assert!(e.contains("joint 2 at 250°"), "{e}");
        let e = err_of(|s| {
            s.replace(
                "stretch_deg = [135.0, 90.0, 135.0]",
                "stretch_deg = [135.0, 90.0, 235.0]",
            )
        });
        assert!(
            e.contains("gaits.inchworm.stretch_deg") && e.contains("joint 3"),
            "{e}"
        );
    }

    #[test]
    fn gait_poses_that_cannot_stand_on_both_feet_are_named() {
        // Foot two turned: not flat.
        let e = err_of(|s| {
            s.replace(
                "landing_deg = [0.0, 0.0, 0.0]",
                "landing_deg = [10.0, 0.0, 0.0]",
            )
        });
        assert!(
            e.contains("gaits.flip.landing_deg") && e.contains("flat"),
            "{e}"
        );
        // Parallel but foot two lifted off the plate.
        let e = err_of(|s| {
            s.replace(
                "landing_deg = [0.0, 0.0, 0.0]",
                "landing_deg = [10.0, -10.0, 0.0]",
            )
        });
        assert!(
            e.contains("flat") && e.contains("mm apart in height"),
            "{e}"
        );
        // B(−30°): flat, but links 1-2 reach through the plate.
        let e = err_of(|s| {
            s.replace(
                "landing_deg = [0.0, 0.0, 0.0]",
                "landing_deg = [-30.0, 60.0, -30.0]",
            )
        });
        assert!(e.contains("through the plate"), "{e}");
    }

    #[test]
    fn gait_poses_that_walk_the_wrong_way_are_named() {
        // The inchworm's stretch A(45°) as a landing: foot two behind.
        let e = err_of(|s| {
            s.replace(
                "landing_deg = [0.0, 0.0, 0.0]",
                "landing_deg = [135.0, 90.0, 135.0]",
            )
        });
        assert!(
            e.contains("gaits.flip.landing_deg") && e.contains("ahead"),
            "{e}"
        );
        let e = err_of(|s| {
            s.replace(
                "stretch_deg = [135.0, 90.0, 135.0]",
                "stretch_deg = [30.0, -60.0, 30.0]",
            )
        });
        assert!(
            e.contains("gaits.inchworm.stretch_deg") && e.contains("behind"),
            "{e}"
        );
        // The closed ring itself walks nowhere.
        let e = err_of(|s| {
            s.replace(
                "stretch_deg = [135.0, 90.0, 135.0]",
                "stretch_deg = [120.0, 120.0, 120.0]",
            )
        });
        assert!(e.contains("gaits.inchworm.stretch_deg"), "{e}");
    }

    #[test]
    fn bad_settle_times_and_gait_keys_are_named() {
        let e = err_of(|s| s.replacen("move_settle_s = 0.25", "move_settle_s = -0.1", 1));
        assert!(
            e.contains("gaits.flip.move_settle_s") && e.contains("-0.1"),
            "{e}"
        );
        let e = err_of(|s| s.replace("move_settle_s = 0.25\n", "move_settle_s = nan\n"));
        assert!(e.contains("gaits.flip.move_settle_s"), "{e}");
        let e = err_of(|s| s.replace("landing_deg", "landing_dge"));
        assert!(e.contains("landing_dge"), "{e}");
        let e = err_of(|s| s.replace("stretch_deg = [135.0, 90.0, 135.0]", ""));
        assert!(e.contains("stretch_deg"), "{e}");
    }

    #[test]
    fn a_description_without_gaits_walks_the_shipped_ones() {
        let shipped = Robot::default_rdb();
        let text = DEFAULT_ROBOT_TOML;
        let without = &text[..text.find("[gaits.flip]").unwrap()];
        let r = Robot::from_toml_str(without).unwrap();
        assert_eq!(r.gaits, shipped.gaits);
        // And the round trip keeps an edited table.
        let mut edited = shipped.clone();
        edited.gaits.flip.move_settle = 0.75;
        let again = Robot::from_toml_str(&edited.to_toml_string()).unwrap();
        assert_eq!(again.gaits.flip.move_settle, 0.75);
        assert!((again.gaits.inchworm.pose[1] - shipped.gaits.inchworm.pose[1]).abs() < 1e-12);
    }

    #[test]
    fn wrong_link_count_is_rejected() {
        let e = err_of(|s| {
            s.replacen(
                "[[link]]\na_mm = 84.0\nmass_g = 182.0\ncg_mm = [-51.0, -23.0]\n",
                "",
                1,
            )
        });
        assert!(e.contains("exactly 4"), "{e}");
    }
}
