//! The dusty protoplanetary disc of the science case (PHYSICS.md §8.5, §9).
//!
//! A star of mass `M` (`setup.M_star`) as a sink with accretion radius `setup.accretion_radius`
//! (default `setup.R_in`, as Phantom does) or a fixed potential (`setup.star = "potential"`);
//! a gas disc of mass `setup.disc_mass` between `R_in` and `R_out` with `Σ ∝ R^-p`
//! (`setup.p_index`), locally isothermal `c_s = eos.cs0 (R/eos.r0)^-q` (so `H/R = c_s/v_K` at
//! `eos.r0`: 0.1 at 100 au by default), vertically Gaussian with `H = c_s/Ω_K`,
//! `ρ = Σ/(√(2π) H) exp(-z²/2H²)`, rotating with
//! `v_φ² = G M R²/r³ + c_s² [-(p + 3/2 + q) + (3/2 - q) z²/H²] (+ G M_disc(<R)/R with
//! self-gravity)`, the pressure gradient of this structure at height z (and the enclosed disc
//! mass in the monopole approximation).
//!
//! Dust: every species has `setup.n_dust` particles carrying `setup.dust_to_gas` of the gas mass
//! (shared between species), on the gas's distribution (as the original code overlaid the dust),
//! Keplerian, or in the Nakagawa, Sekiya & Hayashi (1986) drift equilibrium with back-reaction
//! (`setup.dust_velocity = "nsh"`; PHYSICS.md §8.5, the gas then drifts too), with the Stokes
//! number `St = T_s Ω_K` of each particle's own stopping time in the local gas.
//!
//! Low-noise placement: particle i of N takes the mass coordinate `(i + ½)/N` in radius, the
//! golden-angle sequence in azimuth and the van der Corput sequence (base 2 for gas, 3 for dust)
//! through the Gaussian quantile in height, so that every annulus holds the exact mass and
//! vertical profile without Poisson noise.

use super::InitialConditions;
use crate::config::{Config, ConfigError, DiscStart, DustVelocity, EosKind, SinkConfig, SofteningChoice, StarKind};
use crate::config::{DragIntegration, SpeciesConfig};
use crate::domain::Domain;
use crate::drag::{stopping_time, DragLaw};
use crate::hydro::Viscosity;
use crate::particles::{NewParticle, Particles};
pub use crate::special::normal_quantile;
use crate::units::Dim;
use std::f64::consts::PI;

/// Defaults: the original study's disc (PHYSICS.md §9.1) at 2 × 12,500 particles, 1 cm grains.
pub fn defaults(cfg: &mut Config) {
    let units = cfg.unit_system().expect("default units");
    let au = units.constants.au / units.udist;
    cfg.run.name = "disc".into();
    cfg.run.t_end = 1e4 * units.constants.year / units.utime;
    cfg.run.dt_output = 500.0 * units.constants.year / units.utime;
    let s = &mut cfg.setup;
    s.n_gas = 12_500;
    s.n_dust = 12_500;
    s.R_in = 10.0 * au;
    s.R_out = 100.0 * au;
    s.disc_mass = 0.01;
    s.p_index = 1.0;
    s.M_star = 1.0;
    s.dust_to_gas = 0.01;
    s.relax_iterations = 50;
    cfg.eos.r#type = EosKind::LocallyIsothermal;
    cfg.eos.r0 = 100.0 * au;
    cfg.eos.q = 0.375;
    cfg.eos.cs0 = 0.1 * (1.0 / cfg.eos.r0).sqrt(); // H/R = 0.1 at 100 au for M = 1
    cfg.viscosity.form = Viscosity::MonaghanGingold;
    cfg.viscosity.alpha = 0.1;
    cfg.viscosity.beta = 0.0;
    cfg.gravity.self_gravity = true;
    cfg.gravity.softening = SofteningChoice::Length(au);
    cfg.dust.drag = DragLaw::EpsteinStokes;
    cfg.dust.integration = DragIntegration::Implicit;
    // unbiased by the disc's radial density gradient (`drag::GasDensity`; tests/disc.rs)
    cfg.dust.gas_density = crate::drag::GasDensity::DustSite;
    cfg.dust.species = vec![SpeciesConfig {
        grain_size: 1.0 / units.cgs_per_code(Dim::LENGTH),
        grain_density: Some(2.4 / units.cgs_per_code(Dim::DENSITY)),
    }];
    cfg.timestep.individual = true;
}

/// The van der Corput radical inverse of `i` in `base`, in (0, 1).
fn van_der_corput(mut i: u64, base: u64) -> f64 {
    let (mut x, mut f) = (0.0, 1.0 / base as f64);
    i += 1; // skip 0
    while i > 0 {
        x += f * (i % base) as f64;
        i /= base;
        f /= base as f64;
    }
    x
}

/// The disc's structure: surface density, sound speed, scale height, enclosed mass.
#[derive(Clone, Copy, Debug)]
pub struct DiscModel {
    /// Star mass.
    pub m_star: f64,
    /// Gas disc mass.
    pub m_disc: f64,
    /// Inner and outer radii.
    pub r_in: f64,
    /// Outer radius.
    pub r_out: f64,
    /// Σ ∝ R^-p.
    pub p: f64,
    /// c_s = cs0 (R/r0)^-q.
    pub q: f64,
    /// Sound speed at r0.
    pub cs0: f64,
    /// Reference radius of the sound speed.
    pub r0: f64,
}

impl DiscModel {
    /// The model of a configuration.
    pub fn from_config(cfg: &Config) -> Self {
        let s = &cfg.setup;
        DiscModel {
            m_star: s.M_star,
            m_disc: s.disc_mass,
            r_in: s.R_in,
            r_out: s.R_out,
            p: s.p_index,
            q: cfg.eos.q,
            cs0: cfg.eos.cs0,
            r0: cfg.eos.r0,
        }
    }

    /// `∫ R^{1-p} dR` from R_in to R (the enclosed-mass shape).
    fn mass_shape(&self, r: f64) -> f64 {
        let k = 2.0 - self.p;
        if k.abs() < 1e-12 {
            (r / self.r_in).ln()
        } else {
            (r.powf(k) - self.r_in.powf(k)) / k
        }
    }

    /// Gas mass inside cylindrical radius R.
    pub fn enclosed_mass(&self, r: f64) -> f64 {
        let r = r.clamp(self.r_in, self.r_out);
        self.m_disc * self.mass_shape(r) / self.mass_shape(self.r_out)
    }

    /// The radius enclosing the mass fraction f.
    pub fn radius_of_fraction(&self, f: f64) -> f64 {
        let k = 2.0 - self.p;
        let target = f * self.mass_shape(self.r_out);
        if k.abs() < 1e-12 {
            self.r_in * target.exp()
        } else {
            (self.r_in.powf(k) + k * target).powf(1.0 / k)
        }
    }

    /// Gas surface density Σ(R).
    pub fn sigma(&self, r: f64) -> f64 {
        self.m_disc / (2.0 * PI * self.mass_shape(self.r_out)) * r.powf(-self.p)
    }

    /// Isothermal sound speed c_s(R).
    pub fn sound_speed(&self, r: f64) -> f64 {
        self.cs0 * (r / self.r0).powf(-self.q)
    }

    /// Keplerian angular frequency Ω_K(R) (G = 1).
    pub fn omega(&self, r: f64) -> f64 {
        (self.m_star / (r * r * r)).sqrt()
    }

    /// Scale height H = c_s/Ω_K.
    pub fn scale_height(&self, r: f64) -> f64 {
        self.sound_speed(r) / self.omega(r)
    }

    /// Gas density ρ(R, z).
    pub fn density(&self, r: f64, z: f64) -> f64 {
        let h = self.scale_height(r);
        self.sigma(r) / ((2.0 * PI).sqrt() * h) * (-0.5 * z * z / (h * h)).exp()
    }

    /// Midplane `η = -(1/(ρ Ω² R)) ∂P/∂R = (H/R)² (p + 3/2 + q)` (PHYSICS.md §8.5).
    pub fn eta(&self, r: f64) -> f64 {
        let hr = self.scale_height(r) / r;
        hr * hr * (self.p + 1.5 + self.q)
    }

    /// `η` at height z, `-(R/ρ) ∂P/∂R / v_c²` with the local circular speed `v_c` of
    /// [`DiscModel::circular_speed`]: the relative headwind `1 - v_φ,g²/v_c²` of the gas there
    /// (the midplane value is [`DiscModel::eta`] for a thin disc).
    pub fn eta_at(&self, r: f64, z: f64, self_gravity: bool) -> f64 {
        let (cs, h) = (self.sound_speed(r), self.scale_height(r));
        cs * cs * ((self.p + 1.5 + self.q) - (1.5 - self.q) * z * z / (h * h)) / self.kepler_v2(r, z, self_gravity)
    }

    /// The circular speed at (R, z) without pressure: `√(R g_R)` of the star (and the enclosed
    /// disc with self-gravity).
    pub fn circular_speed(&self, r: f64, z: f64, self_gravity: bool) -> f64 {
        self.kepler_v2(r, z, self_gravity).sqrt()
    }

    /// Local dust-to-gas ratio at height z of dust with the mass ratio `d` and the scale height
    /// `ratio H` (Gaussian layers of both).
    pub fn dust_to_gas_at(&self, r: f64, z: f64, d: f64, ratio: f64) -> f64 {
        let h = self.scale_height(r);
        d / ratio * (-0.5 * z * z / (h * h) * (1.0 / (ratio * ratio) - 1.0)).exp()
    }

    /// Gas rotation speed at (R, z) in hydrostatic balance (star + pressure + enclosed disc).
    pub fn gas_v_phi(&self, r: f64, z: f64, self_gravity: bool) -> f64 {
        let v2 = self.kepler_v2(r, z, self_gravity);
        let (cs, h) = (self.sound_speed(r), self.scale_height(r));
        (v2 + cs * cs * (-(self.p + 1.5 + self.q) + (1.5 - self.q) * z * z / (h * h))).max(0.0).sqrt()
    }

    /// `R × radial gravity` at (R, z): the star's and (monopole) the enclosed disc's.
    fn kepler_v2(&self, r: f64, z: f64, self_gravity: bool) -> f64 {
        let d2 = r * r + z * z;
        let star = self.m_star * r * r / (d2 * d2.sqrt());
        star + if self_gravity { self.enclosed_mass(r) / r } else { 0.0 }
    }
}

/// The disc's rotating equilibrium, for the relaxation of the initial gas distribution.
#[derive(Clone, Copy, Debug)]
pub struct Equilibrium {
    /// The disc model.
    pub model: DiscModel,
    /// Whether the rotation includes the disc's own gravity.
    pub self_gravity: bool,
    /// Relaxation iterations (`setup.relax_iterations`).
    pub iterations: usize,
    /// The spheroid start: spin the gas down first, then add the dust (`setup.relax = "spheroid"`).
    pub spin_down: Option<SpinDown>,
}

/// The spheroid start's plan: how long the gas spins down, and the dust to add on it then.
#[derive(Clone, Copy, Debug)]
pub struct SpinDown {
    /// Duration of the gas-only spin-down \[time\].
    pub duration: f64,
    /// Dust particles of each species.
    pub n_dust: usize,
    /// Dust species.
    pub n_species: usize,
    /// Dust-to-gas mass ratio (all species).
    pub dust_to_gas: f64,
    /// Smoothing-length factor.
    pub hfact: f64,
}

impl SpinDown {
    /// The dust of every species on the spun-down gas `gas` (live particles): each species
    /// takes `n_dust` gas particles evenly spread in id order, at the gas particle's position
    /// shifted by 0.3 h (so that no pair coincides), Keplerian about the star (circular speed
    /// `v_c` from `circular` at its position), with `dust_to_gas/n_species` of the gas mass.
    pub fn dust_on_gas(&self, gas: &Particles, circular: impl Fn([f64; 3]) -> f64) -> Vec<Particles> {
        let order = gas.order_by_id();
        let live: Vec<usize> = order.into_iter().filter(|&i| !gas.fixed[i]).collect();
        let m_gas: f64 = live.iter().map(|&i| gas.m[i]).sum();
        let golden = PI * (3.0 - 5f64.sqrt());
        (0..self.n_species)
            .map(|k| {
                let mut p = Particles::default();
                if live.is_empty() || self.n_dust == 0 {
                    return p;
                }
                let m = self.dust_to_gas * m_gas / self.n_species as f64 / self.n_dust as f64;
                for n in 0..self.n_dust {
                    let i = live[(n * live.len() / self.n_dust + k) % live.len()];
                    let (theta, phi) = ((1.0 - 2.0 * van_der_corput(n as u64, 3)).acos(), n as f64 * golden);
                    let d = 0.3 * gas.h[i];
                    let x = [
                        gas.x[i][0] + d * theta.sin() * phi.cos(),
                        gas.x[i][1] + d * theta.sin() * phi.sin(),
                        gas.x[i][2] + d * theta.cos(),
                    ];
                    let v = cylindrical_velocity(x, 0.0, circular(x));
                    let h = self.hfact
                        * (m * gas.h[i].powi(3)
                            / (self.hfact.powi(3) * gas.m[i] * self.dust_to_gas / self.n_species as f64))
                            .cbrt();
                    p.push(NewParticle { x, v, m, h, u: 0.0, fixed: false });
                }
                p
            })
            .collect()
    }
}

/// The spheroid start's gas: the disc's radial mass profile (mass coordinate in R), golden angle
/// in φ, z uniform within the prolate spheroid `(R/a)² + (z/c)² ≤ 1` (a = R_out, c = ratio a),
/// each particle rotating with the circular speed at its cylindrical radius in the midplane
/// (star and, with self-gravity, enclosed disc mass), so that it settles at that radius.
fn spheroid_gas(model: &DiscModel, n: usize, ratio: f64, self_gravity: bool, hfact: f64) -> Particles {
    let golden = PI * (3.0 - 5f64.sqrt());
    let (a, c) = (model.r_out * 1.000001, ratio * model.r_out);
    let m = model.m_disc / n as f64;
    let mut gas = Particles::default();
    for i in 0..n {
        let r = model.radius_of_fraction((i as f64 + 0.5) / n as f64);
        let phi = (i as f64 * golden) % (2.0 * PI);
        let z_max = c * (1.0 - (r / a).powi(2)).max(0.0).sqrt();
        let z = z_max * (2.0 * van_der_corput(i as u64, 2) - 1.0);
        let x = [r * phi.cos(), r * phi.sin(), z];
        let v = cylindrical_velocity(x, 0.0, model.kepler_v2(r, 0.0, self_gravity).sqrt());
        // density of a uniform column of height 2 z_max over the ring's surface density
        let rho = model.sigma(r) / (2.0 * z_max.max(1e-3 * r));
        gas.push(NewParticle { x, v, m, h: hfact * (m / rho).cbrt(), u: 0.0, fixed: false });
    }
    gas
}

impl Equilibrium {
    /// The equilibrium gas velocity at x (pure rotation).
    pub fn velocity(&self, x: [f64; 3]) -> [f64; 3] {
        let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
        cylindrical_velocity(x, 0.0, self.model.gas_v_phi(r, x[2], self.self_gravity))
    }

    /// The circular speed at x without pressure (star and, with self-gravity, enclosed disc).
    pub fn circular_speed(&self, x: [f64; 3]) -> f64 {
        let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
        self.model.circular_speed(r, x[2], self.self_gravity)
    }

    /// The gas scale height at cylindrical radius r.
    pub fn scale_height(&self, r: f64) -> f64 {
        self.model.scale_height(r)
    }

    /// The gas isothermal sound speed at x.
    pub fn sound_speed(&self, x: [f64; 3]) -> f64 {
        self.model.sound_speed((x[0] * x[0] + x[1] * x[1]).sqrt())
    }
}

/// Drift velocities `(v_R,d, v_φ,d - v_K, v_R,g, v_φ,g - v_K)` of the steady NSH solution
/// with back-reaction and no viscous inflow (PHYSICS.md §8.5) for Stokes number `st`,
/// dust-to-gas ratio `d`, pressure parameter `eta` and Keplerian speed `v_k`.
pub fn nsh_velocities(st: f64, d: f64, eta: f64, v_k: f64) -> [f64; 4] {
    let den = st * st + (1.0 + d) * (1.0 + d);
    [
        -st * eta * v_k / den,
        -(1.0 + d) * eta * v_k / (2.0 * den),
        d * st * eta * v_k / den,
        -(1.0 + d + st * st) * eta * v_k / (2.0 * den),
    ]
}

/// Positions of `n` particles distributed like the gas (low-noise sequences; `base` of the
/// vertical sequence, `phase` of the azimuthal one).
fn place(model: &DiscModel, n: usize, base: u64, phase: f64, height_ratio: f64) -> Vec<[f64; 3]> {
    let golden = PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let r = model.radius_of_fraction((i as f64 + 0.5) / n as f64);
            let phi = (i as f64 * golden + phase) % (2.0 * PI);
            let z = height_ratio * model.scale_height(r) * normal_quantile(van_der_corput(i as u64, base));
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}

/// Velocity with radial and azimuthal components at position x.
fn cylindrical_velocity(x: [f64; 3], v_r: f64, v_phi: f64) -> [f64; 3] {
    let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
    let (c, s) = (x[0] / r, x[1] / r);
    [v_r * c - v_phi * s, v_r * s + v_phi * c, 0.0]
}

/// Build the disc.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    let s = &cfg.setup;
    let err = |key: &str, value: String, message: String| ConfigError { key: key.into(), value, message };
    if s.R_out <= s.R_in {
        return Err(err("setup.R_out", s.R_out.to_string(), format!("must exceed setup.R_in = {}", s.R_in)));
    }
    if s.n_gas < 100 {
        return Err(err("setup.n_gas", s.n_gas.to_string(), "the disc needs at least 100 gas particles".into()));
    }
    if cfg.eos.r#type != EosKind::LocallyIsothermal {
        return Err(err("eos.type", String::new(), "the disc needs eos.type = \"locally_isothermal\"".into()));
    }
    let model = DiscModel::from_config(cfg);
    let sg = cfg.gravity.self_gravity;
    let grains = cfg.grains();
    let prm = cfg.drag_params();
    let d_ratio = s.dust_to_gas;
    let m_gas = s.disc_mass / s.n_gas as f64;
    let nsh = s.dust_velocity == DustVelocity::Nsh && !grains.is_empty() && s.n_dust > 0 && d_ratio > 0.0;
    // the NSH solution of the first species sets the gas drift (one species: exact)
    let st_of = |x: [f64; 3], k: usize| {
        let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
        let (t_s, _) = stopping_time(&prm, &grains[k], model.density(r, x[2]), 0.0, model.sound_speed(r), 0.0);
        t_s * model.omega(r)
    };
    let spheroid = s.relax == DiscStart::Spheroid;
    let mut gas = Particles::default();
    if spheroid {
        gas = spheroid_gas(&model, s.n_gas, s.spheroid_axis_ratio, sg, cfg.sph.hfact);
    }
    for x in place(&model, if spheroid { 0 } else { s.n_gas }, 2, 0.0, 1.0) {
        let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
        let v_phi = model.gas_v_phi(r, x[2], sg);
        let v = if nsh {
            let v_k = model.circular_speed(r, x[2], sg);
            let d = model.dust_to_gas_at(r, x[2], d_ratio, s.dust_height_ratio);
            let w = nsh_velocities(st_of(x, 0), d, model.eta_at(r, x[2], sg), v_k);
            cylindrical_velocity(x, w[2], v_k + w[3])
        } else {
            cylindrical_velocity(x, 0.0, v_phi)
        };
        let h = cfg.sph.hfact * (m_gas / model.density(r, x[2])).cbrt();
        gas.push(NewParticle { x, v, m: m_gas, h, u: 0.0, fixed: false });
    }
    let n_species = grains.len().max(1) as f64;
    let dust = (0..grains.len())
        .map(|k| {
            let mut p = Particles::default();
            if s.n_dust == 0 || spheroid {
                return p;
            }
            let m = d_ratio * s.disc_mass / n_species / s.n_dust as f64;
            let phase = 0.5 + k as f64 * 0.37;
            let ratio = s.dust_height_ratio;
            for x in place(&model, s.n_dust, 3, phase, ratio) {
                let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
                let v_k = model.circular_speed(r, x[2], sg);
                let v = if nsh {
                    let d = model.dust_to_gas_at(r, x[2], d_ratio, ratio);
                    let w = nsh_velocities(st_of(x, k), d, model.eta_at(r, x[2], sg), v_k);
                    cylindrical_velocity(x, w[0], v_k + w[1])
                } else {
                    cylindrical_velocity(x, 0.0, v_k)
                };
                let rho_d = d_ratio / n_species / ratio * model.density(r, x[2] / ratio);
                let h = cfg.sph.hfact * (m / rho_d).cbrt();
                p.push(NewParticle { x, v, m, h, u: 0.0, fixed: false });
            }
            p
        })
        .collect();
    let r_acc = s.accretion_radius.unwrap_or(s.R_in);
    let (sinks, external) = match s.star {
        StarKind::Sink => (
            vec![SinkConfig {
                mass: s.M_star,
                position: [0.0; 3],
                velocity: [0.0; 3],
                accretion_radius: r_acc,
                softening: 0.0,
                spin: [0.0; 3],
            }],
            None,
        ),
        StarKind::Potential => (Vec::new(), Some((s.M_star, r_acc))),
    };
    let l = 2.0 * s.R_out;
    let spin_down = spheroid.then(|| SpinDown {
        duration: s.spheroid_time.unwrap_or(2.0 * 2.0 * PI * (s.R_out.powi(3) / s.M_star).sqrt()),
        n_dust: s.n_dust,
        n_species: grains.len(),
        dust_to_gas: d_ratio,
        hfact: cfg.sph.hfact,
    });
    let iterations = if spheroid { 0 } else { s.relax_iterations };
    let equilibrium = (iterations > 0 || spin_down.is_some()).then_some(Equilibrium {
        model,
        self_gravity: sg,
        iterations,
        spin_down,
    });
    Ok(InitialConditions {
        sinks,
        external,
        equilibrium,
        ..InitialConditions::new(gas, dust, Domain::open([-l; 3], [l; 3]))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn van_der_corput_sequence() {
        assert_eq!(van_der_corput(0, 2), 0.5);
        assert_eq!(van_der_corput(1, 2), 0.25);
        assert_eq!(van_der_corput(2, 2), 0.75);
    }

    #[test]
    fn placement_holds_the_surface_density_and_scale_height() {
        let mut cfg = Config::default();
        defaults(&mut cfg);
        cfg.setup.n_gas = 20_000;
        cfg.setup.n_dust = 0;
        let ic = build(&cfg).unwrap();
        let model = DiscModel::from_config(&cfg);
        let p = &ic.particles;
        // mass and rms height in annuli against Σ and H
        let edges = [15.0, 25.0, 40.0, 60.0, 90.0];
        for w in edges.windows(2) {
            let (a, b) = (w[0], w[1]);
            let inside: Vec<usize> = (0..p.len())
                .filter(|&i| {
                    let r = (p.x[i][0].powi(2) + p.x[i][1].powi(2)).sqrt();
                    r >= a && r < b
                })
                .collect();
            let mass: f64 = inside.iter().map(|&i| p.m[i]).sum();
            let exact = model.enclosed_mass(b) - model.enclosed_mass(a);
            assert!((mass / exact - 1.0).abs() < 2e-3, "annulus [{a}, {b}): mass {mass} vs {exact}");
            let z2: f64 = inside.iter().map(|&i| p.x[i][2].powi(2)).sum::<f64>() / inside.len() as f64;
            let r_mid = 0.5 * (a + b);
            let h = model.scale_height(r_mid);
            assert!((z2.sqrt() / h - 1.0).abs() < 0.1, "annulus [{a}, {b}): rms z {} vs H {h}", z2.sqrt());
        }
        // H/R = 0.1 at 100 au, total mass, the star
        assert!((model.scale_height(100.0) / 100.0 - 0.1).abs() < 1e-12);
        assert!((p.m.iter().sum::<f64>() - 0.01).abs() < 1e-12);
        assert_eq!(ic.sinks.len(), 1);
        assert_eq!(ic.sinks[0].accretion_radius, 10.0);
    }

    #[test]
    fn nsh_limits() {
        // test-particle limit: maximal drift η v_K / 2 at St = 1
        let w = nsh_velocities(1.0, 0.0, 0.01, 1.0);
        assert!((w[0] + 0.005).abs() < 1e-15 && w[2] == 0.0);
        // tight coupling: dust moves with the gas at v_K (1 - η/2)
        let w = nsh_velocities(1e-8, 0.0, 0.01, 1.0);
        assert!((w[1] + 0.005).abs() < 1e-9 && w[0].abs() < 1e-9);
        // momentum: ρ_d v_R,d + ρ_g v_R,g = 0 with v_visc = 0
        let w = nsh_velocities(0.7, 0.3, 0.02, 1.0);
        assert!((0.3 * w[0] + w[2]).abs() < 1e-15);
    }
}
