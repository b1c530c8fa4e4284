//! rdbd's configuration file: gains, playback, safety limits, supply. The
//! board's calibration is its own section, parsed by the drivers crate.

use serde::Deserialize;
use thiserror::Error;

/// The shipped configuration (`daemon/config/rdbd.toml`).
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../config/rdbd.toml");

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MagnetPolicy {
    Keep,
    Release,
}

/// What rdbd does when the servo was off for more than
/// `safety.stall_periods` (the loop stalled, or the link went stale).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AfterStall {
    /// Approach the frozen playback point again from the measured pose.
    Reapproach,
    /// End the run with a fault.
    Fault,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    pub kp_per_deg: [f64; 3],
    pub kp_min: f64,
    pub kp_max: f64,
    pub approach_speed_dps: f64,
    pub approach_tolerance_deg: f64,
    pub approach_timeout_s: f64,
    /// |duty| never exceeds this while approaching (at the start and after
    /// a stall).
    pub approach_max_duty: f64,
    pub hold_s: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    pub link_stale_cycles: u32,
    pub link_fault_ms: u32,
    pub joint_limit_margin_deg: f64,
    pub motor_current_limit_a: f64,
    pub motor_current_time_ms: u32,
    pub max_consecutive_overruns: u32,
    /// More periods than this without a command (a late wake-up) or without
    /// a sample (a stale link) is a stall: see `after_stall`.
    pub stall_periods: u32,
    pub after_stall: AfterStall,
    pub magnets_on_stop: MagnetPolicy,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupplyConfig {
    pub voltage_v: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub control: ControlConfig,
    pub safety: SafetyConfig,
    pub supply: SupplyConfig,
}

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("not valid TOML, or missing/unknown keys: {0}")]
    Parse(#[from] toml::de::Error),
    #[error("{key} = {value}: {why}")]
    Value {
        key: &'static str,
        value: String,
        why: &'static str,
    },
}

fn check(
    ok: bool,
    key: &'static str,
    value: impl std::fmt::Debug,
    why: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Value {
            key,
            value: format!("{value:?}"),
            why,
        })
    }
}

impl Config {
    pub fn default_config() -> Config {
        Config::from_toml_str(DEFAULT_CONFIG_TOML)
            .expect("the shipped daemon/config/rdbd.toml is valid")
    }

    /// Parses the file's daemon sections; other top-level tables (the board's
    /// `[calibration]`) are left to their owners.
    pub fn from_toml_str(text: &str) -> Result<Config, ConfigError> {
        #[derive(Deserialize)]
        struct Whole {
            control: ControlConfig,
            safety: SafetyConfig,
            supply: SupplyConfig,
        }
        let value: toml::Table = toml::from_str(text)?;
        for key in value.keys() {
            if !["control", "safety", "supply", "calibration"].contains(&key.as_str()) {
                return Err(ConfigError::Value {
                    key: "top level",
                    value: key.clone(),
                    why: "unknown table (expected [control], [safety], [supply], [calibration])",
                });
            }
        }
        let mut only_ours = value.clone();
        only_ours.remove("calibration");
        let w: Whole = only_ours.try_into()?;
        let c = Config {
            control: w.control,
            safety: w.safety,
            supply: w.supply,
        };
        c.validate()?;
        Ok(c)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let k = &self.control;
        check(
            k.kp_min >= 0.0 && k.kp_min <= k.kp_max && k.kp_max.is_finite(),
            "control.kp_min/kp_max",
            (k.kp_min, k.kp_max),
            "need 0 <= kp_min <= kp_max, finite",
        )?;
        check(
            k.kp_per_deg
                .iter()
                .all(|g| (k.kp_min..=k.kp_max).contains(g)),
            "control.kp_per_deg",
            k.kp_per_deg,
            "each gain must lie in [kp_min, kp_max]",
        )?;
        check(
            k.approach_speed_dps > 0.0 && k.approach_speed_dps <= 180.0,
            "control.approach_speed_dps",
            k.approach_speed_dps,
            "must be in (0, 180]",
        )?;
        check(
            k.approach_tolerance_deg > 0.0,
            "control.approach_tolerance_deg",
            k.approach_tolerance_deg,
            "must be > 0",
        )?;
        check(
            k.approach_timeout_s > 0.0,
            "control.approach_timeout_s",
            k.approach_timeout_s,
            "must be > 0",
        )?;
        check(
            k.approach_max_duty > 0.0 && k.approach_max_duty <= 1.0,
            "control.approach_max_duty",
            k.approach_max_duty,
            "must be in (0, 1]",
        )?;
        check(k.hold_s >= 0.0, "control.hold_s", k.hold_s, "must be >= 0")?;
        let s = &self.safety;
        check(
            s.link_stale_cycles >= 1,
            "safety.link_stale_cycles",
            s.link_stale_cycles,
            "must be >= 1",
        )?;
        check(
            s.link_fault_ms >= 10,
            "safety.link_fault_ms",
            s.link_fault_ms,
            "must be >= 10 (the board's watchdog must fit below it: docs/protocol.md)",
        )?;
        check(
            s.motor_current_limit_a > 0.0,
            "safety.motor_current_limit_a",
            s.motor_current_limit_a,
            "must be > 0",
        )?;
        check(
            s.stall_periods >= 1 && s.stall_periods < s.link_fault_ms,
            "safety.stall_periods",
            s.stall_periods,
            "must be >= 1 and below safety.link_fault_ms (a longer silence of the link is a fault)",
        )?;
        check(
            s.max_consecutive_overruns >= 1,
            "safety.max_consecutive_overruns",
            s.max_consecutive_overruns,
            "must be >= 1",
        )?;
        check(
            self.supply.voltage_v > 0.0,
            "supply.voltage_v",
            self.supply.voltage_v,
            "must be > 0",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The keys of the shipped file, as `table.key`, with the comment lines
    /// written since the previous key of the same table.
    fn shipped_keys() -> Vec<(String, Vec<&'static str>)> {
        let (mut table, mut comments, mut keys) = (String::new(), Vec::new(), Vec::new());
        for line in DEFAULT_CONFIG_TOML.lines().map(str::trim) {
            if let Some(t) = line.strip_prefix('[') {
                table = t.trim_end_matches(']').to_string();
                comments.clear();
            } else if let Some(c) = line.strip_prefix('#') {
                comments.push(c);
            } else if let Some((key, _)) = line.split_once('=') {
                keys.push((
                    format!("{table}.{}", key.trim()),
                    std::mem::take(&mut comments),
                ));
            }
        }
        keys
    }

    /// What the shipped file's header promises: every key is required (the
    /// error names the one missing) and documented by a comment above it.
    #[test]
    fn every_shipped_key_is_required_and_documented() {
        Config::default_config();
        let keys = shipped_keys();
        let tables: std::collections::BTreeSet<_> = keys
            .iter()
            .map(|(k, _)| k.split('.').next().unwrap())
            .collect();
        assert_eq!(
            tables.into_iter().collect::<Vec<_>>(),
            ["control", "safety", "supply"]
        );
        // A key directly below another shares its comment (kp_min, kp_max).
        let mut documented = false;
        for (key, comments) in &keys {
            documented = !comments.is_empty() || documented;
            assert!(documented, "{key} has no comment");
            let name = key.rsplit('.').next().unwrap();
            let without: String = DEFAULT_CONFIG_TOML
                .lines()
                .filter(|l| l.split_once('=').map(|(k, _)| k.trim()) != Some(name))
                .map(|l| format!("{l}\n"))
                .collect();
            let e = Config::from_toml_str(&without).expect_err(key);
            assert!(e.to_string().contains(name), "{key}: {e}");
        }
    }

    #[test]
    fn bad_values_are_named() {
        let e = Config::from_toml_str(&DEFAULT_CONFIG_TOML.replace(
            "kp_per_deg = [0.1, 0.1, 0.1]",
            "kp_per_deg = [0.1, 5.0, 0.1]",
        ))
        .unwrap_err();
        assert!(e.to_string().contains("control.kp_per_deg"), "{e}");
        let e = Config::from_toml_str(
            &DEFAULT_CONFIG_TOML.replace("hold_s = 2.0", "hold_s = 2.0\nhodl = 1"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("hodl"), "{e}");
        let e = Config::from_toml_str(&format!("{DEFAULT_CONFIG_TOML}\n[extra]\n")).unwrap_err();
        assert!(e.to_string().contains("extra"), "{e}");
    }

    #[test]
    fn calibration_section_is_accepted() {
        let text = format!(
            "{DEFAULT_CONFIG_TOML}\n{}",
            drivers::DEFAULT_CALIBRATION_TOML
        );
        Config::from_toml_str(&text).unwrap();
    }
}
