//! What a run records about itself beyond its configuration and robot, so
//! that a replay can rebuild it: the trajectory as asked, the objective the
//! path was generated with, the gains actually in use (a `--kp` on the
//! command line is not in the config file), the cycle budget, and where the
//! samples came from. Published as the run's `plan` document (TOML).

use serde::{Deserialize, Serialize};

/// A run's plan (RunInfo document `plan`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanDoc {
    /// The trajectory name as asked (`8mm_10dps`, `flip_3`).
    pub trajectory: String,
    /// The path objective (`min-articulation` or `max-length`).
    pub objective: String,
    /// The path generator (`model::Generator`, `two-starts-lead`); absent in
    /// recordings made before it was recorded, whose paths are `warm-start`.
    #[serde(default)]
    pub path_generator: Option<String>,
    /// Revolutions of a rolling path.
    pub revolutions: u32,
    /// Kp per joint at the start, duty per degree (the configuration's, or `--kp`).
    pub kp_per_deg: [f64; 3],
    /// Stop in order after this many cycles (`--duration`).
    pub max_cycles: Option<u64>,
    /// Loop period, ns.
    pub period_ns: u64,
    /// Cycles of zero output after the end.
    pub drain_cycles: u32,
    /// The loop told the controller of a late wake-up's skipped deadlines
    /// on that cycle (`LoopParams::stall_seen_at_wake`); absent (false) in
    /// recordings made before 2026-12-25, whose loop saw them a cycle later.
    #[serde(default)]
    pub stall_seen_at_wake: bool,
    /// Where the samples came from: `loopback`, `serial` or `replay`.
    pub board: String,
    /// The simulator's seed (loopback).
    pub seed: Option<u64>,
    /// The run this one replays, and its file.
    pub replay_of_run: Option<u64>,
    pub replay_of_file: Option<String>,
}

/// Why a plan document could not be read.
#[derive(Debug, thiserror::Error)]
#[error("the run's plan document is not valid: {0}")]
pub struct PlanError(#[from] toml::de::Error);

impl PlanDoc {
    /// The document's text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a plan always serialises")
    }

    /// Reads a recorded plan.
    pub fn from_toml(text: &str) -> Result<PlanDoc, PlanError> {
        Ok(toml::from_str(text)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_reads_back_as_written_and_unknown_keys_are_refused() {
        let p = PlanDoc {
            trajectory: "8mm_30dps".into(),
            objective: "min-articulation".into(),
            path_generator: Some("two-starts-lead".into()),
            revolutions: 2,
            kp_per_deg: [0.1, 0.125, 0.3],
            max_cycles: Some(6000),
            period_ns: 1_000_000,
            drain_cycles: 20,
            stall_seen_at_wake: true,
            board: "loopback".into(),
            seed: Some(7),
            replay_of_run: None,
            replay_of_file: None,
        };
        assert_eq!(PlanDoc::from_toml(&p.to_toml()).unwrap(), p);
        let e = PlanDoc::from_toml(&format!("{}\ncolour = 1\n", p.to_toml())).unwrap_err();
        assert!(e.to_string().contains("colour"), "{e}");
        // A plan recorded before the generator was: none, not an error.
        let old = p
            .to_toml()
            .replace("path_generator = \"two-starts-lead\"\n", "");
        assert!(!old.contains("path_generator"), "{old}");
        assert_eq!(PlanDoc::from_toml(&old).unwrap().path_generator, None);
    }
}
