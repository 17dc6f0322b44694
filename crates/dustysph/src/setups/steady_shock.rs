//! DUSTYSHOCK (b): the steady isothermal dusty shock with finite drag (Lehmann & Wardle 2018;
//! PHYSICS.md §8.3b), in the shock frame, with inflow and outflow boundaries.
//!
//! Upstream (x < 0) gas and dust stream in at `v0 > c` with `ρ_g0`, `ρ_d0 = D ρ_g0`. Mass fluxes
//! `F_g = ρ_g0 v0`, `F_d = D F_g` and the total momentum flux `Π = (F_g + F_d) v0 + c² F_g / v0`
//! are constant through the shock. The gas jumps at x = 0 (isothermal jump `v_g(0+) = c²/v0`); the
//! dust keeps `v0` and relaxes behind it by drag, with the gas velocity the subsonic root of the
//! momentum balance,
//!
//! ```text
//! v_g(v_d) = [(Π - F_d v_d) - sqrt((Π - F_d v_d)² - 4 F_g² c²)] / (2 F_g),
//! dv_d/dx  = -K(ρ_g, ρ_d) (v_d - v_g(v_d)) / F_d,      ρ_g = F_g / v_g,  ρ_d = F_d / v_d,
//! ```
//!
//! down to `v_g = v_d = v1 = c² / ((1 + D) v0)`. The ODE is integrated here by RK4 on a fine
//! grid (`K` constant, or `ρ_g ρ_d / (t_s (ρ_g + ρ_d))` for a constant stopping time).
//!
//! Particles: both phases on face-centred cubic layers normal to x, periodic in y and z, with the
//! layer positions set by the exact mass coordinate `∫ρ dx`; the gas re-chooses the number of
//! cells across the cross-section every cell so its spacing stays nearly isotropic as the density
//! grows, the dust keeps the upstream cross-section (its layers only close up, as those streaming
//! in do: the state the inflow reaches, with no lattice defect where it meets the initial dust).
//! Every particle starts with the exact velocity at its position. Live particles lie in
//! `[x_in, x_out) = [-0.2 L, L)` with `L = setup.x_downstream`; upstream, a reservoir of boundary
//! particles long enough for `run.t_end` streams in at `v0`; downstream, particles freeze their
//! velocity on crossing `x_out` and stream out ([`FlowBoundary`]).

use super::InitialConditions;
use crate::config::{Config, ConfigError, ConfigValue, DragIntegration, EosKind, SpeciesConfig};
use crate::domain::{Domain, FlowBoundary};
use crate::drag::DragLaw;
use crate::particles::{NewParticle, Particles};

/// Defaults: PHYSICS.md §8.3's check case, `c = 1`, `ρ_g0 = 1`, `D = 1`, `v0 = 2`, `K = 1`.
pub fn defaults(cfg: &mut Config) {
    cfg.run.name = "dustyshock_steady".into();
    cfg.run.t_end = 5.0;
    cfg.run.dt_output = 1.0;
    cfg.setup.nx = 10;
    cfg.setup.cross_section = 6;
    cfg.setup.rho0 = 1.0;
    cfg.setup.dust_to_gas = 1.0;
    cfg.setup.v0 = 2.0;
    cfg.setup.x_downstream = 5.0;
    cfg.eos.r#type = EosKind::Isothermal;
    cfg.eos.cs0 = 1.0;
    cfg.dust.drag = DragLaw::ConstantK;
    cfg.dust.K = 1.0;
    cfg.dust.integration = DragIntegration::Explicit;
    cfg.dust.species = vec![SpeciesConfig { grain_size: 0.1 / 1.496e13, grain_density: None }];
}

/// How the drag coefficient K depends on the local state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Coupling {
    /// K constant.
    ConstantK(f64),
    /// t_s constant: `K = ρ_g ρ_d / (t_s (ρ_g + ρ_d))`.
    ConstantTs(f64),
}

impl Coupling {
    fn k(self, rho_g: f64, rho_d: f64) -> f64 {
        match self {
            Coupling::ConstantK(k) => k,
            Coupling::ConstantTs(t_s) => rho_g * rho_d / (t_s * (rho_g + rho_d)),
        }
    }
}

/// The state at one point: `(v_g, v_d, ρ_g, ρ_d)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShockState {
    /// Gas velocity.
    pub v_g: f64,
    /// Dust velocity.
    pub v_d: f64,
    /// Gas density.
    pub rho_g: f64,
    /// Dust density.
    pub rho_d: f64,
}

/// The exact steady shock, tabulated behind the gas sub-shock.
#[derive(Clone, Debug)]
pub struct SteadyShock {
    c: f64,
    rho_g0: f64,
    dust_to_gas: f64,
    v0: f64,
    f_g: f64,
    f_d: f64,
    pi: f64,
    dx: f64,
    /// Dust velocity at x = i dx.
    v_d: Vec<f64>,
    /// `∫_0^x ρ_g` and `∫_0^x ρ_d` at x = i dx.
    column: [Vec<f64>; 2],
}

impl SteadyShock {
    /// Solve for the profile up to `x_max` behind the shock (`v0 > c` required).
    pub fn new(c: f64, rho_g0: f64, dust_to_gas: f64, v0: f64, coupling: Coupling, x_max: f64) -> Self {
        assert!(v0 > c && dust_to_gas > 0.0, "a gas sub-shock needs v0 > c and dust");
        let (f_g, f_d) = (rho_g0 * v0, dust_to_gas * rho_g0 * v0);
        let pi = (f_g + f_d) * v0 + c * c * f_g / v0;
        let mut s = SteadyShock {
            c,
            rho_g0,
            dust_to_gas,
            v0,
            f_g,
            f_d,
            pi,
            dx: 0.0,
            v_d: vec![v0],
            column: [vec![0.0], vec![0.0]],
        };
        // the relaxation length F_d / K just behind the sub-shock sets the grid
        let post = s.at_dust_velocity(v0);
        s.dx = f_d / coupling.k(post.rho_g, post.rho_d) * 1e-4;
        let rate = |s: &SteadyShock, v_d: f64| {
            let st = s.at_dust_velocity(v_d);
            -coupling.k(st.rho_g, st.rho_d) * (v_d - st.v_g) / s.f_d
        };
        let n = (x_max / s.dx).ceil() as usize + 1;
        for _ in 0..n {
            let v = *s.v_d.last().unwrap();
            let h = s.dx;
            let k1 = rate(&s, v);
            let k2 = rate(&s, v + 0.5 * h * k1);
            let k3 = rate(&s, v + 0.5 * h * k2);
            let k4 = rate(&s, v + h * k3);
            let v_new = v + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            let (a, b) = (s.at_dust_velocity(v), s.at_dust_velocity(v_new));
            let col_g = s.column[0].last().unwrap() + 0.5 * h * (a.rho_g + b.rho_g);
            let col_d = s.column[1].last().unwrap() + 0.5 * h * (a.rho_d + b.rho_d);
            s.v_d.push(v_new);
            s.column[0].push(col_g);
            s.column[1].push(col_d);
        }
        s
    }

    /// The shock of a config (`eos.cs0`, `setup.rho0`, `setup.dust_to_gas`, `setup.v0`, the
    /// drag law's K or t_s), tabulated to `x_max`.
    pub fn from_config(cfg: &Config, x_max: f64) -> Self {
        let coupling = match cfg.dust.drag {
            DragLaw::ConstantTs => Coupling::ConstantTs(cfg.dust.t_s),
            _ => Coupling::ConstantK(cfg.dust.K),
        };
        SteadyShock::new(cfg.eos.cs0, cfg.setup.rho0, cfg.setup.dust_to_gas, cfg.setup.v0, coupling, x_max)
    }

    /// Far-downstream velocity `c² / ((1 + D) v0)`.
    pub fn v1(&self) -> f64 {
        self.c * self.c / ((1.0 + self.dust_to_gas) * self.v0)
    }

    /// The relaxation-zone state where the dust moves at `v_d`.
    fn at_dust_velocity(&self, v_d: f64) -> ShockState {
        let b = self.pi - self.f_d * v_d;
        let disc = (b * b - 4.0 * self.f_g * self.f_g * self.c * self.c).max(0.0);
        let v_g = (b - disc.sqrt()) / (2.0 * self.f_g);
        ShockState { v_g, v_d, rho_g: self.f_g / v_g, rho_d: self.f_d / v_d }
    }

    /// The exact state at `x` (x < 0 upstream, the sub-shock at 0).
    pub fn state(&self, x: f64) -> ShockState {
        if x < 0.0 {
            let rho_d = self.dust_to_gas * self.rho_g0;
            return ShockState { v_g: self.v0, v_d: self.v0, rho_g: self.rho_g0, rho_d };
        }
        let f = x / self.dx;
        let i = (f.floor() as usize).min(self.v_d.len() - 2);
        let w = (f - i as f64).min(1.0);
        self.at_dust_velocity(self.v_d[i] + w * (self.v_d[i + 1] - self.v_d[i]))
    }

    /// Position behind the shock where the mass column `∫_0^x ρ dx` of a phase (0 gas, 1 dust)
    /// reaches `m` (linear interpolation in the table).
    fn position_of_column(&self, phase: usize, m: f64) -> f64 {
        let col = &self.column[phase];
        let i = col.partition_point(|&c| c <= m).clamp(1, col.len() - 1);
        let (a, b) = (col[i - 1], col[i]);
        self.dx * ((i - 1) as f64 + (m - a) / (b - a))
    }
}

/// Cells of side `a` in the face-centred cubic layer pattern: layer parity 0 holds
/// `(¼, ¼), (¾, ¾)`, parity 1 `(¾, ¼), (¼, ¾)` (in units of the cell side, in y and z).
fn fcc_layer(x: f64, n: usize, width: f64, parity: usize, mut put: impl FnMut([f64; 3])) {
    let a = width / n as f64;
    let offsets = if parity == 0 { [[0.25, 0.25], [0.75, 0.75]] } else { [[0.75, 0.25], [0.25, 0.75]] };
    for j in 0..n {
        for k in 0..n {
            for o in offsets {
                put([x, (j as f64 + o[0]) * a, (k as f64 + o[1]) * a]);
            }
        }
    }
}

/// Cells across the cross-section for an fcc lattice of particle mass `m` at density `rho`.
fn cells_across(width: f64, m: f64, rho: f64) -> usize {
    ((width / (4.0 * m / rho).cbrt()).round() as usize).max(1)
}

/// Gas (phase 0) or dust (phase 1) particles from `x_lo` to `x_hi`. The gas re-chooses its cells
/// across every cell (its pressure keeps it nearly isotropic); the pressureless dust keeps the
/// upstream cross-section and its layers only close up, as the stream it models does.
fn place_phase(shock: &SteadyShock, phase: usize, m: f64, width: f64, x_lo: f64, x_hi: f64) -> Vec<[f64; 3]> {
    let mut pts = Vec::new();
    let rho = |st: ShockState| if phase == 0 { st.rho_g } else { st.rho_d };
    // upstream: a uniform lattice whose last layer ends at x = 0
    let rho_up = rho(shock.state(-1.0));
    let n_up = cells_across(width, m, rho_up);
    let layer_up = 2.0 * m * (n_up * n_up) as f64 / (width * width) / rho_up;
    let mut j = 0;
    while -(j as f64 + 0.5) * layer_up > x_lo {
        fcc_layer(-(j as f64 + 0.5) * layer_up, n_up, width, (j + 1) % 2, |p| pts.push(p));
        j += 1;
    }
    // downstream: two layers (one cell) at a time, at the exact mass coordinate
    let mut column = 0.0;
    loop {
        let x_edge = shock.position_of_column(phase, column);
        if x_edge > x_hi {
            break;
        }
        let n = if phase == 0 { cells_across(width, m, rho(shock.state(x_edge))) } else { n_up };
        let per_layer = 2.0 * m * (n * n) as f64 / (width * width);
        for parity in 0..2 {
            let x = shock.position_of_column(phase, column + (parity as f64 + 0.5) * per_layer);
            fcc_layer(x, n, width, parity, |p| pts.push(p));
        }
        column += 2.0 * per_layer;
    }
    pts
}

/// The live region `[x_in, x_out)` of a config.
pub fn flow_boundary(cfg: &Config) -> FlowBoundary {
    FlowBoundary { x_in: -0.2 * cfg.setup.x_downstream, x_out: cfg.setup.x_downstream }
}

/// Build the shock.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    let err =
        |key: &str, value: String, message: &str| Err(ConfigError { key: key.into(), value, message: message.into() });
    if cfg.dust.species.len() != 1 {
        return err(
            "dust.species",
            format!("{} species", cfg.dust.species.len()),
            "the steady dustyshock has exactly one dust species",
        );
    }
    if cfg.eos.r#type != EosKind::Isothermal {
        return err(
            "eos.type",
            cfg.eos.r#type.to_toml().unwrap_or_default(),
            "the steady dustyshock needs eos.type = \"isothermal\"",
        );
    }
    if !matches!(cfg.dust.drag, DragLaw::ConstantK | DragLaw::ConstantTs) {
        return err(
            "dust.drag",
            cfg.dust.drag.to_toml().unwrap_or_default(),
            "the steady dustyshock needs dust.drag = \"constant_k\" or \"constant_ts\"",
        );
    }
    if cfg.setup.v0 <= cfg.eos.cs0 {
        return err(
            "setup.v0",
            cfg.setup.v0.to_string(),
            "must exceed eos.cs0 (a gas sub-shock; the smooth C-type shock is not built)",
        );
    }
    if cfg.setup.dust_to_gas <= 0.0 {
        return err("setup.dust_to_gas", cfg.setup.dust_to_gas.to_string(), "must be > 0 for the steady dustyshock");
    }
    let s = &cfg.setup;
    let flow = flow_boundary(cfg);
    // upstream gas: fcc cells of side a0 (mean spacing 1/nx), a whole number across
    let a0 = 4f64.cbrt() / s.nx as f64;
    let n0 = ((s.cross_section as f64 / 4f64.cbrt()).round() as usize).max(2);
    let width = n0 as f64 * a0;
    let m_g = s.rho0 * a0.powi(3) / 4.0;
    let m_d = s.dust_to_gas * m_g;
    let kernel_radius = |m: f64, rho: f64| cfg.sph.kernel.support() * cfg.sph.hfact * (m / rho).cbrt();
    // reservoir for the whole run plus two kernel radii; outflow buffer of two kernel radii at
    // the (lower, dust) density there
    let x_lo = flow.x_in - s.v0 * cfg.run.t_end - 2.0 * kernel_radius(m_g, s.rho0);
    let shock = SteadyShock::from_config(cfg, 2.0 * flow.x_out + 1.0);
    let at_out = shock.state(flow.x_out);
    let x_hi = flow.x_out + 2.0 * kernel_radius(m_d, at_out.rho_d).max(kernel_radius(m_g, at_out.rho_g));
    let phase = |ph: usize, m: f64| {
        let mut p = Particles::default();
        for x in place_phase(&shock, ph, m, width, x_lo, x_hi) {
            let st = shock.state(x[0]);
            let (v, rho) = if ph == 0 { (st.v_g, st.rho_g) } else { (st.v_d, st.rho_d) };
            let h = cfg.sph.hfact * (m / rho).cbrt();
            p.push(NewParticle { x, v: [v, 0.0, 0.0], m, h, u: 0.0, fixed: !flow.is_live(x) });
        }
        p
    };
    let domain = Domain { lo: [x_lo, 0.0, 0.0], hi: [x_hi, width, width], periodic: [false, true, true] };
    Ok(InitialConditions { flow: Some(flow), ..InitialConditions::new(phase(0, m_g), vec![phase(1, m_d)], domain) })
}

/// Relative L1 errors `Σ|q - q_exact| / Σ|q_exact|` of (ρ_g, ρ_d, v_g, v_d) over live
/// particles in `[x_in, x_out - 0.2 L)` (clear of the outflow buffer).
pub fn l1_errors(sim: &crate::Simulation) -> [f64; 4] {
    let flow = flow_boundary(&sim.cfg);
    l1_errors_within(sim, flow.x_in, flow.x_out - 0.2 * sim.cfg.setup.x_downstream)
}

/// As [`l1_errors`], over live particles in `[x_lo, x_hi)`.
pub fn l1_errors_within(sim: &crate::Simulation, x_lo: f64, x_hi: f64) -> [f64; 4] {
    let shock = SteadyShock::from_config(&sim.cfg, 2.0 * x_hi.max(1.0) + 1.0);
    let rel = |p: &Particles, gas: bool| -> (f64, f64) {
        let (mut drho, mut rho, mut dv, mut v) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..p.len() {
            let x = p.x[i][0];
            if p.fixed[i] || x < x_lo || x >= x_hi {
                continue;
            }
            let st = shock.state(x);
            let (v_ex, rho_ex) = if gas { (st.v_g, st.rho_g) } else { (st.v_d, st.rho_d) };
            drho += (p.rho[i] - rho_ex).abs();
            rho += rho_ex;
            dv += (p.v[i][0] - v_ex).abs();
            v += v_ex.abs();
        }
        (drho / rho, dv / v)
    };
    let (rg, vg) = rel(&sim.particles, true);
    let (rd, vd) = rel(&sim.dust[0].particles, false);
    [rg, rd, vg, vd]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// PHYSICS.md §8.3's check values (c = 1, ρ_g0 = 1, D = 1, v0 = 2, K = 1).
    #[test]
    fn profile_matches_the_table() {
        let s = SteadyShock::new(1.0, 1.0, 1.0, 2.0, Coupling::ConstantK(1.0), 30.0);
        let table = [
            (0.0, 2.00000, 0.50000, 4.0000, 1.0000),
            (0.5, 1.65687, 0.41120, 4.8639, 1.2071),
            (1.0, 1.37520, 0.36194, 5.5257, 1.4543),
            (2.0, 0.96413, 0.30999, 6.4518, 2.0744),
            (3.0, 0.70079, 0.28452, 7.0294, 2.8539),
            (5.0, 0.42837, 0.26253, 7.6182, 4.6689),
            (8.0, 0.29411, 0.25298, 7.9058, 6.8002),
            (12.0, 0.25683, 0.25046, 7.9854, 7.7874),
        ];
        for (x, v_d, v_g, rho_g, rho_d) in table {
            let st = s.state(x);
            assert!((st.v_d - v_d).abs() < 1e-5 && (st.v_g - v_g).abs() < 1e-5, "x = {x}: {st:?}");
            assert!((st.rho_g - rho_g).abs() < 1e-4 && (st.rho_d - rho_d).abs() < 1e-4, "x = {x}: {st:?}");
        }
        assert!((s.v1() - 0.25).abs() < 1e-15);
        assert!((s.state(30.0).v_d - 0.25).abs() < 1e-4);
        // upstream
        assert_eq!(s.state(-1.0), ShockState { v_g: 2.0, v_d: 2.0, rho_g: 1.0, rho_d: 1.0 });
    }

    /// The mass column inverts the tabulated density integral.
    #[test]
    fn column_inverse() {
        let s = SteadyShock::new(1.0, 1.0, 1.0, 2.0, Coupling::ConstantK(1.0), 10.0);
        for x in [0.3, 1.7, 4.2] {
            let i = (x / s.dx).round() as usize;
            let back = s.position_of_column(0, s.column[0][i]);
            assert!((back - i as f64 * s.dx).abs() < 1e-9, "{x}: {back}");
        }
    }

    /// A constant t_s is a density-dependent K: the profile relaxes over ~v t_s, not F_d/K.
    #[test]
    fn constant_stopping_time_profile() {
        let s = SteadyShock::new(1.0, 1.0, 1.0, 2.0, Coupling::ConstantTs(0.1), 10.0);
        // flux conservation of total momentum everywhere
        for x in [0.0, 0.2, 1.0, 3.0] {
            let st = s.state(x);
            let pi = st.rho_g * st.v_g * st.v_g + st.rho_d * st.v_d * st.v_d + st.rho_g;
            assert!((pi - s.pi).abs() < 1e-9 * s.pi, "x = {x}");
        }
        assert!((s.state(3.0).v_d - 0.25).abs() < 1e-3);
    }

    /// Layers follow the exact density: the particle count in a slab times the mass matches
    /// the exact mass column within one cell.
    #[test]
    fn particles_follow_the_mass_column() {
        let cfg = crate::setups::default_config(crate::config::SetupName::DustyshockSteady);
        let ic = build(&cfg).unwrap();
        let s = SteadyShock::from_config(&cfg, 20.0);
        let width = ic.domain.size()[1];
        for (p, phase) in [(&ic.particles, 0), (&ic.dust[0], 1)] {
            let m = p.m[0];
            // one cell (two layers) at the densest state, 8 in both phases
            let one_cell = 4.0 * (cells_across(width, m, 8.0).pow(2)) as f64 * m;
            for x in [1.0, 2.5, 4.0] {
                let n = p.x.iter().filter(|q| q[0] >= 0.0 && q[0] < x).count();
                let exact = s.column[phase][(x / s.dx).round() as usize] * width * width;
                assert!((n as f64 * m - exact).abs() < one_cell, "phase {phase} x = {x}: {} vs {exact}", n as f64 * m);
            }
        }
    }
}
