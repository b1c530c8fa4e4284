//! What a user wants to know about a generated path, in numbers.

use crate::pathgen::{Active, JointPath};
use std::fmt;

/// A closed range of φ in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    pub from_deg: f64,
    pub to_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PathSummary {
    pub l_max: f64,
    pub samples: usize,
    /// Share of samples with L within 1 % of L_max.
    pub fraction_at_l_max: f64,
    /// Where L is more than 1 % short of L_max.
    pub short_spans: Vec<Span>,
    /// Where ψ = φ could not be met (the samples are the closest shapes).
    pub infeasible_spans: Vec<Span>,
    /// Largest |θ − θ_nom| over the path, rad.
    pub max_joint_deviation: f64,
    /// Largest |ψ − φ| over the feasible samples, rad.
    pub max_psi_residual: f64,
    /// Largest change of one joint between adjacent samples, rad.
    pub max_adjacent_step: f64,
    /// Samples where a foot-interference constraint is active.
    pub foot_active_samples: usize,
    /// Samples where a joint sits at ±Δθ_allow (or its limit).
    pub joint_bound_samples: usize,
    pub evaluations: usize,
}

fn spans(path: &JointPath, pred: impl Fn(usize) -> bool) -> Vec<Span> {
    let mut out = Vec::new();
    let mut start: Option<usize> = None;
    let n = path.samples.len();
    let deg = |k: usize| path.samples[k].phi.to_degrees();
    for k in 0..n {
        match (pred(k), start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                out.push(Span {
                    from_deg: deg(s),
                    to_deg: deg(k - 1),
                });
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push(Span {
            from_deg: deg(s),
            to_deg: deg(n - 1),
        });
    }
    out
}

impl PathSummary {
    pub fn of(path: &JointPath, theta_nom: f64) -> PathSummary {
        let s = &path.samples;
        let l_max = path.spec.l_max;
        let near = |k: usize| (s[k].length - l_max).abs() <= 0.01 * l_max;
        let mut max_step: f64 = 0.0;
        for w in s.windows(2) {
            for j in 0..3 {
                max_step = max_step.max((w[1].theta[j] - w[0].theta[j]).abs());
            }
        }
        PathSummary {
            l_max,
            samples: s.len(),
            fraction_at_l_max: (0..s.len()).filter(|&k| near(k)).count() as f64 / s.len() as f64,
            short_spans: spans(path, |k| !near(k)),
            infeasible_spans: spans(path, |k| !s[k].feasible()),
            max_joint_deviation: s
                .iter()
                .flat_map(|p| p.theta.iter().map(|t| (t - theta_nom).abs()))
                .fold(0.0, f64::max),
            max_psi_residual: s
                .iter()
                .filter(|p| p.feasible())
                .map(|p| p.psi_residual.abs())
                .fold(0.0, f64::max),
            max_adjacent_step: max_step,
            foot_active_samples: s.iter().filter(|p| p.active.has(Active::FOOT)).count(),
            joint_bound_samples: s.iter().filter(|p| p.active.any_joint_bound()).count(),
            evaluations: path.evaluations,
        }
    }
}

fn fmt_spans(f: &mut fmt::Formatter<'_>, spans: &[Span]) -> fmt::Result {
    if spans.is_empty() {
        return write!(f, "none");
    }
    for (i, s) in spans.iter().enumerate() {
        if i > 0 {
            write!(f, ", ")?;
        }
        write!(f, "{:.1}°–{:.1}°", s.from_deg, s.to_deg)?;
    }
    Ok(())
}

impl fmt::Display for PathSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "L_max {} mm: L within 1 % of L_max over {:.1} % of the revolution ({} samples)",
            self.l_max,
            100.0 * self.fraction_at_l_max,
            self.samples
        )?;
        write!(f, "  short of L_max: ")?;
        fmt_spans(f, &self.short_spans)?;
        write!(f, "\n  psi = phi unreachable: ")?;
        fmt_spans(f, &self.infeasible_spans)?;
        writeln!(
            f,
            "\n  max joint deviation {:.2}°, max |psi - phi| {:.2e}° (feasible samples), max joint step {:.3}° per sample",
            self.max_joint_deviation.to_degrees(),
            self.max_psi_residual.to_degrees(),
            self.max_adjacent_step.to_degrees()
        )?;
        write!(
            f,
            "  joint at its bound in {} samples, foot constraint active in {}, {} kinematic evaluations",
            self.joint_bound_samples, self.foot_active_samples, self.evaluations
        )
    }
}
