//! The scene channel in the MCAP file: `/rdb/scene`, schema
//! foxglove.SceneUpdate (the bridge's), one message every
//! SCENE_EVERY_CYCLES cycles at that cycle's sequence and log time, drawing
//! the run's robot description from its RunInfo; the states read back as
//! before, and Python's mcap reader reads the file.

use std::process::Command;

use contract::{
    from_json, json_schema, Message, SceneBuilder, SceneMessage, Source, SCENE_EVERY_CYCLES,
};
use ipc::{Event, EventKind, RunInfoKey, State};
use kit::dir::temp_dir;
use rdb_log::read::read_run;
use rdb_log::writer::RunFile;

fn state(c: u64) -> State {
    let t = c as f64 * 1e-3;
    State {
        run_id: 5,
        cycle: c,
        t_ns: 1_000_000_000 + c * 1_000_000,
        t_run_ns: c * 1_000_000,
        theta_ref: [2.0 + t, 2.1, 2.2 - t],
        theta_meas: [2.0 + t * 0.9, 2.1, 2.2 - t],
        phi_ref: t,
        psi: t * 0.98,
        ..State::default()
    }
}

#[test]
fn the_file_holds_a_scene_every_33_cycles_of_the_run_s_robot() {
    let dir = temp_dir("scene");
    let mut robot = model::Robot::default_rdb();
    robot.name = "long feet".into();
    robot.foot_length = 60.0;
    let mut f = RunFile::create(&dir, "scene").unwrap();
    let mut builder = SceneBuilder::new();
    let mut start = Event::new(EventKind::RunStart, 5, 0, 999_000_000).with_text("scene");
    start.aux = u64::from(ipc::IPC_VERSION);
    let mut events = vec![start];
    events.extend(Event::run_info(
        5,
        0,
        999_000_000,
        RunInfoKey::Robot,
        &robot.to_toml_string(),
    ));
    for e in &events {
        f.write_event(e, Source::Rdbd).unwrap();
        builder.on_event(e);
    }
    let cycles = 200;
    for c in 0..cycles {
        f.write_state(&state(c)).unwrap();
    }
    let path = f.finish(Default::default(), "scene").unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let scenes: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == SceneMessage::TOPIC)
        .collect();
    let want: Vec<u64> = (0..cycles)
        .filter(|c| c % SCENE_EVERY_CYCLES == 0)
        .collect();
    assert_eq!(
        scenes
            .iter()
            .map(|m| u64::from(m.sequence))
            .collect::<Vec<_>>(),
        want
    );
    let schema = scenes[0].channel.schema.as_ref().unwrap();
    assert_eq!(
        (
            schema.name.as_str(),
            schema.encoding.as_str(),
            scenes[0].channel.message_encoding.as_str()
        ),
        ("foxglove.SceneUpdate", "jsonschema", "json")
    );
    assert_eq!(&schema.data[..], json_schema::<SceneMessage>().as_bytes());
    for m in &scenes {
        let s = state(u64::from(m.sequence));
        let got: SceneMessage = from_json(&m.data).unwrap();
        assert_eq!(got, builder.build(&s, m.log_time), "cycle {}", m.sequence);
        // The run's robot: its name and its longer feet.
        let measured = &got.entities[1];
        let name = measured
            .metadata
            .iter()
            .find(|kv| kv.key == "robot")
            .unwrap();
        assert_eq!(name.value, "long feet");
        let foot = &measured.lines[4].points;
        let len = ((foot[1].x - foot[0].x).powi(2) + (foot[1].y - foot[0].y).powi(2)).sqrt();
        assert!((len - 0.060).abs() < 2e-5, "foot {len} m");
    }
    // The scene changes nothing else: every state reads back.
    let run = read_run(&path).unwrap();
    assert_eq!(run.states.len() as u64, cycles);

    // Python's mcap reader reads the file, the scene included (skipped, saying
    // why, where python3 or its mcap package is missing: .ci/run installs it).
    let script = "import sys, json\nfrom mcap.reader import make_reader\n\
                  n = 0\n\
                  for schema, channel, msg in make_reader(open(sys.argv[1], 'rb')).iter_messages(topics=['/rdb/scene']):\n\
                  \x20   d = json.loads(msg.data); assert len(d['entities']) == 3; n += 1\n\
                  print(n)\n";
    match Command::new("python3").args(["-c", "import mcap"]).output() {
        Ok(o) if o.status.success() => {
            let out = Command::new("python3")
                .args(["-c", script])
                .arg(&path)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            assert_eq!(
                String::from_utf8_lossy(&out.stdout).trim(),
                want.len().to_string()
            );
        }
        _ => eprintln!(
            "SKIPPED the Python mcap check of {}: python3 or its mcap package is missing",
            path.display()
        ),
    }
}
