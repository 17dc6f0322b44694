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
//!
//! The relaxed gas then gets the rotation that balances its own SPH forces: in groups of about
//! 64 particles of neighbouring radius and height, `v_φ² = v_model² - R ⟨res_R⟩`, the model's
//! rotation corrected by the group's mean radial residual, so that the pressure support the
//! gas has (smoothed over h, and at the disc's edges) rather than the model's sets the
//! rotation; without it the mismatch (≈ 10% of the pressure term in the outer disc) drives
//! radial oscillations of the gas of order η v_K. Departures from the equilibrium velocity
//! that the setup gave (the NSH drift of the gas) are kept, and every dust particle's
//! departure from the circular speed (its NSH drift, if any) is scaled by the ratio of the
//! corrected to the model pressure support of the gas around it, so that dust started in the
//! drift equilibrium is in the equilibrium with the gas it actually has.

use super::{EngineError, Simulation};
use crate::config::{Config, SinkConfig};
use crate::drag::DragLaw;
use crate::particles::{NewParticle, Particles};
use crate::setups::disc::{Equilibrium, SpinDown};
use crate::setups::InitialConditions;
use crate::vec3::Vec3;

/// Gas particles per group of the rotation correction.
const GROUP: usize = 64;

/// The shifting coefficient ζ.
const SHIFT: f64 = 0.1;
/// The largest shift per iteration, in units of h.
const MAX_SHIFT: f64 = 0.2;

impl Simulation {
    /// The spheroid start (`setup.relax = "spheroid"`): run the gas alone for `sd.duration`
    /// (with the shock viscosity `setup.spheroid_alpha`, `setup.spheroid_beta`), then start afresh at t = 0 from the spun-down gas, the sinks as they are then, and the
    /// dust placed on the gas (`SpinDown::dust_on_gas`).
    pub(super) fn after_spin_down(
        mut cfg: Config,
        mut ic: InitialConditions,
        sd: SpinDown,
        team: crate::comm::Team,
    ) -> Result<Self, EngineError> {
        let eq = ic.equilibrium.take().expect("a spin-down comes with its disc");
        let mut pre_cfg = cfg.clone();
        // the spin-down's particles are gathered below: every rank holds them all
        pre_cfg.run.mpi_memory = crate::config::MpiMemory::Replicated;
        pre_cfg.viscosity.alpha = cfg.setup.spheroid_alpha;
        pre_cfg.viscosity.beta = cfg.setup.spheroid_beta;
        let mut pre = Simulation::new_on(pre_cfg, ic.clone(), team.clone())?;
        while pre.t < sd.duration {
            let dt = pre.dt_next.min(sd.duration - pre.t);
            pre.step(dt)?;
        }
        let g = &pre.particles;
        let mut gas = Particles::default();
        for i in g.order_by_id() {
            gas.push(NewParticle { x: g.x[i], v: g.v[i], m: g.m[i], h: g.h[i], u: g.u[i], fixed: g.fixed[i] });
        }
        ic.dust = sd.dust_on_gas(&gas, |x| eq.circular_speed(x));
        ic.particles = gas;
        let s = &pre.sinks;
        // every sink as it is now: the configured ones too, so none is doubled
        ic.sinks = (0..s.len())
            .map(|k| SinkConfig {
                mass: s.m[k],
                position: s.x[k],
                velocity: s.v[k],
                accretion_radius: s.r_acc[k],
                softening: s.softening[k],
                spin: s.spin[k],
            })
            .collect();
        cfg.sinks.clear();
        let mut sim = Simulation::new_on(cfg, ic, team)?;
        sim.spun_down = Some((sd.duration, pre.updates));
        Ok(sim)
    }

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
        let departures = self.gas_departures(eq);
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
        self.set_equilibrium_velocities(eq);
        self.fast_forces();
        self.derivatives(None)?;
        self.balance_rotation(eq, &departures);
        self.hydro = hydro;
        self.drag.law = law;
        self.fast_forces();
        self.derivatives(None)?;
        self.updates = 0;
        self.drag_limited_updates = 0;
        Ok((first.unwrap_or(0.0), last))
    }

    /// Each live gas particle's velocity minus the equilibrium's, in (R, φ, z) components, by id.
    fn gas_departures(&self, eq: &Equilibrium) -> std::collections::HashMap<u64, Vec3> {
        let p = &self.particles;
        (0..p.len())
            .filter(|&i| !p.fixed[i])
            .map(|i| {
                let dv = crate::vec3::sub(p.v[i], eq.velocity(p.x[i]));
                (p.id[i], to_cylindrical(p.x[i], dv))
            })
            .collect()
    }

    /// Give the gas the rotation that balances its forces (group by group), add back the
    /// setup's departures, and scale the dust's departures from circular motion to match.
    fn balance_rotation(&mut self, eq: &Equilibrium, departures: &std::collections::HashMap<u64, Vec3>) {
        let groups = RotationGroups::new(&self.particles, eq);
        let p = &mut self.particles;
        for (g, members) in groups.members.iter().enumerate() {
            let correction = groups.correction[g];
            for &i in members {
                let x = p.x[i];
                let v_model = eq.velocity(x);
                let v_model2 = v_model[0] * v_model[0] + v_model[1] * v_model[1];
                let v_phi = (v_model2 - correction).max(0.0).sqrt();
                let d = departures.get(&p.id[i]).copied().unwrap_or([0.0; 3]);
                p.v[i] = from_cylindrical(x, [d[0], v_phi + d[1], d[2]]);
            }
        }
        for d in &mut self.dust {
            scale_departures(&mut d.particles, eq, |x| groups.support_ratio_at(x, eq));
        }
    }
}

/// Groups of gas particles of neighbouring radius (equal-count radial bins) and height (equal
/// count in |z|/H within each bin), with the mean `⟨R res_R⟩` of their radial residuals under
/// the model's rotation (the correction to v_φ²) and the ratio of the pressure support their
/// SPH forces give to the model's, `⟨v_c² - v_model² + R res_R⟩ / ⟨v_c² - v_model²⟩`.
struct RotationGroups {
    /// Outer radius of each radial bin.
    r_edges: Vec<f64>,
    /// Upper |z|/H of each height group within each radial bin.
    z_edges: Vec<Vec<f64>>,
    /// Particle indices of each group (bin-major).
    members: Vec<Vec<usize>>,
    /// `⟨R res_R⟩` of each group.
    correction: Vec<f64>,
    /// Support ratio of each group (for the dust's drift).
    support_ratio: Vec<f64>,
}

impl RotationGroups {
    fn new(p: &Particles, eq: &Equilibrium) -> Self {
        let mut live: Vec<(f64, usize)> = (0..p.len()).filter(|&i| !p.fixed[i]).map(|i| (radius(p.x[i]), i)).collect();
        live.sort_by(|a, b| a.0.total_cmp(&b.0));
        let per_bin = (GROUP * 4).min(live.len().max(1));
        let n_bins = (live.len() / per_bin).max(1);
        let mut out = RotationGroups {
            r_edges: Vec::new(),
            z_edges: Vec::new(),
            members: Vec::new(),
            correction: Vec::new(),
            support_ratio: Vec::new(),
        };
        for b in 0..n_bins {
            let (lo, hi) = (b * live.len() / n_bins, (b + 1) * live.len() / n_bins);
            out.r_edges.push(if b + 1 == n_bins { f64::INFINITY } else { live[hi].0 });
            let mut bin: Vec<(f64, usize)> =
                live[lo..hi].iter().map(|&(r, i)| (p.x[i][2].abs() / eq.scale_height(r), i)).collect();
            bin.sort_by(|a, b| a.0.total_cmp(&b.0));
            let n_z = (bin.len() / GROUP).max(1);
            let mut z_edges = Vec::new();
            for g in 0..n_z {
                let (a, c) = (g * bin.len() / n_z, (g + 1) * bin.len() / n_z);
                z_edges.push(if g + 1 == n_z { f64::INFINITY } else { bin[c].0 });
                let members: Vec<usize> = bin[a..c].iter().map(|&(_, i)| i).collect();
                let (correction, ratio) = group_balance(p, eq, &members);
                out.correction.push(correction);
                out.support_ratio.push(ratio);
                out.members.push(members);
            }
            out.z_edges.push(z_edges);
        }
        out
    }

    /// The support ratio of the group that covers position x.
    fn support_ratio_at(&self, x: Vec3, eq: &Equilibrium) -> f64 {
        let r = radius(x);
        let b = self.r_edges.partition_point(|&e| e <= r).min(self.r_edges.len() - 1);
        let z = x[2].abs() / eq.scale_height(r);
        let g = self.z_edges[b].partition_point(|&e| e <= z).min(self.z_edges[b].len() - 1);
        let first: usize = self.z_edges[..b].iter().map(Vec::len).sum();
        self.support_ratio[first + g]
    }
}

/// `⟨R res_R⟩` over a group, and its SPH pressure support relative to the model's,
/// `⟨v_c² - v_model² + R res_R⟩ / ⟨v_c² - v_model²⟩` (1 where the model holds; kept within
/// [1/4, 4], as the dust's drift scales with it).
fn group_balance(p: &Particles, eq: &Equilibrium, members: &[usize]) -> (f64, f64) {
    let (mut res, mut model) = (0.0, 0.0);
    for &i in members {
        let x = p.x[i];
        let r = radius(x);
        let v_c2 = eq.circular_speed(x).powi(2);
        let v = eq.velocity(x);
        let v_model2 = v[0] * v[0] + v[1] * v[1];
        let a_r = ((p.a[i][0] + p.a_ext[i][0]) * x[0] + (p.a[i][1] + p.a_ext[i][1]) * x[1]) / r;
        res += r * a_r + v_model2;
        model += v_c2 - v_model2;
    }
    let n = members.len().max(1) as f64;
    let ratio = if model > 0.0 { ((model + res) / model).clamp(0.25, 4.0) } else { 1.0 };
    (res / n, ratio)
}

/// Scale every live dust particle's departure from circular motion by `ratio(x)`.
fn scale_departures(p: &mut Particles, eq: &Equilibrium, ratio: impl Fn(Vec3) -> f64) {
    for i in 0..p.len() {
        if p.fixed[i] {
            continue;
        }
        let x = p.x[i];
        let v_c = eq.circular_speed(x);
        let v = to_cylindrical(x, p.v[i]);
        let f = ratio(x);
        p.v[i] = from_cylindrical(x, [f * v[0], v_c + f * (v[1] - v_c), f * v[2]]);
    }
}

fn radius(x: Vec3) -> f64 {
    (x[0] * x[0] + x[1] * x[1]).sqrt()
}

/// (v_R, v_φ, v_z) of velocity v at x.
fn to_cylindrical(x: Vec3, v: Vec3) -> Vec3 {
    let r = radius(x);
    let (c, s) = (x[0] / r, x[1] / r);
    [v[0] * c + v[1] * s, -v[0] * s + v[1] * c, v[2]]
}

/// The Cartesian velocity of (v_R, v_φ, v_z) at x.
fn from_cylindrical(x: Vec3, w: Vec3) -> Vec3 {
    let r = radius(x);
    let (c, s) = (x[0] / r, x[1] / r);
    [w[0] * c - w[1] * s, w[0] * s + w[1] * c, w[2]]
}
