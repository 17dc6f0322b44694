//! Self-gravitating spheres: the cold uniform collapse and the Evrard collapse.
//!
//! **Cold collapse** (PHYSICS.md §8.9): a pressureless uniform sphere of mass M and radius R
//! from rest. Every shell falls as `r = r_i cos²ξ`, `t = sqrt(r_i³/(2 G M_i)) (ξ + sin ξ cos ξ)`;
//! the sphere stays uniform (`M_i ∝ r_i³`), so every Lagrangian radius shrinks by the same factor
//! and all arrive together at `t_ff = π/2 sqrt(R³/(2GM))` (1.1107 for G = M = R = 1). Gas with a
//! negligible sound speed and no artificial viscosity, so only gravity acts.
//!
//! **Evrard (1988)** (§8.8): `ρ = M/(2π R² r)` inside R, `u = 0.05 GM/R`, γ = 5/3, at rest; the
//! 1/r profile comes from stretching a uniform lattice sphere radially, `r = R (r_u/R)^{3/2}`
//! (which maps the uniform `M(<r_u) ∝ r_u³` to `M(<r) ∝ r²`). `E_pot(0) = -2/3 GM²/R`.

use super::lattice::fill_box;
use super::InitialConditions;
use crate::config::{Config, ConfigError, EosKind, Lattice};
use crate::domain::Domain;
use crate::particles::{NewParticle, Particles};
use crate::vec3::{norm, Vec3};

/// Lattice points inside the unit sphere with about `nx` across its diameter, and the volume
/// per point.
fn unit_sphere(nx: usize, lattice: Lattice) -> (Vec<Vec3>, f64) {
    let (pts, vol) = fill_box([-1.0; 3], [1.0; 3], nx, lattice);
    (pts.into_iter().filter(|x| norm(*x) < 1.0).collect(), vol)
}

/// Settings shared by both collapses: open box, self-gravity with adaptive softening.
fn gravity_defaults(cfg: &mut Config) {
    cfg.setup.nx = 24;
    cfg.setup.lattice = Lattice::ClosePacked;
    cfg.gravity.self_gravity = true;
    cfg.setup.rho0 = 1.0;
}

/// Defaults of the cold collapse.
pub fn cold_collapse_defaults(cfg: &mut Config) {
    gravity_defaults(cfg);
    cfg.run.name = "cold_collapse".into();
    cfg.run.t_end = 1.0;
    cfg.run.dt_output = 0.1;
    cfg.eos.r#type = EosKind::Isothermal;
    cfg.eos.cs0 = 1e-4;
    cfg.viscosity.alpha = 0.0;
    cfg.viscosity.beta = 0.0;
    cfg.timestep.C_force = 0.1;
}

/// Defaults of the Evrard collapse.
pub fn evrard_defaults(cfg: &mut Config) {
    gravity_defaults(cfg);
    cfg.run.name = "evrard".into();
    cfg.run.t_end = 3.0;
    cfg.run.dt_output = 0.1;
    cfg.eos.r#type = EosKind::Adiabatic;
    cfg.eos.gamma = 5.0 / 3.0;
}

/// Free-fall time of a uniform sphere of mass `m` and radius `r` (G = 1).
pub fn free_fall_time(m: f64, r: f64) -> f64 {
    0.5 * std::f64::consts::PI * (r * r * r / (2.0 * m)).sqrt()
}

/// Radius, in units of its initial radius, of every shell of a cold uniform sphere at time `t`
/// (`cos²ξ` with `t/t_ff = (2/π)(ξ + sin ξ cos ξ)`, solved by bisection).
pub fn cold_collapse_radius_factor(t_over_tff: f64) -> f64 {
    if t_over_tff >= 1.0 {
        return 0.0;
    }
    let target = 0.5 * std::f64::consts::PI * t_over_tff;
    let (mut lo, mut hi) = (0.0, 0.5 * std::f64::consts::PI);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid + mid.sin() * mid.cos() < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let xi = 0.5 * (lo + hi);
    xi.cos() * xi.cos()
}

/// The radii about `centre` that enclose the mass fractions `fractions` of the points `x` with
/// masses `m` (linear interpolation between particles).
pub fn lagrangian_radii(x: &[Vec3], m: &[f64], centre: Vec3, fractions: &[f64]) -> Vec<f64> {
    let mut rm: Vec<(f64, f64)> =
        x.iter().zip(m).map(|(x, &m)| (norm([x[0] - centre[0], x[1] - centre[1], x[2] - centre[2]]), m)).collect();
    rm.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = m.iter().sum();
    fractions
        .iter()
        .map(|&f| {
            let target = f * total;
            let mut acc = 0.0;
            for (k, &(r, mi)) in rm.iter().enumerate() {
                // the particle's mass counted half before and half after its radius
                let mid = acc + 0.5 * mi;
                if mid >= target {
                    if k == 0 {
                        return r;
                    }
                    let (r0, m0) = rm[k - 1];
                    let mid0 = acc - 0.5 * m0;
                    return r0 + (r - r0) * (target - mid0) / (mid - mid0);
                }
                acc += mi;
            }
            rm.last().map_or(0.0, |p| p.0)
        })
        .collect()
}

/// A lattice sphere of total mass 1 and radius 1 (the G = M = R = 1 units of both problems),
/// positions mapped by `stretch`, internal energy `u`.
fn sphere(cfg: &Config, stretch: impl Fn(Vec3) -> Vec3, u: f64) -> InitialConditions {
    let (pts, vol) = unit_sphere(cfg.setup.nx, cfg.setup.lattice);
    let m = 1.0 / pts.len() as f64;
    let mut particles = Particles::default();
    for x in pts {
        let xs = stretch(x);
        // initial h from the local density of the stretched lattice (refined by the h-rho solve)
        let r = norm(x).max(1e-3);
        let dilation = norm(xs) / r;
        particles.push(NewParticle {
            x: xs,
            v: [0.0; 3],
            m,
            h: cfg.sph.hfact * vol.cbrt() * dilation,
            u,
            fixed: false,
        });
    }
    InitialConditions::new(particles, Vec::new(), Domain::open([-1.0; 3], [1.0; 3]))
}

/// Build the cold collapse: unit mass, unit radius, at rest.
pub fn build_cold_collapse(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    Ok(sphere(cfg, |x| x, 0.0))
}

/// Build the Evrard sphere.
pub fn build_evrard(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    if cfg.eos.r#type != EosKind::Adiabatic {
        return Err(ConfigError {
            key: "eos.type".into(),
            value: String::new(),
            message: "the evrard setup needs eos.type = \"adiabatic\" (u = 0.05 GM/R)".into(),
        });
    }
    Ok(sphere(
        cfg,
        |x| {
            let r = norm(x);
            let f = r.sqrt(); // r_new = r^{3/2}
            [x[0] * f, x[1] * f, x[2] * f]
        },
        0.05,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_fall_of_the_unit_sphere() {
        assert!((free_fall_time(1.0, 1.0) - 1.1107207345).abs() < 1e-9);
        assert_eq!(cold_collapse_radius_factor(0.0), 1.0);
        // ξ = π/4: t/t_ff = (2/π)(π/4 + 1/2), r = 1/2
        let t = (2.0 / std::f64::consts::PI) * (std::f64::consts::FRAC_PI_4 + 0.5);
        assert!((cold_collapse_radius_factor(t) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn evrard_profile_is_one_over_r() {
        let mut cfg = Config::default();
        evrard_defaults(&mut cfg);
        cfg.setup.nx = 20;
        let ic = build_evrard(&cfg).unwrap();
        let p = &ic.particles;
        // M(<r) = r² for ρ = 1/(2π r)
        let radii = lagrangian_radii(&p.x, &p.m, [0.0; 3], &[0.25, 0.5, 0.75]);
        for (r, f) in radii.iter().zip([0.25f64, 0.5, 0.75]) {
            assert!((r - f.sqrt()).abs() < 0.02, "r({f}) = {r}, expected {}", f.sqrt());
        }
    }
}
