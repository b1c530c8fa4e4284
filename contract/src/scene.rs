//! `/rdb/scene`: the robot drawn in the plane as Foxglove's
//! `foxglove.SceneUpdate` (a copy of the part of Foxglove's scene types the
//! scene uses, as JSON), built from `model::scene` by [`SceneBuilder`].

use std::borrow::Cow;

use ipc::{Event, State};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::Message;

/// of this gets one (≈ 30 Hz at 1 kHz). A picture at 1 kHz would be 30
/// times the bytes of no use to an eye (docs/foxglove.md).
pub const SCENE_EVERY_CYCLES: u64 = 33;

/// The scene's frame of reference (`frame_id`): x along the ground, y up,
/// metres; the robot's contact with the ground at x = 0.
pub const SCENE_FRAME: &str = "rdb_ground";

/// How far to the right of the measured robot the reference pose stands, mm.
pub const SCENE_REFERENCE_OFFSET_MM: f64 = model::scene::REFERENCE_OFFSET_MM;

/// The scene's ids of its entities: the ground, the measured pose, the reference pose.
pub const SCENE_ENTITIES: [&str; 3] = ["ground", "measured", "reference"];

/// A time as Foxglove's JSON messages write it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneTime {
    /// Seconds since the Unix epoch.
    pub sec: u64,
    /// Nanoseconds, 0..1e9.
    pub nsec: u32,
}

impl SceneTime {
    /// `ns` since the Unix epoch.
    pub fn from_ns(ns: u64) -> SceneTime {
        SceneTime {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// A point or vector, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneVector {
    /// x, m (along the ground).
    pub x: f64,
    /// y, m (up).
    pub y: f64,
    /// z, m (0: the robot is planar).
    pub z: f64,
}

/// An orientation as a quaternion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneQuaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl SceneQuaternion {
    /// A turn by `angle` (rad) about z.
    pub fn about_z(angle: f64) -> SceneQuaternion {
        let (s, c) = (angle / 2.0).sin_cos();
        SceneQuaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

/// A position and orientation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct ScenePose {
    /// Position, m.
    pub position: SceneVector,
    /// Orientation.
    pub orientation: SceneQuaternion,
}

impl ScenePose {
    /// At `position`, turned by `angle` (rad) about z.
    pub fn at(position: SceneVector, angle: f64) -> ScenePose {
        ScenePose {
            position,
            orientation: SceneQuaternion::about_z(angle),
        }
    }
}

/// A colour, each component 0..1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneColor {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha (opacity).
    pub a: f64,
}

/// A polyline (foxglove.LinePrimitive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneLine {
    /// 0 line strip (connected points), 1 line loop, 2 line list (pairs).
    #[serde(rename = "type")]
    pub kind: u8,
    /// Origin of the points.
    pub pose: ScenePose,
    /// Width in screen pixels (scale_invariant).
    pub thickness: f64,
    /// True: thickness is in pixels.
    pub scale_invariant: bool,
    /// The points, m.
    pub points: Vec<SceneVector>,
    /// Colour of the whole line.
    pub color: SceneColor,
    /// Per-point colours (empty: `color`).
    pub colors: Vec<SceneColor>,
    /// Indices into points (empty: all in order).
    pub indices: Vec<u32>,
}

/// A sphere (foxglove.SpherePrimitive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneSphere {
    /// Centre.
    pub pose: ScenePose,
    /// Diameter along each axis, m.
    pub size: SceneVector,
    /// Colour.
    pub color: SceneColor,
}

/// An arrow from its pose along its x axis (foxglove.ArrowPrimitive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneArrow {
    /// Tail, and the direction as a turn of +x.
    pub pose: ScenePose,
    /// Shaft length, m.
    pub shaft_length: f64,
    /// Shaft diameter, m.
    pub shaft_diameter: f64,
    /// Head length, m.
    pub head_length: f64,
    /// Head diameter, m.
    pub head_diameter: f64,
    /// Colour.
    pub color: SceneColor,
}

/// A label (foxglove.TextPrimitive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneText {
    /// Where the text is.
    pub pose: ScenePose,
    /// True: always faces the camera.
    pub billboard: bool,
    /// Font size (pixels when scale_invariant).
    pub font_size: f64,
    /// True: font_size is in pixels.
    pub scale_invariant: bool,
    /// Colour.
    pub color: SceneColor,
    /// The text.
    pub text: String,
}

/// A key and its value.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneKeyValue {
    /// Key.
    pub key: Cow<'static, str>,
    /// Value.
    pub value: String,
}

/// A primitive kind the scene never uses (cubes, cylinders, triangles,
/// models): its lists are always empty.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneUnused {}

/// A deletion (foxglove.SceneEntityDeletion); the scene sends none, each
/// entity replaces the one of its id.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneDeletion {
    /// Entities older than this are deleted.
    pub timestamp: SceneTime,
    /// 0: the entity `id`, 1: all.
    #[serde(rename = "type")]
    pub kind: u8,
    /// The entity to delete.
    pub id: String,
}

/// One thing drawn (foxglove.SceneEntity): the ground, the measured pose or the reference pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(inline)]
pub struct SceneEntity {
    /// Wall-clock time of the cycle drawn.
    pub timestamp: SceneTime,
    /// Frame of reference: rdb_ground.
    pub frame_id: Cow<'static, str>,
    /// ground, measured or reference: each replaces the previous entity of its id.
    pub id: Cow<'static, str>,
    /// Zero: shown until replaced.
    pub lifetime: SceneTime,
    /// False.
    pub frame_locked: bool,
    /// What was drawn, in degrees and mm: cycle, theta_deg, phi_deg, L_mm, psi_deg, grounded_link, robot.
    pub metadata: Vec<SceneKeyValue>,
    /// The CG offset vector, from the rolling centre (its tail) to the CG.
    pub arrows: Vec<SceneArrow>,
    /// Unused (empty).
    #[schemars(extend("maxItems" = 0))]
    pub cubes: Vec<SceneUnused>,
    /// Joints 1..3, then the CG.
    pub spheres: Vec<SceneSphere>,
    /// Unused (empty).
    #[schemars(extend("maxItems" = 0))]
    pub cylinders: Vec<SceneUnused>,
    /// A pose: links 0..3 (closed outlines: rim arc and chord), then foot one and foot two. The ground: its line, then its tick marks.
    pub lines: Vec<SceneLine>,
    /// Unused (empty).
    #[schemars(extend("maxItems" = 0))]
    pub triangles: Vec<SceneUnused>,
    /// A label naming the pose and its angles in degrees.
    pub texts: Vec<SceneText>,
    /// Unused (empty).
    #[schemars(extend("maxItems" = 0))]
    pub models: Vec<SceneUnused>,
}

/// The robot drawn in the plane (foxglove.SceneUpdate), every 33rd cycle: the measured pose (theta_meas rolled to psi) with its contact at x = 0, the reference pose (theta_ref rolled to phi_ref) 0.25 m to its right, the ground; metres, frame rdb_ground (x along the ground, y up).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneMessage {
    /// Entities to delete: none (each entity replaces the one of its id).
    pub deletions: Vec<SceneDeletion>,
    /// The entities: ground, measured, reference.
    pub entities: Vec<SceneEntity>,
}

impl Message for SceneMessage {
    const TOPIC: &'static str = "/rdb/scene";
    // Foxglove's 3D panel draws a channel of this schema name.
    const SCHEMA_NAME: &'static str = "foxglove.SceneUpdate";
    const KIND: &'static str = "scene";
}

/// mm to m, rounded to 0.01 mm: shorter JSON, far below what a screen
/// shows. `+ 0.0` writes −0 as 0.
fn metres(mm: f64) -> f64 {
    (mm * 100.0).round() / 100_000.0 + 0.0
}

fn point(p: model::Vector2<f64>) -> SceneVector {
    SceneVector {
        x: metres(p.x),
        y: metres(p.y),
        z: 0.0,
    }
}

const IDENTITY: SceneQuaternion = SceneQuaternion {
    x: 0.0,
    y: 0.0,
    z: 0.0,
    w: 1.0,
};

fn origin() -> ScenePose {
    ScenePose {
        position: SceneVector::default(),
        orientation: IDENTITY,
    }
}

fn line(kind: u8, points: Vec<SceneVector>, thickness: f64, color: SceneColor) -> SceneLine {
    SceneLine {
        kind,
        pose: origin(),
        thickness,
        scale_invariant: true,
        points,
        color,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn sphere(at: model::Vector2<f64>, diameter_mm: f64, color: SceneColor) -> SceneSphere {
    let d = metres(diameter_mm);
    SceneSphere {
        pose: ScenePose::at(point(at), 0.0),
        size: SceneVector { x: d, y: d, z: d },
        color,
    }
}

fn colour(r: f64, g: f64, b: f64, a: f64) -> SceneColor {
    SceneColor { r, g, b, a }
}

fn kv(key: &'static str, value: String) -> SceneKeyValue {
    SceneKeyValue {
        key: Cow::Borrowed(key),
        value,
    }
}

fn degrees3(a: &[f64; 3]) -> String {
    format!(
        "[{:.2},{:.2},{:.2}]",
        a[0].to_degrees(),
        a[1].to_degrees(),
        a[2].to_degrees()
    )
}

/// How one pose is coloured.
struct Style {
    links: SceneColor,
    feet: SceneColor,
    joints: SceneColor,
    cg: SceneColor,
}

fn empty_entity(id: &'static str, stamp: SceneTime) -> SceneEntity {
    SceneEntity {
        timestamp: stamp,
        frame_id: Cow::Borrowed(SCENE_FRAME),
        id: Cow::Borrowed(id),
        lifetime: SceneTime::default(),
        frame_locked: false,
        metadata: Vec::new(),
        arrows: Vec::new(),
        cubes: Vec::new(),
        spheres: Vec::new(),
        cylinders: Vec::new(),
        lines: Vec::new(),
        triangles: Vec::new(),
        texts: Vec::new(),
        models: Vec::new(),
    }
}

/// The entity of one pose; with no pose (an angle not finite) an entity
/// without primitives, so that the last picture does not linger.
fn pose_entity(
    id: &'static str,
    stamp: SceneTime,
    pose: Option<&model::scene::RobotPose>,
    label: &str,
    style: &Style,
) -> SceneEntity {
    let mut e = empty_entity(id, stamp);
    let Some(p) = pose else {
        e.metadata
            .push(kv("drawn", "no (an angle is not finite)".into()));
        return e;
    };
    for outline in &p.links {
        e.lines.push(line(
            0,
            outline.iter().map(|q| point(*q)).collect(),
            2.0,
            style.links,
        ));
    }
    for foot in &p.feet {
        e.lines.push(line(
            0,
            foot.iter().map(|q| point(*q)).collect(),
            4.0,
            style.feet,
        ));
    }
    for j in p.joints {
        e.spheres.push(sphere(j, 6.0, style.joints));
    }
    e.spheres.push(sphere(p.cg, 8.0, style.cg));
    let v = p.offset_vector();
    let length = metres(v.norm());
    e.arrows.push(SceneArrow {
        pose: ScenePose::at(point(p.centre), v.y.atan2(v.x)),
        shaft_length: length * 0.7,
        shaft_diameter: 0.001,
        head_length: length * 0.3,
        head_diameter: 0.0025,
        color: style.cg,
    });
    let r = (p.centre - p.contact).norm();
    let above = p.contact + model::Vector2::new(0.0, 2.0 * r + 40.0);
    e.texts.push(SceneText {
        pose: ScenePose::at(point(above), 0.0),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: style.links,
        text: format!(
            "{label}  θ {:.1}° {:.1}° {:.1}°  φ {:.1}°  L {:.2} mm  ψ {:.1}°",
            p.theta[0].to_degrees(),
            p.theta[1].to_degrees(),
            p.theta[2].to_degrees(),
            p.phi.to_degrees(),
            p.offset.length,
            p.offset.angle.to_degrees()
        ),
    });
    e.metadata.extend([
        kv("theta_deg", degrees3(&p.theta)),
        kv("phi_deg", format!("{:.3}", p.phi.to_degrees())),
        kv("L_mm", format!("{:.3}", p.offset.length)),
        kv("psi_deg", format!("{:.3}", p.offset.angle.to_degrees())),
        kv("grounded_link", p.grounded.to_string()),
    ]);
    e
}

/// Builds the scene messages of a stream (rdb-log's files, rdb-bridge): it
/// follows the runs' events for the robot description rdbd ran with (the
/// `robot` RunInfo document), and draws the default robot until one comes
/// or when one does not parse (saying so once).
#[derive(Debug, Clone)]
pub struct SceneBuilder {
    kin: model::Kinematics,
    robot: String,
    description: ipc::RunDocument,
}

impl Default for SceneBuilder {
    fn default() -> Self {
        SceneBuilder::new()
    }
}

impl SceneBuilder {
    /// Draws the default robot (`robots/rdb.toml`) until a run says otherwise.
    pub fn new() -> SceneBuilder {
        SceneBuilder {
            kin: model::Kinematics::new(&model::Robot::default_rdb()),
            robot: "default".into(),
            description: ipc::RunDocument::new(ipc::RunInfoKey::Robot),
        }
    }

    /// The robot drawn: `default`, or the name in the run's description.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// Takes one of rdbd's events: a new run starts from the default robot,
    /// its `robot` RunInfo document (once complete) replaces it.
    pub fn on_event(&mut self, e: &Event) {
        let news = self.description.on_event(e);
        if news.new_run {
            self.kin = model::Kinematics::new(&model::Robot::default_rdb());
            self.robot = "default".into();
        }
        let Some(text) = news.complete else {
            return;
        };
        match model::Robot::from_toml_str(&text) {
            Ok(robot) => {
                self.kin = model::Kinematics::new(&robot);
                self.robot = robot.name;
            }
            Err(error) => tracing::warn!(
                run_id = e.run_id,
                %error,
                "the run's robot description does not parse: the scene draws the default robot"
            ),
        }
    }

    /// Whether state `s` gets a scene ([`SCENE_EVERY_CYCLES`]).
    pub fn due(s: &State) -> bool {
        s.cycle % SCENE_EVERY_CYCLES == 0
    }

    /// The measured pose of `s`: θ_meas rolled to ψ in the frame rdbd
    /// measured ψ in (the link grounded at φ_ref), contact at x = 0 (mm).
    pub fn measured(&self, s: &State) -> Option<model::scene::RobotPose> {
        model::scene::measured_pose(&self.kin, &s.theta_meas, s.psi, s.phi_ref, 0.0)
    }

    /// The reference pose of `s`: θ_ref rolled to φ_ref, contact at
    /// x = [`SCENE_REFERENCE_OFFSET_MM`].
    pub fn reference(&self, s: &State) -> Option<model::scene::RobotPose> {
        model::scene::pose(
            &self.kin,
            &s.theta_ref,
            s.phi_ref,
            SCENE_REFERENCE_OFFSET_MM,
        )
    }

    /// The scene of state `s`, stamped `wall_ns` (its log time).
    pub fn build(&self, s: &State, wall_ns: u64) -> SceneMessage {
        let stamp = SceneTime::from_ns(wall_ns);
        let measured = self.measured(s);
        let reference = self.reference(s);
        let mut ground = empty_entity(SCENE_ENTITIES[0], stamp);
        let (from, to) = (-180.0, SCENE_REFERENCE_OFFSET_MM + 180.0);
        let grey = colour(0.45, 0.45, 0.45, 1.0);
        ground.lines.push(line(
            0,
            vec![
                point(model::Vector2::new(from, 0.0)),
                point(model::Vector2::new(to, 0.0)),
            ],
            2.0,
            grey,
        ));
        let phi = if s.psi.is_finite() { s.psi } else { s.phi_ref };
        let ticks = model::scene::ground_ticks(
            self.kin.rolling_radius(),
            phi,
            from,
            to,
            model::scene::GROUND_TICK_MM,
        );
        ground.lines.push(line(
            2,
            ticks
                .iter()
                .flat_map(|&x| {
                    [
                        point(model::Vector2::new(x, 0.0)),
                        point(model::Vector2::new(x, -8.0)),
                    ]
                })
                .collect(),
            1.0,
            grey,
        ));
        let mut m = pose_entity(
            SCENE_ENTITIES[1],
            stamp,
            measured.as_ref(),
            "measured",
            &Style {
                links: colour(0.10, 0.45, 0.85, 1.0),
                feet: colour(0.15, 0.15, 0.15, 1.0),
                joints: colour(0.15, 0.15, 0.15, 1.0),
                cg: colour(0.85, 0.10, 0.10, 1.0),
            },
        );
        let mut r = pose_entity(
            SCENE_ENTITIES[2],
            stamp,
            reference.as_ref(),
            "reference",
            &Style {
                links: colour(0.5, 0.5, 0.5, 0.45),
                feet: colour(0.5, 0.5, 0.5, 0.45),
                joints: colour(0.5, 0.5, 0.5, 0.45),
                cg: colour(0.85, 0.4, 0.4, 0.45),
            },
        );
        for e in [&mut m, &mut r] {
            e.metadata.insert(0, kv("cycle", s.cycle.to_string()));
            e.metadata.push(kv("robot", self.robot.clone()));
        }
        SceneMessage {
            deletions: Vec::new(),
            entities: vec![ground, m, r],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{from_json, json_schema, write_json};
    use ipc::EventKind;
    use serde_json::Value;

    fn state(cycle: u64) -> State {
        let deg = f64::to_radians;
        State {
            run_id: 7,
            cycle,
            theta_meas: [deg(118.0), deg(125.0), deg(121.0)],
            psi: deg(100.0),
            theta_ref: [deg(119.0), deg(124.0), deg(121.5)],
            phi_ref: deg(101.0),
            ..State::default()
        }
    }

    fn encode(m: &SceneMessage) -> Vec<u8> {
        let mut buf = Vec::new();
        write_json(m, &mut buf).unwrap();
        buf
    }

    fn entity<'a>(m: &'a SceneMessage, id: &str) -> &'a SceneEntity {
        m.entities.iter().find(|e| e.id == id).unwrap()
    }

    #[test]
    fn the_scene_schema_is_foxglove_scene_update_and_self_contained() {
        assert_eq!(SceneMessage::SCHEMA_NAME, "foxglove.SceneUpdate");
        assert_eq!(SceneMessage::TOPIC, "/rdb/scene");
        let text = json_schema::<SceneMessage>();
        assert!(!text.contains("$ref") && !text.contains("$defs"), "{text}");
        let schema: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(schema["title"], "foxglove.SceneUpdate");
        let entity = &schema["properties"]["entities"]["items"];
        // What Foxglove's own schema requires of an entity, in its order.
        let required: Vec<&str> = entity["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(
            required,
            [
                "timestamp",
                "frame_id",
                "id",
                "lifetime",
                "frame_locked",
                "metadata",
                "arrows",
                "cubes",
                "spheres",
                "cylinders",
                "lines",
                "triangles",
                "texts",
                "models"
            ]
        );
        let line = &entity["properties"]["lines"]["items"]["required"];
        assert_eq!(
            line,
            &serde_json::json!([
                "type",
                "pose",
                "thickness",
                "scale_invariant",
                "points",
                "color",
                "colors",
                "indices"
            ])
        );
        for (name, p) in entity["properties"].as_object().unwrap() {
            assert!(
                p["description"].is_string(),
                "entity.{name} has no description"
            );
        }
    }

    #[test]
    fn the_outlines_are_the_model_s_in_metres_and_read_back() {
        let b = SceneBuilder::new();
        let s = state(66);
        assert!(SceneBuilder::due(&s) && !SceneBuilder::due(&state(67)));
        let m = b.build(&s, 1_700_000_000_123_456_789);
        let json = encode(&m);
        // ≈ 13 KB (≈ 2 KB compressed, 64 bytes per cycle on disk): docs/foxglove.md.
        assert!(json.len() < 15_000, "{} bytes", json.len());
        let back: SceneMessage = from_json(&json).unwrap();
        assert_eq!(back, m);
        let kin = model::Kinematics::new(&model::Robot::default_rdb());
        let g = model::kinematics::psi_link(s.phi_ref);
        for (id, theta, phi, x, g) in [
            ("measured", s.theta_meas, s.psi, 0.0, g),
            (
                "reference",
                s.theta_ref,
                s.phi_ref,
                SCENE_REFERENCE_OFFSET_MM,
                model::kinematics::grounded_link(s.phi_ref),
            ),
        ] {
            let want = model::scene::pose_on(&kin, &theta, g, phi, x).unwrap();
            let e = entity(&back, id);
            assert_eq!(e.frame_id, SCENE_FRAME);
            assert_eq!(
                e.timestamp,
                SceneTime {
                    sec: 1_700_000_000,
                    nsec: 123_456_789
                }
            );
            assert_eq!(e.lines.len(), 6, "4 links and 2 feet");
            for (line, outline) in e.lines.iter().zip(&want.links) {
                assert_eq!(line.points.len(), outline.len());
                for (p, q) in line.points.iter().zip(outline) {
                    assert!(
                        (p.x - q.x / 1000.0).abs() <= 5e-6 && (p.y - q.y / 1000.0).abs() <= 5e-6
                    );
                }
            }
            let cycle = &e.metadata[0];
            assert_eq!((&*cycle.key, cycle.value.as_str()), ("cycle", "66"));
            let cg = e.spheres[3].pose.position;
            assert!((cg.x - want.cg.x / 1000.0).abs() <= 5e-6, "{cg:?}");
        }
        assert_eq!(entity(&back, "ground").lines.len(), 2);
    }

    #[test]
    fn no_measurement_empties_its_pose() {
        let b = SceneBuilder::new();
        let mut s = state(0);
        s.theta_meas[1] = f64::NAN;
        let m = b.build(&s, 0);
        let e = entity(&m, "measured");
        assert!(e.lines.is_empty() && e.spheres.is_empty() && e.texts.is_empty());
        assert_eq!(entity(&m, "reference").lines.len(), 6);
        // NaN never reaches the JSON (it would be null where a number is required).
        assert!(!String::from_utf8(encode(&m)).unwrap().contains("null"));
    }

    #[test]
    fn the_run_s_robot_description_is_drawn() {
        let mut robot = model::Robot::default_rdb();
        robot.name = "longer feet".into();
        robot.foot_length = 60.0;
        let mut b = SceneBuilder::new();
        for e in Event::run_info(9, 0, 0, ipc::RunInfoKey::Robot, &robot.to_toml_string()) {
            b.on_event(&e);
        }
        assert_eq!(b.robot(), "longer feet");
        let foot = b.measured(&state(0)).unwrap().feet[0];
        assert!(((foot[1] - foot[0]).norm() - 60.0).abs() < 1e-9);
        // A description that does not parse: the default robot.
        for e in Event::run_info(10, 0, 0, ipc::RunInfoKey::Robot, "radius = 1") {
            b.on_event(&e);
        }
        assert_eq!(b.robot(), "default");
        // Another run starts from the default too.
        for e in Event::run_info(11, 0, 0, ipc::RunInfoKey::Robot, &robot.to_toml_string()) {
            b.on_event(&e);
        }
        assert_eq!(b.robot(), "longer feet");
        b.on_event(&Event::new(EventKind::RunStart, 12, 0, 0));
        assert_eq!(b.robot(), "default");
    }
}
