//! Dust settling in a vertical column of a disc (Price & Laibe 2015; Phantom
//! `setup_dustsettle`; PHYSICS.md §8.4).
//!
//! A column of isothermal gas at distance `R0` (`gravity.external_column_radius`, 50 au) from a
//! star of mass `M` (`gravity.external_mass`), feeling only the star's vertical pull
//! `g_y = -G M y/(R0² + y²)^{3/2}` (y is the vertical direction, as in Phantom), periodic in x
//! and z, open in y. The gas has `c_s = H Ω` (H/R = `eos.cs0`/v_K) and the hydrostatic
//! Gaussian `ρ = ρ0 exp(-y²/2H²)` out to |y| = 3H (`setup.rho0` the midplane density; 1e-6
//! Msun/au³ = 5.94e-13 g/cm³ as Phantom's): a cubic lattice of `setup.nx` particles across the
//! 2H-wide box is stretched in y through the Gaussian's cumulative mass. The dust, a fraction
//! `setup.dust_to_gas` of the mass on the same stretched lattice shifted by half a spacing,
//! starts at rest and settles.
//!
//! Reference: the single-grain trajectory `ÿ = g_y - ẏ/T_s(y)`, with the stopping time of the
//! engine's drag law in the initial gas at each height (`single_grain_height`), which contains
//! the terminal-velocity limit `ẏ = g_y T_s` of small grains and the damped oscillations of large
//! ones.

use super::lattice::fill_box;
use super::InitialConditions;
use crate::config::{Config, ConfigError, DragIntegration, EosKind, Lattice, SpeciesConfig};
use crate::domain::Domain;
use crate::drag::{stopping_time, DragLaw, DragParams, Grain};
use crate::particles::{NewParticle, Particles};
use crate::special::{erf, erf_inv};
use crate::units::Dim;
use std::f64::consts::PI;

/// Extent of the gas in scale heights.
const Y_MAX: f64 = 3.0;

/// Defaults: Phantom's column (R0 = 50 au, H/R = 0.05, ρ0 = 5.94e-13 g/cm³) with 1 cm grains of
/// 3 g/cm³ (St ≈ 0.085 at the midplane, so the column settles in about two orbits).
pub fn defaults(cfg: &mut Config) {
    let units = cfg.unit_system().expect("default units");
    let au = units.constants.au / units.udist;
    let r0 = 50.0 * au;
    cfg.run.name = "dustsettle".into();
    let orbit = 2.0 * PI * (r0 * r0 * r0).sqrt();
    cfg.run.t_end = 2.0 * orbit;
    cfg.run.dt_output = 0.1 * orbit;
    cfg.setup.nx = 24;
    cfg.setup.lattice = Lattice::Cubic;
    cfg.setup.rho0 = 1e-6;
    cfg.setup.dust_to_gas = 0.01;
    cfg.gravity.external_mass = 1.0;
    cfg.gravity.external_column_radius = r0;
    cfg.eos.r#type = EosKind::Isothermal;
    cfg.eos.cs0 = 0.05 * (1.0 / r0).sqrt();
    cfg.viscosity.alpha = 0.1;
    cfg.viscosity.beta = 2.0;
    cfg.dust.drag = DragLaw::EpsteinStokes;
    cfg.dust.integration = DragIntegration::Explicit;
    cfg.dust.species = vec![SpeciesConfig {
        grain_size: 1.0 / units.cgs_per_code(Dim::LENGTH),
        grain_density: Some(3.0 / units.cgs_per_code(Dim::DENSITY)),
    }];
}

/// The column's Ω, H and c_s.
pub fn column(cfg: &Config) -> (f64, f64, f64) {
    let r0 = cfg.gravity.external_column_radius;
    let omega = (cfg.gravity.external_mass / (r0 * r0 * r0)).sqrt();
    let cs = cfg.eos.cs0;
    (omega, cs / omega, cs)
}

/// A lattice stretched to `ρ0 exp(-y²/2H²)` for |y| < 3H, `nx` across the box `[-H, H]`,
/// offset by `shift` spacings; returns the points and the mass per point at density `rho0`.
fn stretched_lattice(nx: usize, h: f64, rho0: f64, shift: f64) -> (Vec<[f64; 3]>, f64, [f64; 3]) {
    let dx = 2.0 * h / nx as f64;
    // the uniform-density column of the same mass: half height Y
    let erf_max = erf(Y_MAX / std::f64::consts::SQRT_2);
    let y_eq = h * (PI / 2.0).sqrt() * erf_max;
    // as deep in z as wide in x: the kernels of the tenuous gas near 3H (h ≈ 4.5 h_mid ≈
    // 5.4 dx) must fit the periodic box (h < box/4), so nx ≥ 22
    let nz = nx;
    let half_z = 0.5 * nz as f64 * dx;
    let ny = (2.0 * y_eq / dx).round().max(2.0) as usize;
    let (pts, vol) = fill_box([-h, -y_eq, -half_z], [h, y_eq, half_z], nx, Lattice::Cubic);
    let dy = 2.0 * y_eq / ny as f64;
    let stretched = pts
        .into_iter()
        .map(|p| {
            let mut q = [p[0] + shift * dx, p[1], p[2] + shift * dx];
            for d in [0, 2] {
                let (lo, hi) = if d == 0 { (-h, h) } else { (-half_z, half_z) };
                if q[d] >= hi {
                    q[d] -= hi - lo;
                }
            }
            let u = ((p[1] + shift * dy) / y_eq).clamp(-1.0 + 1e-12, 1.0 - 1e-12);
            q[1] = std::f64::consts::SQRT_2 * h * erf_inv(u * erf_max);
            q
        })
        .collect();
    (stretched, rho0 * vol, [h, 4.0 * Y_MAX * h, half_z])
}

/// Build the column.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    if cfg.gravity.external_mass <= 0.0 || cfg.gravity.external_column_radius <= 0.0 {
        return Err(ConfigError {
            key: "gravity.external_column_radius".into(),
            value: cfg.gravity.external_column_radius.to_string(),
            message: "the dustsettle column needs gravity.external_mass > 0 and gravity.external_column_radius > 0"
                .into(),
        });
    }
    if cfg.eos.r#type != EosKind::Isothermal {
        return Err(ConfigError {
            key: "eos.type".into(),
            value: String::new(),
            message: "the dustsettle column needs eos.type = \"isothermal\" (c_s = H Ω)".into(),
        });
    }
    let (_, h, _) = column(cfg);
    let s = &cfg.setup;
    let phase = |shift: f64, rho0: f64| {
        let (pts, m, half) = stretched_lattice(s.nx, h, rho0, shift);
        let mut p = Particles::default();
        for x in pts {
            let rho = rho0 * (-0.5 * x[1] * x[1] / (h * h)).exp();
            p.push(NewParticle { x, v: [0.0; 3], m, h: cfg.sph.hfact * (m / rho).cbrt(), u: 0.0, fixed: false });
        }
        (p, half)
    };
    let (gas, half) = phase(0.0, s.rho0);
    let n_species = cfg.dust.species.len().max(1) as f64;
    let dust = cfg.dust.species.iter().map(|_| phase(0.5, s.dust_to_gas * s.rho0 / n_species).0).collect();
    let mut domain = Domain::periodic([-half[0], -half[1], -half[2]], [half[0], half[1], half[2]]);
    domain.periodic[1] = false;
    Ok(InitialConditions::new(gas, dust, domain))
}

/// Height after time `t` of a single grain released at rest at `y0` in the initial gas column
/// (RK4 with 100 steps per stopping time or per 1/Ω, whichever is shorter).
pub fn single_grain_height(cfg: &Config, grain: &Grain, prm: &DragParams, y0: f64, t: f64) -> f64 {
    let (omega, h, cs) = column(cfg);
    let (m, r0) = (cfg.gravity.external_mass, cfg.gravity.external_column_radius);
    let rho0 = cfg.setup.rho0;
    let d = cfg.setup.dust_to_gas / cfg.dust.species.len().max(1) as f64;
    let rhs = |y: f64, v: f64| {
        let rho_g = rho0 * (-0.5 * y * y / (h * h)).exp();
        let (t_s, _) = stopping_time(prm, grain, rho_g, d * rho_g, cs, v.abs());
        // the two-fluid t_s of a pair is the single grain's T_s (1 + D)^-1 in a uniform mixture
        let single = t_s * (1.0 + d);
        let g = -m * y / (r0 * r0 + y * y).powf(1.5);
        (v, g - v / single)
    };
    let (t_s0, _) = stopping_time(prm, grain, rho0, d * rho0, cs, 0.0);
    let dt = (t_s0 * (1.0 + d)).min(1.0 / omega) / 100.0;
    crate::special::rk4(rhs, y0, 0.0, t, (t / dt).ceil() as usize).0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stretched_lattice_is_gaussian() {
        let mut cfg = Config::default();
        defaults(&mut cfg);
        let ic = build(&cfg).unwrap();
        let (_, h, _) = column(&cfg);
        let p = &ic.particles;
        // the mass fraction within |y| < H against erf(1/√2)/erf(3/√2) = 0.6845, to the
        // resolution of the ~30 lattice layers
        let inside = p.x.iter().filter(|x| x[1].abs() < h).count() as f64 / p.len() as f64;
        assert!((inside - 0.6845).abs() < 0.03, "fraction within H = {inside}");
        // rms of a Gaussian truncated at 3H: 0.9866 H (the layers' discreteness lowers it)
        let y2: f64 = p.x.iter().map(|x| x[1] * x[1]).sum::<f64>() / p.len() as f64;
        assert!((y2.sqrt() / h - 0.9866).abs() < 0.04, "rms y = {} H", y2.sqrt() / h);
        assert!(p.x.iter().all(|x| x[1].abs() < 3.0 * h));
        // Phantom's St at the midplane for 1 cm grains of 3 g/cm^3
        let prm = cfg.drag_params();
        let grain = cfg.grains()[0];
        let (omega, _, cs) = column(&cfg);
        let (t_s, _) = stopping_time(&prm, &grain, cfg.setup.rho0, 0.0, cs, 0.0);
        assert!((t_s * omega / 0.084 - 1.0).abs() < 0.02, "St = {}", t_s * omega);
    }

    #[test]
    fn small_grains_settle_at_the_terminal_velocity() {
        let mut cfg = Config::default();
        defaults(&mut cfg);
        let prm = cfg.drag_params();
        let grain = Grain { size: cfg.grains()[0].size * 0.01, density: cfg.grains()[0].density };
        let (omega, h, cs) = column(&cfg);
        // near the midplane: ÿ + ẏ/T + Ω² y = 0 from rest, T = T_s(y0) (St ≈ 8.4e-4): the
        // slow root λ ≈ -St Ω carries the terminal-velocity settling z ∝ exp(-St Ω t)
        let y0 = 0.1 * h;
        let rho = cfg.setup.rho0 * (-0.5f64 * 0.01).exp();
        let d = cfg.setup.dust_to_gas;
        let (t_s, _) = stopping_time(&prm, &grain, rho, d * rho, cs, 0.0);
        let tt = t_s * (1.0 + d);
        let w2 = omega * omega * (1.0 + (y0 / cfg.gravity.external_column_radius).powi(2)).powf(-1.5);
        let disc = (1.0 / (tt * tt) - 4.0 * w2).sqrt();
        let (l1, l2) = (0.5 * (-1.0 / tt - disc), 0.5 * (-1.0 / tt + disc));
        let t = 0.2 / omega;
        let y = single_grain_height(&cfg, &grain, &prm, y0, t);
        let expected = y0 * (l1 * (l2 * t).exp() - l2 * (l1 * t).exp()) / (l1 - l2);
        assert!((y / expected - 1.0).abs() < 1e-5, "{y} vs {expected}");
        assert!((y / y0 - (-tt * omega * omega * t).exp()).abs() < 1e-4);
    }
}
