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
    /// Ticks (deadlines, missed ones included) without a new sample before
    /// the link is stale. Files written before the rename call it
    /// `link_stale_cycles`.
    #[serde(alias = "link_stale_cycles")]
    pub link_stale_ticks: u32,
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
        why: String,
    },
}

fn check(
    ok: bool,
    key: &'static str,
    value: impl std::fmt::Debug,
    why: impl Into<String>,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Value {
            key,
            value: format!("{value:?}"),
            why: why.into(),
        })
    }
}

/// The finite, physically sensible range of a numeric key: `[lo, hi]`, or
/// `(lo, hi]` when `lo` itself is refused (a zero that would mean no limit,
/// no motion or a division by zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub lo: f64,
    pub lo_open: bool,
    pub hi: f64,
    pub unit: &'static str,
}

impl Range {
    const fn closed(lo: f64, hi: f64, unit: &'static str) -> Range {
        Range {
            lo,
            lo_open: false,
            hi,
            unit,
        }
    }

    const fn above(lo: f64, hi: f64, unit: &'static str) -> Range {
        Range {
            lo_open: true,
            ..Range::closed(lo, hi, unit)
        }
    }

    /// NaN and infinities lie in no range.
    pub fn contains(&self, v: f64) -> bool {
        (if self.lo_open {
            v > self.lo
        } else {
            v >= self.lo
        }) && v <= self.hi
    }
}

/// `[0, 10] duty per degree`, as the error messages and the shipped file's
/// comments state it.
impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let open = if self.lo_open { '(' } else { '[' };
        write!(f, "{open}{}, {}]", self.lo, self.hi)?;
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

/// Every numeric key and its range. Keys of other tables than these three
/// (the calibration) are checked by their owners.
pub const RANGES: [(&str, Range); 16] = [
    (
        "control.kp_per_deg",
        Range::closed(0.0, 10.0, "duty per degree"),
    ),
    (
        "control.kp_min",
        Range::closed(0.0, 10.0, "duty per degree"),
    ),
    (
        "control.kp_max",
        Range::closed(0.0, 10.0, "duty per degree"),
    ),
    (
        "control.approach_speed_dps",
        Range::above(0.0, 180.0, "°/s"),
    ),
    (
        "control.approach_tolerance_deg",
        Range::above(0.0, 30.0, "°"),
    ),
    ("control.approach_timeout_s", Range::above(0.0, 600.0, "s")),
    ("control.approach_max_duty", Range::above(0.0, 1.0, "")),
    ("control.hold_s", Range::closed(0.0, 600.0, "s")),
    (
        "safety.link_stale_ticks",
        Range::closed(1.0, 100.0, "ticks"),
    ),
    ("safety.link_fault_ms", Range::closed(10.0, 10_000.0, "ms")),
    (
        "safety.joint_limit_margin_deg",
        Range::closed(0.0, 30.0, "°"),
    ),
    ("safety.motor_current_limit_a", Range::above(0.0, 50.0, "A")),
    (
        "safety.motor_current_time_ms",
        Range::closed(0.0, 10_000.0, "ms"),
    ),
    (
        "safety.max_consecutive_overruns",
        Range::closed(1.0, 100_000.0, ""),
    ),
    (
        "safety.stall_periods",
        Range::closed(1.0, 10_000.0, "periods"),
    ),
    ("supply.voltage_v", Range::above(0.0, 100.0, "V")),
];

/// The range of `key` in [`RANGES`].
pub fn range_of(key: &str) -> Range {
    RANGES
        .iter()
        .find(|(k, _)| *k == key)
        .map(|(_, r)| *r)
        .unwrap_or_else(|| panic!("{key} has no range in config::RANGES"))
}

/// Refuses `value` of `key` outside `range`, stated in the error.
fn in_range(key: &'static str, range: Range, value: f64, shown: String) -> Result<(), ConfigError> {
    if range.contains(value) {
        return Ok(());
    }
    Err(ConfigError::Value {
        key,
        value: shown,
        why: format!("must be within {range}"),
    })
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
                    why: "unknown table (expected [control], [safety], [supply], [calibration])"
                        .into(),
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

    /// Every numeric key of the file and its value, gains one by one.
    fn numeric_values(&self) -> Vec<(&'static str, f64, String)> {
        let (k, s) = (&self.control, &self.safety);
        let real = |key, v: f64| (key, v, format!("{v:?}"));
        let whole = |key, v: u32| (key, f64::from(v), v.to_string());
        let mut values: Vec<_> = k
            .kp_per_deg
            .iter()
            .map(|&g| real("control.kp_per_deg", g))
            .collect();
        values.extend([
            real("control.kp_min", k.kp_min),
            real("control.kp_max", k.kp_max),
            real("control.approach_speed_dps", k.approach_speed_dps),
            real("control.approach_tolerance_deg", k.approach_tolerance_deg),
            real("control.approach_timeout_s", k.approach_timeout_s),
            real("control.approach_max_duty", k.approach_max_duty),
            real("control.hold_s", k.hold_s),
            whole("safety.link_stale_ticks", s.link_stale_ticks),
            whole("safety.link_fault_ms", s.link_fault_ms),
            real("safety.joint_limit_margin_deg", s.joint_limit_margin_deg),
            real("safety.motor_current_limit_a", s.motor_current_limit_a),
            whole("safety.motor_current_time_ms", s.motor_current_time_ms),
            whole(
                "safety.max_consecutive_overruns",
                s.max_consecutive_overruns,
            ),
            whole("safety.stall_periods", s.stall_periods),
            real("supply.voltage_v", self.supply.voltage_v),
        ]);
        values
    }

    /// Every numeric key within its range ([`RANGES`]), then what keys
    /// require of each other.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, value, shown) in self.numeric_values() {
            in_range(key, range_of(key), value, shown)?;
        }
        let k = &self.control;
        check(
            k.kp_min <= k.kp_max,
            "control.kp_min/kp_max",
            (k.kp_min, k.kp_max),
            "need kp_min <= kp_max",
        )?;
        check(
            k.kp_per_deg
                .iter()
                .all(|g| (k.kp_min..=k.kp_max).contains(g)),
            "control.kp_per_deg",
            k.kp_per_deg,
            "each gain must lie in [kp_min, kp_max]",
        )?;
        let s = &self.safety;
        // At 1 kHz a tick is a millisecond: the board's watchdog must fit
        // between the stale link and the fault (docs/protocol.md).
        check(
            s.link_stale_ticks < s.link_fault_ms,
            "safety.link_stale_ticks",
            s.link_stale_ticks,
            format!(
                "must be below safety.link_fault_ms ({} ms; a tick is 1 ms): the board's watchdog must fit between the two",
                s.link_fault_ms
            ),
        )?;
        check(
            s.stall_periods < s.link_fault_ms,
            "safety.stall_periods",
            s.stall_periods,
            "must be below safety.link_fault_ms (a longer silence of the link is a fault)",
        )?;
        Ok(())
    }

    /// Checks the gains a recording's plan says its run used, by the rules
    /// of this configuration (its range, and `[kp_min, kp_max]`).
    pub fn check_plan_gains(&self, kp_per_deg: [f64; 3]) -> Result<(), ConfigError> {
        for g in kp_per_deg {
            let range = range_of("control.kp_per_deg");
            in_range("plan.kp_per_deg", range, g, format!("{kp_per_deg:?}"))?;
        }
        let k = &self.control;
        check(
            kp_per_deg.iter().all(|g| (k.kp_min..=k.kp_max).contains(g)),
            "plan.kp_per_deg",
            kp_per_deg,
            format!(
                "each gain must lie in [kp_min, kp_max] = [{}, {}] of the recorded configuration",
                k.kp_min, k.kp_max
            ),
        )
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

    /// The shipped file with `key`'s value (each gain of an array) set to
    /// `value`.
    fn with_value(key: &str, value: &str) -> String {
        let name = key.rsplit('.').next().unwrap();
        DEFAULT_CONFIG_TOML
            .lines()
            .map(|l| match l.split_once('=') {
                Some((k, v)) if k.trim() == name && v.trim().starts_with('[') => {
                    format!("{name} = [0.1, {value}, 0.1]\n")
                }
                Some((k, _)) if k.trim() == name => format!("{name} = {value}\n"),
                _ => format!("{l}\n"),
            })
            .collect()
    }

    #[test]
    fn every_numeric_key_has_a_finite_range_stated_in_the_file_and_the_error() {
        let numeric: Vec<String> = shipped_keys()
            .into_iter()
            .map(|(k, _)| k)
            .filter(|k| !["safety.magnets_on_stop", "safety.after_stall"].contains(&k.as_str()))
            .collect();
        let ranged: Vec<String> = RANGES.iter().map(|(k, _)| k.to_string()).collect();
        assert_eq!(
            ranged, numeric,
            "every numeric key has a range, in file order"
        );
        for (key, range) in RANGES {
            let name = key.rsplit('.').next().unwrap();
            assert!(range.lo.is_finite() && range.hi.is_finite() && range.lo < range.hi);
            assert!(
                DEFAULT_CONFIG_TOML.contains(&format!("{name} in {range}")),
                "the shipped file's comment states {name} in {range}"
            );
            for bad in ["inf", "-inf", "nan", "1e300", "-1", "-1.0", "4294967295"] {
                let e = Config::from_toml_str(&with_value(key, bad))
                    .map(|_| ())
                    .expect_err(&format!("{key} = {bad} is refused"));
                let text = e.to_string();
                match e {
                    // A value of the key's type outside its range.
                    ConfigError::Value { .. } => assert!(
                        text.starts_with(&format!("{key} = "))
                            && text.ends_with(&format!("must be within {range}")),
                        "{key} = {bad}: {text}"
                    ),
                    // Not of its type (a float for a count, a negative count).
                    ConfigError::Parse(_) => assert!(text.contains(name), "{key} = {bad}: {text}"),
                }
            }
            // Just past either end is refused too, the ends as stated kept.
            let above = range.hi * (1.0 + 1e-9) + 1e-9;
            let below = if range.lo_open {
                range.lo
            } else {
                range.lo - 1e-9
            };
            for v in [above, below] {
                assert!(!range.contains(v), "{key}: {v}");
            }
            assert!(range.contains(range.hi));
            assert_eq!(range.contains(range.lo), !range.lo_open);
        }
    }

    #[test]
    fn a_stale_link_longer_than_the_fault_is_refused_with_the_right_range() {
        let e = Config::from_toml_str(&with_value("safety.link_stale_ticks", "4294967295"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "safety.link_stale_ticks = 4294967295: must be within [1, 100] ticks"
        );
        let e = Config::from_toml_str(
            &with_value("safety.link_stale_ticks", "60")
                .replace("link_fault_ms = 500", "link_fault_ms = 50"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("must be below safety.link_fault_ms (50 ms"),
            "{e}"
        );
    }

    /// Configuration files (and recordings' configurations) written before
    /// the key counted ticks by name still read, the same value kept.
    #[test]
    fn the_stale_links_old_name_link_stale_cycles_still_reads() {
        let old = DEFAULT_CONFIG_TOML.replace("link_stale_ticks = 2", "link_stale_cycles = 3");
        assert!(!old.contains("link_stale_ticks ="), "{old}");
        let c = Config::from_toml_str(&old).expect("the old name reads");
        assert_eq!(c.safety.link_stale_ticks, 3);
        // Both names at once are one key given twice.
        let both = DEFAULT_CONFIG_TOML.replace(
            "link_stale_ticks = 2",
            "link_stale_ticks = 2\nlink_stale_cycles = 3",
        );
        let e = Config::from_toml_str(&both).unwrap_err().to_string();
        assert!(e.contains("duplicate field `link_stale_ticks`"), "{e}");
    }

    #[test]
    fn a_plans_gains_follow_the_rules_of_the_config() {
        let c = Config::default_config();
        c.check_plan_gains([0.1, 0.2, 1.0]).unwrap();
        for bad in [f64::NAN, f64::INFINITY, -0.1, 1.5] {
            let e = c.check_plan_gains([0.1, bad, 0.1]).unwrap_err().to_string();
            assert!(e.starts_with("plan.kp_per_deg = [0.1, "), "{bad}: {e}");
        }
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
