//! Equations of state for the gas (PHYSICS.md §0, §1.4).
//!
//! * isothermal: `P = c_0² ρ`;
//! * locally isothermal: `P = c_s(R)² ρ` with `c_s(R) = c_0 (R/R_0)^(-q)`, R the cylindrical radius
//!   (vertically isothermal disc, the default) or the spherical radius (Phantom `ieos = 3`);
//! * adiabatic: `P = (γ - 1) ρ u`, `c_s = sqrt(γ P/ρ)`; u is evolved.
//!
//! Units: c_0 \[velocity\], R_0 \[length\], P \[pressure\], u [energy/mass].

use crate::vec3::Vec3;
use serde::{Deserialize, Serialize};

/// Which radius the locally isothermal sound speed depends on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RadiusKind {
    /// `R = sqrt(x² + y²)`.
    #[default]
    Cylindrical,
    /// `r = sqrt(x² + y² + z²)` (Phantom `ieos = 3`).
    Spherical,
}

/// An equation of state with its parameters in code units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Eos {
    /// Constant sound speed.
    Isothermal {
        /// Sound speed \[velocity\].
        c0: f64,
    },
    /// Sound speed a power law of radius.
    LocallyIsothermal {
        /// Sound speed at `r0` \[velocity\].
        c0: f64,
        /// Reference radius \[length\].
        r0: f64,
        /// Power-law index q of `c_s ∝ R^-q`.
        q: f64,
        /// Cylindrical or spherical radius.
        radius: RadiusKind,
    },
    /// Ideal gas with adiabatic index γ.
    Adiabatic {
        /// Adiabatic index.
        gamma: f64,
    },
}

impl Eos {
    /// Pressure \[pressure\] and sound speed \[velocity\] of gas with density `rho`, specific
    /// internal energy `u` at position `x`.
    #[inline]
    pub fn pressure_sound_speed(&self, rho: f64, u: f64, x: Vec3) -> (f64, f64) {
        match *self {
            Eos::Isothermal { c0 } => (c0 * c0 * rho, c0),
            Eos::LocallyIsothermal { c0, r0, q, radius } => {
                let r2 = x[0] * x[0] + x[1] * x[1] + if radius == RadiusKind::Spherical { x[2] * x[2] } else { 0.0 };
                let c = c0 * (r2 / (r0 * r0)).powf(-0.5 * q);
                (c * c * rho, c)
            }
            Eos::Adiabatic { gamma } => {
                let p = (gamma - 1.0) * rho * u;
                (p, (gamma * p.max(0.0) / rho).sqrt())
            }
        }
    }

    /// True if u is evolved (du/dt integrated).
    pub fn evolves_u(&self) -> bool {
        matches!(self, Eos::Adiabatic { .. })
    }

    /// Specific thermal energy for the energy budget: u itself (adiabatic) or `3/2 c_s²`
    /// (isothermal, Phantom's convention for `etherm`).
    pub fn thermal_energy(&self, rho: f64, u: f64, x: Vec3) -> f64 {
        match self {
            Eos::Adiabatic { .. } => u,
            _ => {
                let c = self.pressure_sound_speed(rho, u, x).1;
                1.5 * c * c
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_gas_and_power_law() {
        let (p, c) = Eos::Adiabatic { gamma: 5.0 / 3.0 }.pressure_sound_speed(2.0, 1.5, [0.0; 3]);
        assert!((p - 2.0).abs() < 1e-14 && (c - (5.0f64 / 3.0).sqrt()).abs() < 1e-14);
        let li = Eos::LocallyIsothermal { c0: 2.0, r0: 100.0, q: 0.375, radius: RadiusKind::Cylindrical };
        let (_, c) = li.pressure_sound_speed(1.0, 0.0, [0.0, 25.6, 50.0]);
        // (25.6/100)^(-3/8) = 1.6668..., the z offset is ignored for the cylindrical radius
        assert!((c - 2.0 * 0.256f64.powf(-0.375)).abs() < 1e-12);
        let sph = Eos::LocallyIsothermal { c0: 2.0, r0: 100.0, q: 0.375, radius: RadiusKind::Spherical };
        let (_, c2) = sph.pressure_sound_speed(1.0, 0.0, [0.0, 60.0, 80.0]);
        assert!((c2 - 2.0).abs() < 1e-12);
    }
}
