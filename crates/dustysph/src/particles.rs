//! Particle data, struct-of-arrays.
//!
//! One [`Particles`] set holds one phase (for now gas; dust and sinks get sets of their own in
//! later issues). Arrays are reordered along the tree's Morton order at every rebuild, so
//! neighbours are close in memory; `id` keeps each particle's identity across reorders.

use crate::vec3::Vec3;

/// Particles of one phase, struct-of-arrays, all quantities in code units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Particles {
    /// Unique particle id (1-based, as in Phantom's `iorig`).
    pub id: Vec<u64>,
    /// Position \[length\].
    pub x: Vec<Vec3>,
    /// Velocity [length/time].
    pub v: Vec<Vec3>,
    /// Acceleration from the last force evaluation [length/time^2]: the "slow" forces (SPH,
    /// drag, self-gravity).
    pub a: Vec<Vec3>,
    /// Acceleration from the sinks and the external potential [length/time^2]: the "fast"
    /// forces, integrated by operator-split substeps.
    pub a_ext: Vec<Vec3>,
    /// Self-gravity potential per unit mass at the last force evaluation [energy/mass].
    pub phi: Vec<f64>,
    /// Mass \[mass\].
    pub m: Vec<f64>,
    /// Smoothing length h (Phantom convention: cubic support 2h) \[length\].
    pub h: Vec<f64>,
    /// SPH density [mass/length^3].
    pub rho: Vec<f64>,
    /// Grad-h term Ω (dimensionless, PHYSICS.md §1.3).
    pub omega: Vec<f64>,
    /// Specific internal energy [energy/mass] (evolved only by the adiabatic EOS).
    pub u: Vec<f64>,
    /// du/dt from the last force evaluation [energy/mass/time].
    pub du_dt: Vec<f64>,
    /// True for boundary particles: they act as neighbours but feel no force and move at constant
    /// velocity (held fixed when it is zero).
    pub fixed: Vec<bool>,
    /// Recomputed at this force evaluation (individual block steps: the particles whose step
    /// ends now; always true with a global step).
    pub active: Vec<bool>,
    /// Time-step bin: the step is `Δt_block / 2^bin` (individual block steps).
    pub bin: Vec<u8>,
    /// Start and end of the current step, in ticks of `Δt_block / 2^max_bins` from the start
    /// of the block (individual block steps).
    pub step_ticks: Vec<[u64; 2]>,
    /// The time step the criteria allow this particle at its last force evaluation \[time\].
    pub dt_want: Vec<f64>,
    /// Adaptive-softening correction `G ζ/(2Ω)` at the last density evaluation (0 without it).
    pub soft: Vec<f64>,
    /// Velocity gradient `∂v_i/∂x_k` over the same phase [1/time]; computed only when the drag
    /// reconstruction needs it (empty otherwise).
    pub grad_v: Vec<[[f64; 3]; 3]>,
    /// Gas density at each dust particle at its last density evaluation
    /// (`dust.gas_density = "dust_site"`; empty otherwise and for the gas) \[density\].
    pub rho_gas_site: Vec<f64>,
}

/// One particle's initial state, used by setups to build a [`Particles`] set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewParticle {
    /// Position \[length\].
    pub x: Vec3,
    /// Velocity [length/time].
    pub v: Vec3,
    /// Mass \[mass\].
    pub m: f64,
    /// Initial guess for h \[length\].
    pub h: f64,
    /// Specific internal energy [energy/mass].
    pub u: f64,
    /// Held fixed (boundary particle).
    pub fixed: bool,
}

/// Which optional arrays a particle's record carries ([`Particles::put_record`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecordShape {
    /// The velocity gradient (9 words).
    pub grad_v: bool,
    /// The gas density at a dust particle (1 word).
    pub site: bool,
}

impl RecordShape {
    /// Words of the arrays every particle holds.
    pub const BASE: usize = 27;

    /// Words of one record.
    pub fn words(self) -> usize {
        Self::BASE + 9 * usize::from(self.grad_v) + usize::from(self.site)
    }

    /// As `[grad_v, site]` words, for agreeing on it across ranks.
    pub fn flags(self) -> [f64; 2] {
        [f64::from(u8::from(self.grad_v)), f64::from(u8::from(self.site))]
    }
}

/// Fewest entries one thread gathers in [`Particles::permute`].
const PERMUTE_CHUNK: usize = 4096;

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True if there are no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Append a particle; its id is its 1-based position of insertion.
    pub fn push(&mut self, p: NewParticle) {
        self.id.push(self.id.len() as u64 + 1);
        self.x.push(p.x);
        self.v.push(p.v);
        self.a.push([0.0; 3]);
        self.a_ext.push([0.0; 3]);
        self.phi.push(0.0);
        self.m.push(p.m);
        self.h.push(p.h);
        self.rho.push(0.0);
        self.omega.push(1.0);
        self.u.push(p.u);
        self.du_dt.push(0.0);
        self.fixed.push(p.fixed);
        self.active.push(true);
        self.bin.push(0);
        self.step_ticks.push([0, 0]);
        self.dt_want.push(f64::INFINITY);
        self.soft.push(0.0);
    }

    /// Reorder every array so that new index `i` holds old index `perm[i]`.
    pub fn permute(&mut self, perm: &[u32]) {
        if perm.iter().enumerate().all(|(i, &j)| i == j as usize) && perm.len() == self.id.len() {
            return; // already in this order (a rebuild soon after the last)
        }
        fn apply<T: Copy + Send + Sync>(v: &mut Vec<T>, perm: &[u32]) {
            use rayon::prelude::*;
            let old = std::mem::take(v);
            *v = perm.par_iter().with_min_len(PERMUTE_CHUNK).map(|&i| old[i as usize]).collect();
        }
        let site = self.rho_gas_site.len() == self.id.len();
        apply(&mut self.id, perm);
        apply(&mut self.x, perm);
        apply(&mut self.v, perm);
        apply(&mut self.a, perm);
        apply(&mut self.a_ext, perm);
        apply(&mut self.phi, perm);
        apply(&mut self.m, perm);
        apply(&mut self.h, perm);
        apply(&mut self.rho, perm);
        apply(&mut self.omega, perm);
        apply(&mut self.u, perm);
        apply(&mut self.du_dt, perm);
        apply(&mut self.fixed, perm);
        apply(&mut self.active, perm);
        apply(&mut self.bin, perm);
        apply(&mut self.step_ticks, perm);
        apply(&mut self.dt_want, perm);
        apply(&mut self.soft, perm);
        if self.grad_v.len() == perm.len() {
            apply(&mut self.grad_v, perm);
        }
        if site {
            apply(&mut self.rho_gas_site, perm);
        }
    }

    /// Keep only the particles with `keep[i]` (order preserved); `grad_v` is dropped (it is
    /// recomputed with the next densities).
    pub fn retain(&mut self, keep: &[bool]) {
        let perm: Vec<u32> = (0..self.len() as u32).filter(|&i| keep[i as usize]).collect();
        self.grad_v.clear();
        self.permute(&perm);
    }

    /// The optional arrays this set holds (`grad_v`, `rho_gas_site`), for its records.
    pub fn shape(&self) -> RecordShape {
        let n = self.len();
        RecordShape { grad_v: n > 0 && self.grad_v.len() == n, site: n > 0 && self.rho_gas_site.len() == n }
    }

    /// Append particle `i`'s whole state to `out` as words (`RecordShape::words` of them): what
    /// a particle carries when it moves to another rank or is copied there as halo.
    pub fn put_record(&self, i: usize, shape: RecordShape, out: &mut Vec<f64>) {
        out.push(f64::from_bits(self.id[i]));
        for v in [self.x[i], self.v[i], self.a[i], self.a_ext[i]] {
            out.extend_from_slice(&v);
        }
        out.extend_from_slice(&[self.phi[i], self.m[i], self.h[i], self.rho[i], self.omega[i], self.u[i]]);
        out.extend_from_slice(&[
            self.du_dt[i],
            f64::from(u8::from(self.fixed[i])),
            f64::from(u8::from(self.active[i])),
        ]);
        out.extend_from_slice(&[f64::from(self.bin[i]), f64::from_bits(self.step_ticks[i][0])]);
        out.extend_from_slice(&[f64::from_bits(self.step_ticks[i][1]), self.dt_want[i], self.soft[i]]);
        if shape.grad_v {
            self.grad_v[i].iter().for_each(|row| out.extend_from_slice(row));
        }
        if shape.site {
            out.push(self.rho_gas_site[i]);
        }
    }

    /// Append the particle of record `w` (from [`Particles::put_record`] with `shape`); the
    /// optional arrays must be held as `shape` says.
    pub fn push_record(&mut self, w: &[f64], shape: RecordShape) {
        let v3 = |k: usize| [w[k], w[k + 1], w[k + 2]];
        self.id.push(w[0].to_bits());
        self.x.push(v3(1));
        self.v.push(v3(4));
        self.a.push(v3(7));
        self.a_ext.push(v3(10));
        self.phi.push(w[13]);
        self.m.push(w[14]);
        self.h.push(w[15]);
        self.rho.push(w[16]);
        self.omega.push(w[17]);
        self.u.push(w[18]);
        self.du_dt.push(w[19]);
        self.fixed.push(w[20] != 0.0);
        self.active.push(w[21] != 0.0);
        self.bin.push(w[22] as u8);
        self.step_ticks.push([w[23].to_bits(), w[24].to_bits()]);
        self.dt_want.push(w[25]);
        self.soft.push(w[26]);
        let mut k = RecordShape::BASE;
        if shape.grad_v {
            self.grad_v.push([v3(k), v3(k + 3), v3(k + 6)]);
            k += 9;
        }
        if shape.site {
            self.rho_gas_site.push(w[k]);
        }
    }

    /// Append particle `i` of `other` (holding the optional arrays of `shape`).
    pub fn push_from(&mut self, other: &Particles, i: usize, shape: RecordShape) {
        let mut rec = Vec::with_capacity(shape.words());
        other.put_record(i, shape, &mut rec);
        self.push_record(&rec, shape);
    }

    /// Indices sorted by particle id (for output in a stable order).
    pub fn order_by_id(&self) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.len()).collect();
        idx.sort_unstable_by_key(|&i| self.id[i]);
        idx
    }
}
