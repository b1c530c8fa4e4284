//! What the operator types at a joint's prompt, parsed and checked (pure):
//! a jog, the joint's angle, or `q`.

use super::RING_DEG;

/// The second angle of a joint must be at least this far from [`RING_DEG`]:
/// two close points give a poor gain.
pub const MIN_SEPARATION_DEG: f64 = 10.0;

/// `+` / `-`: a short jog pulse, in board periods (1 ms).
pub const SHORT_JOG_PERIODS: u64 = 100;

/// `++` / `--`: a long jog pulse, in board periods.
pub const LONG_JOG_PERIODS: u64 = 1000;

/// What the operator typed at a joint's prompt.
#[derive(Debug, Clone, PartialEq)]
pub enum JointInput {
    /// Jog: direction (+1 / −1) and pulse length in board periods.
    Jog { sign: i8, periods: u64 },
    /// The joint's angle, degrees (checked).
    Angle(f64),
    /// `q`: abort.
    Quit,
}

/// Why a line at a joint's prompt was refused; each message quotes the input
/// and says what to type instead. The session prompts again.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// Nothing typed.
    #[error("empty line: type + or - (++ or --) to jog, or the joint's angle in degrees")]
    Empty,
    /// Neither a jog nor a number.
    #[error(
        "{input:?} is not a number: type + or - (++ or --) to jog, or the joint's angle in degrees"
    )]
    NotANumber { input: String },
    /// A number that is no joint angle (beyond ±360°, or not finite).
    #[error("{input:?}: not a joint angle (degrees within ±360 expected)")]
    NotAnAngle { input: String },
    /// An angle too close to the closed ring for a good gain.
    #[error(
        "{input:?}: {deg}° is only {apart:.1}° from the closed ring's {ring}° (at least \
         {min}° needed for a good gain): move the joint further and type its angle",
        ring = RING_DEG,
        min = MIN_SEPARATION_DEG
    )]
    NearRing {
        input: String,
        deg: f64,
        /// |deg − RING_DEG|.
        apart: f64,
    },
}

/// Parses one line at a joint's prompt: `+`, `-`, `++`, `--`, `q`, or an
/// angle in degrees (optionally followed by `°` or `deg`) at least
/// [`MIN_SEPARATION_DEG`] from [`RING_DEG`]. The error names the input.
pub fn parse_joint_input(line: &str) -> Result<JointInput, InputError> {
    let t = line.trim();
    let jog = |sign, periods| Ok(JointInput::Jog { sign, periods });
    match t {
        "+" => jog(1, SHORT_JOG_PERIODS),
        "-" => jog(-1, SHORT_JOG_PERIODS),
        "++" => jog(1, LONG_JOG_PERIODS),
        "--" => jog(-1, LONG_JOG_PERIODS),
        "q" | "quit" => Ok(JointInput::Quit),
        "" => Err(InputError::Empty),
        _ => parse_angle(t).map(JointInput::Angle),
    }
}

/// `t` (trimmed, not a command) as a second-point angle, degrees.
fn parse_angle(t: &str) -> Result<f64, InputError> {
    let number = t
        .strip_suffix("deg")
        .or_else(|| t.strip_suffix('°'))
        .unwrap_or(t)
        .trim();
    let deg: f64 = number.parse().map_err(|_| InputError::NotANumber {
        input: t.to_string(),
    })?;
    if !deg.is_finite() || deg.abs() > 360.0 {
        return Err(InputError::NotAnAngle {
            input: t.to_string(),
        });
    }
    let apart = (deg - RING_DEG).abs();
    if apart < MIN_SEPARATION_DEG {
        return Err(InputError::NearRing {
            input: t.to_string(),
            deg,
            apart,
        });
    }
    Ok(deg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_input_parses_jogs_and_angles_and_names_bad_input() {
        let jog = |sign, periods| Ok(JointInput::Jog { sign, periods });
        assert_eq!(parse_joint_input("+\n"), jog(1, SHORT_JOG_PERIODS));
        assert_eq!(parse_joint_input(" - "), jog(-1, SHORT_JOG_PERIODS));
        assert_eq!(parse_joint_input("++"), jog(1, LONG_JOG_PERIODS));
        assert_eq!(parse_joint_input("--"), jog(-1, LONG_JOG_PERIODS));
        assert_eq!(parse_joint_input("q"), Ok(JointInput::Quit));
        assert_eq!(parse_joint_input("135.5"), Ok(JointInput::Angle(135.5)));
        assert_eq!(parse_joint_input("90°"), Ok(JointInput::Angle(90.0)));
        assert_eq!(parse_joint_input("-30 deg"), Ok(JointInput::Angle(-30.0)));
        let e = parse_joint_input("abc").unwrap_err().to_string();
        assert!(e.contains("\"abc\" is not a number"), "{e}");
        let e = parse_joint_input("121").unwrap_err().to_string();
        assert!(e.contains("\"121\"") && e.contains("only 1.0°"), "{e}");
        let e = parse_joint_input("+++").unwrap_err().to_string();
        assert!(e.contains("\"+++\""), "{e}");
        let e = parse_joint_input("1e9").unwrap_err().to_string();
        assert!(e.contains("±360"), "{e}");
        assert!(parse_joint_input("NaN").is_err());
        let e = parse_joint_input("").unwrap_err().to_string();
        assert!(e.contains("empty line"), "{e}");
    }
}
