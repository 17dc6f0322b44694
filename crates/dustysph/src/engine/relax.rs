//! Relaxation of the initial gas distribution toward a known rotating equilibrium.
//!
//! Particles placed on a smooth density profile are not in SPH force balance: the disorder of
//! any placement gives each particle a pressure-force error of order `c_s²/h` (the "E0" error
//! of SPH; Price 2012, §5.4), as large as the vertical gravity `Ω² H` when `h ≈ H`, which
//! otherwise turns into velocity dispersions of order `c_s` in the first orbit. Each iteration
//! gives every gas particle the equilibrium velocity, computes its net acceleration (SPH,
//! self-gravity, point masses, minus the centripetal acceleration of that rotation; without
//! artificial viscosity and drag) and shifts it along that residual's vertical and azimuthal
//! components by `δx = ζ h² a_res / c_s²` (at most `0.2 h`), the displacement that cancels the
//! density error behind a pressure-force error (cf. Phantom's `relax_o_matic`; Price et al.
//! 2018, §3.4). Radii are kept: the radial mass profile stays exactly the set-up one, and the
//! sharp disc edges, which are not in equilibrium, do not spread during the relaxation.

use super::{EngineError, Simulation};
use crate::drag::DragLaw;
use crate::setups::disc::Equilibrium;

/// The shifting coefficient ζ.
const SHIFT: f64 = 0.1;
/// The largest shift per iteration, in units of h.
const MAX_SHIFT: f64 = 0.2;

impl Simulation {
    /// Give every live gas particle the equilibrium velocity.
    fn set_equilibrium_velocities(&mut self, eq: &Equilibrium) {
        let p = &mut self.particles;
        for i in 0..p.len() {
            if !p.fixed[i] {
                p.v[i] = eq.velocity(p.x[i]);
            }
        }
    }

    /// Relax the gas for `eq.iterations` iterations; returns the median residual acceleration,
    /// in units of `c_s²/h`, at the first and the last iteration.
    pub(super) fn relax(&mut self, eq: &Equilibrium) -> Result<(f64, f64), EngineError> {
        let (hydro, law) = (self.hydro, self.drag.law);
        self.hydro.alpha = 0.0;
        self.hydro.beta = 0.0;
        self.drag.law = DragLaw::Off;
        let mut first = None;
        let mut last = 0.0;
        for _ in 0..eq.iterations {
            self.set_equilibrium_velocities(eq);
            self.fast_forces();
            self.derivatives(None)?;
            let p = &mut self.particles;
            let mut residuals = Vec::with_capacity(p.len());
            for i in 0..p.len() {
                if p.fixed[i] {
                    continue;
                }
                let x = p.x[i];
                let r2 = x[0] * x[0] + x[1] * x[1];
                let r = r2.sqrt();
                let v2 = p.v[i][0] * p.v[i][0] + p.v[i][1] * p.v[i][1];
                // the rotation needs -v²/R R̂; what is left over is the imbalance
                let mut res = [0.0; 3];
                for d in 0..3 {
                    res[d] = p.a[i][d] + p.a_ext[i][d];
                }
                for d in 0..2 {
                    res[d] += v2 / r2 * x[d];
                }
                let cs = eq.sound_speed(x);
                let h = p.h[i];
                residuals.push(crate::vec3::norm(res) / (cs * cs / h));
                // keep R: only the azimuthal and vertical parts move the particle
                let (c, s) = (x[0] / r, x[1] / r);
                let a_phi = -res[0] * s + res[1] * c;
                let k = SHIFT * h * h / (cs * cs);
                let (mut d_phi, mut d_z) = (k * a_phi, k * res[2]);
                let len = (d_phi * d_phi + d_z * d_z).sqrt();
                if len > MAX_SHIFT * h {
                    d_phi *= MAX_SHIFT * h / len;
                    d_z *= MAX_SHIFT * h / len;
                }
                let phi = x[1].atan2(x[0]) + d_phi / r;
                p.x[i] = [r * phi.cos(), r * phi.sin(), x[2] + d_z];
            }
            residuals.sort_by(f64::total_cmp);
            last = residuals.get(residuals.len() / 2).copied().unwrap_or(0.0);
            first.get_or_insert(last);
        }
        self.hydro = hydro;
        self.drag.law = law;
        self.set_equilibrium_velocities(eq);
        self.fast_forces();
        self.derivatives(None)?;
        self.updates = 0;
        Ok((first.unwrap_or(0.0), last))
    }
}
