//! Every simulator parameter by its dotted key (`motor.gear_coulomb_nm`:
//! table and key of sim.toml), read and set by name, and the selection of the
//! ones to fit by glob (`motor.*,rolling.*`).

use sim::SimParams;

/// One parameter of [`SimParams`].
struct Field {
    key: &'static str,
    get: fn(&SimParams) -> f64,
    set: fn(&mut SimParams, f64),
    /// A positive physical quantity, so fittable in log space. Not: the
    /// sensors' noise (the residuals' scale), the integrator's step, the
    /// start state and the per-run perturbation (a seed's draw, not the robot).
    fittable: bool,
}

macro_rules! fields {
    ($( $table:ident . $name:ident $([$i:literal])? : $fittable:expr ),* $(,)?) => {
        &[$(Field {
            key: concat!(stringify!($table), ".", stringify!($name) $(, "[", stringify!($i), "]")?),
            get: |p| p.$table.$name $([$i])? as f64,
            set: |p, v| p.$table.$name $([$i])? = v as _,
            fittable: $fittable,
        }),*]
    };
}

/// Every field of [`SimParams`], in sim.toml's order.
const FIELDS: &[Field] = fields![
    supply.voltage_v: true,
    motor.resistance_ohm: true,
    motor.torque_constant_nm_per_a: true,
    motor.rotor_inertia_kgm2: true,
    motor.gear_ratio: true,
    motor.gear_coulomb_nm: true,
    motor.gear_load_friction: true,
    motor.gear_viscous_nm_s: true,
    motor.worm_pitch_radius_mm: true,
    motor.bridge_quiescent_a: true,
    motor.backlash_deg: true,
    motor.compliance_rad_per_nm: true,
    magnet.current_a: true,
    rolling.static_torque_nm: true,
    rolling.kinetic_torque_nm: true,
    rolling.viscous_nm_s: true,
    rolling.contact_patch_half_angle_deg: true,
    rolling.pile_stiffness_nm_per_rad: true,
    rolling.joint_crossing_decrement: true,
    rolling.gravity_m_s2: true,
    sensors.pot_noise_counts: false,
    sensors.shunt_noise_counts: false,
    integration.substeps_per_ms: false,
    initial.phi_deg: false,
    initial.theta_deg[0]: false,
    initial.theta_deg[1]: false,
    initial.theta_deg[2]: false,
    perturbation.start_phi_sd_deg: false,
    perturbation.start_theta_halfwidth_deg: false,
    perturbation.rolling_coulomb_log_sd: false,
    perturbation.rolling_viscous_log_sd: false,
];

/// What `--params` selects when it is not given: the worm drive's friction
/// and the carpet's rolling resistance, the parameters docs/simulator.md
/// calls assumed and calibrated.
pub const DEFAULT_SELECTION: &str = "motor.gear_coulomb_nm,motor.gear_load_friction,\
motor.gear_viscous_nm_s,rolling.static_torque_nm,rolling.kinetic_torque_nm,rolling.viscous_nm_s";

/// A key or a selection that names no parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KeyError {
    #[error("unknown simulator parameter {key:?}; the known ones are: {}", known().join(", "))]
    Unknown { key: String },
    #[error("{key} = {value}: {why}")]
    BadValue {
        key: &'static str,
        value: f64,
        why: &'static str,
    },
    #[error(
        "--params {pattern:?} selects no parameter the fit can move; the fittable ones are: {}",
        fittable().join(", ")
    )]
    NoMatch { pattern: String },
}

/// Every key, in sim.toml's order.
pub fn known() -> Vec<&'static str> {
    FIELDS.iter().map(|f| f.key).collect()
}

/// The keys a fit may move (positive physical quantities).
pub fn fittable() -> Vec<&'static str> {
    FIELDS
        .iter()
        .filter(|f| f.fittable)
        .map(|f| f.key)
        .collect()
}

fn field(key: &str) -> Result<&'static Field, KeyError> {
    FIELDS
        .iter()
        .find(|f| f.key == key)
        .ok_or_else(|| KeyError::Unknown { key: key.into() })
}

/// The value of `key` in `params`.
pub fn get(params: &SimParams, key: &str) -> Result<f64, KeyError> {
    Ok((field(key)?.get)(params))
}

/// `params` with `key` set to `value`. Not validated as a whole (the fit
/// moves several keys before one simulation; [`SimParams::from_toml_str`]
/// checks the written file); a count must be a whole number.
pub fn set(params: &SimParams, key: &str, value: f64) -> Result<SimParams, KeyError> {
    let f = field(key)?;
    if key == "integration.substeps_per_ms" && !(value >= 1.0 && value.fract() == 0.0) {
        return Err(KeyError::BadValue {
            key: f.key,
            value,
            why: "must be a whole number >= 1",
        });
    }
    let mut p = *params;
    (f.set)(&mut p, value);
    Ok(p)
}

/// Whether `key` matches `pattern`, where `*` stands for any run of
/// characters (the dot included) and `?` for one.
pub fn glob_matches(pattern: &str, key: &str) -> bool {
    fn matches(p: &[u8], k: &[u8]) -> bool {
        match (p.first(), k.first()) {
            (None, None) => true,
            (Some(b'*'), _) => matches(&p[1..], k) || (!k.is_empty() && matches(p, &k[1..])),
            (Some(b'?'), Some(_)) => matches(&p[1..], &k[1..]),
            (Some(a), Some(b)) if a == b => matches(&p[1..], &k[1..]),
            _ => false,
        }
    }
    matches(pattern.as_bytes(), key.as_bytes())
}

/// The fittable keys `selection` (comma-separated globs) names, in sim.toml's
/// order, each once. A pattern without a wildcard must be a known key (a
/// typo is refused with the list), and every pattern must match a fittable one.
pub fn select(selection: &str) -> Result<Vec<&'static str>, KeyError> {
    let patterns: Vec<&str> = selection
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .collect();
    if patterns.is_empty() {
        return Err(KeyError::NoMatch {
            pattern: selection.into(),
        });
    }
    for p in &patterns {
        if !p.contains(['*', '?']) {
            field(p)?;
        }
        if !FIELDS.iter().any(|f| f.fittable && glob_matches(p, f.key)) {
            return Err(KeyError::NoMatch {
                pattern: (*p).into(),
            });
        }
    }
    Ok(FIELDS
        .iter()
        .filter(|f| f.fittable && patterns.iter().any(|p| glob_matches(p, f.key)))
        .map(|f| f.key)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The value the shipped sim.toml's text gives `name` (its one line
    /// `name = value`), read from the text, not through SimParams.
    fn in_shipped_text(name: &str) -> f64 {
        let values: Vec<f64> = sim::DEFAULT_SIM_TOML
            .lines()
            .filter_map(|l| l.split_once('='))
            .filter(|(k, _)| k.trim() == name)
            .map(|(_, v)| v.trim().parse().unwrap())
            .collect();
        assert_eq!(values.len(), 1, "{name}: {values:?}");
        values[0]
    }

    #[test]
    fn every_key_reads_what_sim_toml_says_and_sets_only_itself() {
        let p = SimParams::default();
        for (key, name) in [
            ("motor.gear_coulomb_nm", "gear_coulomb_nm"),
            ("rolling.static_torque_nm", "static_torque_nm"),
            ("motor.gear_load_friction", "gear_load_friction"),
        ] {
            assert_eq!(get(&p, key).unwrap(), in_shipped_text(name), "{key}");
        }
        assert_eq!(get(&p, "initial.theta_deg[1]").unwrap(), 120.0);
        assert_eq!(get(&p, "integration.substeps_per_ms").unwrap(), 10.0);
        for key in known() {
            let v = get(&p, key).unwrap();
            let moved = set(&p, key, v + 1.0).unwrap();
            assert_eq!(get(&moved, key).unwrap(), v + 1.0, "{key}");
            for other in known().into_iter().filter(|k| *k != key) {
                assert_eq!(
                    get(&moved, other).unwrap(),
                    get(&p, other).unwrap(),
                    "{key} moved {other}"
                );
            }
        }
    }

    #[test]
    fn the_keys_are_sim_toml_s_tables_and_keys() {
        let doc: toml_edit::DocumentMut = sim::DEFAULT_SIM_TOML.parse().unwrap();
        for key in known() {
            let (table, name) = key.split_once('.').unwrap();
            let name = name.split('[').next().unwrap();
            assert!(doc[table].get(name).is_some(), "{key} not in sim.toml");
        }
        let in_file: usize = doc.iter().map(|(_, t)| t.as_table().unwrap().len()).sum();
        // theta_deg is three keys here, one array there.
        assert_eq!(known().len(), in_file + 2);
    }

    #[test]
    fn an_unknown_key_is_refused_with_the_known_ones() {
        let e = get(&SimParams::default(), "motor.gear_colomb_nm").unwrap_err();
        let text = e.to_string();
        assert!(text.contains("\"motor.gear_colomb_nm\""), "{text}");
        assert!(text.contains("motor.gear_coulomb_nm, "), "{text}");
        assert!(set(&SimParams::default(), "nope", 1.0).is_err());
        assert!(set(&SimParams::default(), "integration.substeps_per_ms", 2.5).is_err());
    }

    #[test]
    fn globs_select_fittable_keys_in_file_order() {
        assert!(glob_matches("motor.*", "motor.gear_ratio"));
        assert!(glob_matches("*.viscous*", "rolling.viscous_nm_s"));
        assert!(glob_matches("rolling.?iscous_nm_s", "rolling.viscous_nm_s"));
        assert!(!glob_matches("motor.*", "magnet.current_a"));
        assert_eq!(
            select("rolling.viscous_nm_s, motor.gear_c*").unwrap(),
            ["motor.gear_coulomb_nm", "rolling.viscous_nm_s"]
        );
        assert_eq!(select("rolling.*").unwrap().len(), 7);
        assert_eq!(
            select(DEFAULT_SELECTION).unwrap(),
            DEFAULT_SELECTION.split(',').collect::<Vec<_>>()
        );
        // Not fittable, not known, nothing matched: refused by name.
        assert!(matches!(select("initial.*"), Err(KeyError::NoMatch { .. })));
        assert!(matches!(
            select("motor.gear"),
            Err(KeyError::Unknown { .. })
        ));
        assert!(matches!(select("gear.*"), Err(KeyError::NoMatch { .. })));
        assert!(matches!(select(" , "), Err(KeyError::NoMatch { .. })));
    }
}
