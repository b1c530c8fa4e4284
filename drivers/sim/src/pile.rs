//! The carpet pile's rolling resistance with hysteresis: a Dahl (bristle)
//! law on the rolling angle φ (docs/simulator.md, "Pile hysteresis").
//!
//! The pile under the rim deflects elastically, stiffness σ (N·m/rad), up to
//! a saturation torque τ_c, along
//!
//! ```text
//! dτ/dφ = σ·(1 − τ/τ_c·sgn(φ̇))        the torque τ resists φ: Q_φ = −τ
//! ```
//!
//! so |τ| ≤ τ_c, a torque below τ_c on the robot gives a bounded deflection
//! (a creep, not a roll), rolling on saturates at τ_c (the Coulomb rolling
//! resistance), and the pile gives back, when the rim stops, what it stores
//! (τ²/(2σ)) less its hysteresis loss |φ̇|·τ²/τ_c ≥ 0: the energy of robot
//! and pile never rises. σ → ∞ is Coulomb rolling resistance at τ_c without
//! a static threshold; σ = 0 turns the law off (the simulator's Coulomb
//! stick-slip instead).

/// The pile's law: stiffness and saturation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pile {
    /// σ, N·m/rad; 0: no pile law.
    pub stiffness: f64,
    /// τ_c, N·m.
    pub saturation: f64,
}

impl Pile {
    /// Whether the law is on (σ > 0).
    pub fn is_on(&self) -> bool {
        self.stiffness > 0.0
    }

    /// dτ/dφ at pile torque `tau` with the rim moving along `dir` (−1, 0 or
    /// 1; 0 at rest, where the pile is a spring of stiffness σ), N·m/rad:
    /// between 0 (saturated, moving on) and 2σ (saturated, reversing).
    pub fn slope(&self, tau: f64, dir: f64) -> f64 {
        if self.saturation <= 0.0 {
            return 0.0;
        }
        (self.stiffness * (1.0 - tau / self.saturation * dir)).max(0.0)
    }

    /// The pile torque after the rim turned by `dphi` from pile torque
    /// `tau`: the law's exact solution for one direction of travel,
    /// τ' = s·τ_c + (τ − s·τ_c)·exp(−σ·|Δφ|/τ_c), s = sgn(Δφ), so it never
    /// leaves ±τ_c however stiff the pile or long the step.
    pub fn advance(&self, tau: f64, dphi: f64) -> f64 {
        if self.saturation <= 0.0 {
            return 0.0;
        }
        if dphi == 0.0 {
            return tau;
        }
        let s = dphi.signum() * self.saturation;
        s + (tau - s) * (-self.stiffness * dphi.abs() / self.saturation).exp()
    }

    /// Energy stored in the deflected pile at torque `tau`, J.
    pub fn energy_j(&self, tau: f64) -> f64 {
        if self.is_on() {
            tau * tau / (2.0 * self.stiffness)
        } else {
            0.0
        }
    }

    /// Energy the hysteresis dissipates while the rim turns by `dphi` at
    /// pile torque `tau`, |Δφ|·τ²/τ_c, J (to first order in Δφ).
    pub fn loss_j(&self, tau: f64, dphi: f64) -> f64 {
        if self.saturation <= 0.0 {
            return 0.0;
        }
        dphi.abs() * tau * tau / self.saturation
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PILE: Pile = Pile {
        stiffness: 2.0,
        saturation: 4e-3,
    };

    /// Turns the rim through `cycles` of φ = A·sin(2π·t) in `steps` per
    /// cycle from a relaxed pile (enough for the loop to settle: its start
    /// decays as exp(−4·σ·A/τ_c) a cycle); returns, over the last cycle, the work the
    /// rim did on the pile (∮τ dφ, the loop's area), the hysteresis loss and
    /// the change of the pile's stored energy.
    fn loop_over(amplitude: f64, cycles: usize, steps: usize) -> (f64, f64, f64) {
        let (mut tau, mut phi) = (0.0f64, 0.0f64);
        let (mut area, mut loss, mut stored) = (0.0, 0.0, 0.0);
        for i in 1..=cycles * steps {
            let next = amplitude * (std::f64::consts::TAU * i as f64 / steps as f64).sin();
            let after = PILE.advance(tau, next - phi);
            if i > (cycles - 1) * steps {
                area += 0.5 * (tau + after) * (next - phi);
                loss += PILE.loss_j(0.5 * (tau + after), next - phi);
                stored += PILE.energy_j(after) - PILE.energy_j(tau);
            }
            (tau, phi) = (after, next);
            assert!(tau.abs() <= PILE.saturation, "{tau}");
        }
        (area, loss, stored)
    }

    /// A slow back-and-forth of the rim traces a closed loop in (φ, τ): its
    /// area is the energy the hysteresis dissipated, and the pile stores
    /// none of it over a cycle. Into saturation the loop tends to the
    /// Coulomb rectangle 4·τ_c·A less the elastic corners.
    #[test]
    fn a_back_and_forth_traces_a_loop_whose_area_is_the_loss() {
        let sat = PILE.saturation / PILE.stiffness; // 2 mrad
        for amplitude in [0.2 * sat, sat, 10.0 * sat] {
            let (area, loss, stored) = loop_over(amplitude, 30, 4000);
            assert!(area > 0.0, "no loss at A = {amplitude}");
            assert!(stored.abs() < 1e-6 * area, "stored {stored} J over a cycle");
            assert!(
                (loss / area - 1.0).abs() < 1e-3,
                "A = {amplitude}: loop {area} J, loss {loss} J"
            );
            let coulomb = 4.0 * PILE.saturation * amplitude;
            assert!(area < coulomb, "{area} vs {coulomb}");
            if amplitude > 5.0 * sat {
                assert!(area > 0.7 * coulomb, "{area} vs {coulomb}");
            }
        }
        // Small swings are nearly elastic: the loss grows as A³, not A.
        let (small, ..) = loop_over(0.05 * sat, 30, 4000);
        let (double, ..) = loop_over(0.1 * sat, 30, 4000);
        assert!((double / small - 8.0).abs() < 0.5, "{}", double / small);
    }

    /// The exact step stays on the law however long the step: one step of
    /// Δφ equals many small ones, and a stiff pile saturates without
    /// overshooting τ_c.
    #[test]
    fn the_step_is_exact_for_any_length() {
        let one = PILE.advance(1e-3, 5e-3);
        let many = (0..1000).fold(1e-3, |t, _| PILE.advance(t, 5e-6));
        assert!((one - many).abs() < 1e-15, "{one} vs {many}");
        let stiff = Pile {
            stiffness: 1e9,
            saturation: 4e-3,
        };
        assert_eq!(stiff.advance(-4e-3, 1e-4), 4e-3);
        assert_eq!(stiff.slope(4e-3, 1.0), 0.0);
        assert_eq!(stiff.slope(4e-3, -1.0), 2e9);
        // No saturation, no pile torque.
        let none = Pile {
            stiffness: 2.0,
            saturation: 0.0,
        };
        assert_eq!(none.advance(0.0, 1.0), 0.0);
    }
}
