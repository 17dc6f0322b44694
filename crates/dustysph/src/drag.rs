//! Gas–dust drag: stopping times of every regime and the SPH pair drag term.
//!
//! Stopping time (PHYSICS.md §2.2, two-fluid convention of Laibe & Price 2012a and Phantom):
//! `t_s = ρ_g ρ_d / (K (ρ_g + ρ_d))`, the e-folding time of `Δv` in a uniform mixture.
//!
//! Regimes (§3; Weidenschilling 1977; Laibe & Price 2012b; Phantom `dust.f90`):
//! * `constant_k`: `t_s = ρ_g ρ_d / (K ρ)`; `constant_ts`: `t_s` given;
//! * Epstein (`s < 9λ/4`), with Kwok's (1975) supersonic correction:
//!   `t_s = ρ_s s / (ρ v_th f)`, `v_th = p c_iso` (`p = sqrt(8/π)` physically, 1 in the
//!   original code's sound-speed form), `f = sqrt(1 + 9π/128 Δv²/c_iso²)`;
//! * Stokes, with `λ = s_eff/ρ_g` (Phantom's `s_eff = 5π/(64√2) · 2 m_p/σ_H2`),
//!   `ν_mol = λ v_th / 2`, `Re = 2 s Δv / ν_mol`:
//!   `Re ≤ 1: t_s = 2 ρ_s s² / (9 ν_mol ρ)`, `1 < Re ≤ 800: t_s = ρ_s s Re^0.6 / (9 ρ Δv)`,
//!   `Re > 800: t_s = ρ_s s / (0.163075 ρ Δv)` (`0.163075 = (3/8) 24 / 800^0.6`, continuous).
//!
//! Here `ρ = ρ_g + ρ_d`, `Δv = |v_aj · r̂_aj|` is the pair-projected relative speed and
//! `c_iso` the gas isothermal sound speed (`c_s/√γ` for adiabatic gas, §11 item 3).
//!
//! SPH drag (§2.3; Laibe & Price 2012a eqs. 43–45; Phantom `force.F90`), for the pair (a, j):
//! `a_a = -ν Σ_j m_j (v_aj·r̂) r̂ D_aj / ((ρ_a + ρ_j) t_s,aj)`, the same with a ↔ j for the dust,
//! gas heating `du_a/dt = ν Σ_j m_j (v_aj·r̂)² D_aj / ((ρ_a + ρ_j) t_s,aj)`, ν = 3 dimensions,
//! `D_aj` the double-hump drag kernel ([`Kernel::drag`]) at `h = max(h_a, h_j)`, the same for both
//! members of the pair. Momentum and angular momentum are conserved pair by pair, and kinetic +
//! thermal energy exactly (§2.4). [`DragScheme::Analytic`] replaces `w/t_s` by the mean drag
//! over a step of Lorén-Aguilar & Bate (2014) (§4.2): still pairwise and momentum-exact, the
//! heating then taken as each pair's share of the kinetic energy lost by the kick (two passes:
//! the kick, then the heating with the mid-step velocities), so energy stays exact.

use crate::kernel::Kernel;
use crate::lanes::{for_each_chunk, LANES};
use crate::vec3::Vec3;
use serde::{Deserialize, Serialize};

/// The drag law (`dust.drag`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DragLaw {
    /// No drag.
    Off,
    /// Constant drag coefficient K (tests).
    ConstantK,
    /// Constant stopping time (tests).
    ConstantTs,
    /// Epstein with the Kwok supersonic correction.
    Epstein,
    /// Stokes, three Reynolds-number regimes.
    Stokes,
    /// Epstein below s = 9λ/4, Stokes above (the physical default).
    #[default]
    EpsteinStokes,
}

/// Which regime gave a stopping time (diagnostics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Regime {
    /// Constant K or t_s.
    Constant,
    /// Epstein, subsonic (Kwok term below 0.1).
    Epstein,
    /// Epstein with a significant Kwok correction.
    EpsteinSupersonic,
    /// Stokes, Re ≤ 1.
    StokesLinear,
    /// Stokes, 1 < Re ≤ 800.
    StokesIntermediate,
    /// Stokes, Re > 800.
    StokesQuadratic,
}

/// Drag parameters in code units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DragParams {
    /// The law.
    pub law: DragLaw,
    /// Drag coefficient K for `constant_k` [mass/length³/time].
    pub k: f64,
    /// Stopping time for `constant_ts` \[time\].
    pub t_s: f64,
    /// `v_th / c_iso`: sqrt(8/π) physically, 1 in the original code's form.
    pub epstein_prefactor: f64,
    /// `s_eff` of the mean free path `λ = s_eff/ρ_g` [mass/length²].
    pub s_eff: f64,
    /// Reconstruct the pair velocities to the pair mid-point in the drag force (Price & Laibe
    /// 2020), with the monotonised-central limiter.
    pub reconstruct: bool,
    /// Which relative speed sets a non-linear t_s (Kwok factor, Stokes Reynolds number).
    pub drag_speed: DragSpeed,
    /// Which gas density sets the pair's stopping time.
    pub gas_density: GasDensity,
    /// How the implicit drag solves a non-linear law.
    pub nonlinear_solver: NonlinearSolver,
}

/// How the implicit drag solves the backward-Euler system of a non-linear law (Kwok factor,
/// Stokes regimes), whose coefficients depend on the new velocities.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NonlinearSolver {
    /// Newton's method with the pairwise Jacobian `c (1 + d ln c/d ln w)` (symmetric, so CG
    /// solves it), quadratic convergence; with the full relative speed (whose Jacobian is not
    /// symmetric) or the reconstruction, Picard.
    #[default]
    Newton,
    /// Picard: freeze the stopping times at the last iterate and solve again (linear
    /// convergence).
    Picard,
}

/// `d ln(1/t_s) / d ln w` of a pair's stopping time at relative speed `w` in `regime`: the
/// Kwok factor's `x/(1 + x)`, `x = (9π/128) w²/c_iso²`, in Epstein; 0, 0.4 and 1 in the
/// linear, intermediate and quadratic Stokes regimes (`t_s ∝ w⁰, w^-0.4, w^-1`); 0 for the
/// constant laws.
#[inline]
pub fn speed_exponent(regime: Regime, w: f64, c_iso: f64) -> f64 {
    match regime {
        Regime::Epstein | Regime::EpsteinSupersonic => {
            let x = 9.0 * std::f64::consts::PI / 128.0 * w * w / (c_iso * c_iso);
            x / (1.0 + x)
        }
        Regime::StokesIntermediate => 0.4,
        Regime::StokesQuadratic => 1.0,
        Regime::Constant | Regime::StokesLinear => 0.0,
    }
}

/// The gas density in a pair's stopping time.
///
/// With `pair`, the gas particle's own density (Laibe & Price 2012a; Phantom): for drag laws
/// with `t_s ∝ 1/ρ_g` (Epstein, Stokes) the pair weight `m_j D / ((ρ_a + ρ_j) t_s)` is then
/// independent of ρ_j, so the drag pulls a dust particle toward the *mass*-weighted mean gas
/// velocity over its kernel. Where the gas density has a gradient across the kernel and the
/// gas shears, that mean is biased: in a disc, more mass on the inner side, where the gas
/// rotates faster, weakens the headwind by about `0.3 Ω |∂ln ρ/∂R| ⟨r²⟩_D`, of order (h/H)²
/// of the headwind itself (a third at h ≈ 0.8 H), and the radial drift with it.
/// With `dust_site`, the gas density interpolated at the dust particle's position,
/// `ρ̃_g = Σ_j m_j W(r_aj, max(h_a, h_j))`, a pair quantity (so momentum and energy stay exact
/// pair by pair): the weight becomes `(m_j/ρ_j) D ρ̃_g v_th/(ρ_s s)`, a *volume*-weighted mean
/// of the gas velocity times the local density, unbiased by the gradient. Both agree in
/// uniform gas. For constant K or t_s the choice does not matter to the weighting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GasDensity {
    /// The gas particle's density (Laibe & Price 2012a; Phantom).
    #[default]
    Pair,
    /// The gas density interpolated at the dust particle.
    DustSite,
}

/// The relative speed of a pair that enters non-linear stopping times (PHYSICS.md §11 item 6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DragSpeed {
    /// `|v_ab · r̂_ab|`, the pair-projected speed (Phantom's choice).
    #[default]
    Projected,
    /// `|v_a - v_b|`, the full relative speed of the pair (the continuum `|v_d - v_g|`).
    Full,
}

/// Van Leer's monotonised-central limiter `MC(x, y) = sign(x) min(|x+y|/2, 2|x|, 2|y|)` for
/// `xy > 0`, else 0 (Price & Laibe 2020; Phantom `reconstruct_dv`).
#[inline]
pub fn mc_limiter(x: f64, y: f64) -> f64 {
    if x * y > 0.0 {
        x.signum() * (0.5 * (x + y).abs()).min(2.0 * x.abs()).min(2.0 * y.abs())
    } else {
        0.0
    }
}

/// `r̂ · (G d)` for a velocity gradient `G[i][k] = ∂v_i/∂x_k`.
#[inline]
fn project_gradient(g: &[[f64; 3]; 3], d: Vec3, rhat: Vec3) -> f64 {
    (0..3).map(|i| rhat[i] * (g[i][0] * d[0] + g[i][1] * d[1] + g[i][2] * d[2])).sum()
}

/// One dust species' grains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grain {
    /// Grain radius s \[length\].
    pub size: f64,
    /// Intrinsic (material) density ρ_s [mass/length³].
    pub density: f64,
}

/// Phantom's `s_eff = (5π/(64√2)) · 2 m_p / σ_H2` in g/cm² (`init_drag`, PHYSICS.md §3.2).
pub const S_EFF_CGS: f64 =
    5.0 * std::f64::consts::PI / (64.0 * std::f64::consts::SQRT_2) * 2.0 * 1.67262158e-24 / 2.367e-15;

/// Kwok (1975) factor `sqrt(1 + 9π/128 Δv²/c_iso²)`.
#[inline]
pub fn kwok_factor(dv: f64, c_iso: f64) -> f64 {
    (1.0 + 9.0 * std::f64::consts::PI / 128.0 * dv * dv / (c_iso * c_iso)).sqrt()
}

/// Stopping time `t_s` \[time\] of a gas–dust pair and the regime that gave it.
pub fn stopping_time(prm: &DragParams, grain: &Grain, rho_g: f64, rho_d: f64, c_iso: f64, dv: f64) -> (f64, Regime) {
    let rho = rho_g + rho_d;
    match prm.law {
        DragLaw::Off => (f64::INFINITY, Regime::Constant),
        DragLaw::ConstantK => (rho_g * rho_d / (prm.k * rho), Regime::Constant),
        DragLaw::ConstantTs => (prm.t_s, Regime::Constant),
        DragLaw::Epstein => epstein(prm, grain, rho, c_iso, dv),
        DragLaw::Stokes => stokes(prm, grain, rho_g, rho, c_iso, dv),
        DragLaw::EpsteinStokes => {
            if epstein_regime(prm, grain, rho_g) {
                epstein(prm, grain, rho, c_iso, dv)
            } else {
                stokes(prm, grain, rho_g, rho, c_iso, dv)
            }
        }
    }
}

/// Whether grains of `grain` in gas of density `rho_g` are in the Epstein regime of
/// [`DragLaw::EpsteinStokes`]: smaller than 9/4 of the mean free path `λ = s_eff/ρ_g`.
#[inline]
fn epstein_regime(prm: &DragParams, grain: &Grain, rho_g: f64) -> bool {
    grain.size < 2.25 * (prm.s_eff / rho_g)
}

fn epstein(prm: &DragParams, grain: &Grain, rho: f64, c_iso: f64, dv: f64) -> (f64, Regime) {
    let f = kwok_factor(dv, c_iso);
    let v_th = prm.epstein_prefactor * c_iso;
    let regime = if f * f - 1.0 > 0.1 { Regime::EpsteinSupersonic } else { Regime::Epstein };
    (grain.density * grain.size / (rho * v_th * f), regime)
}

fn stokes(prm: &DragParams, grain: &Grain, rho_g: f64, rho: f64, c_iso: f64, dv: f64) -> (f64, Regime) {
    let lambda = prm.s_eff / rho_g;
    let nu_mol = 0.5 * lambda * prm.epstein_prefactor * c_iso;
    let re = 2.0 * grain.size * dv / nu_mol;
    let (rs, s) = (grain.density, grain.size);
    if re <= 1.0 {
        (2.0 * rs * s * s / (9.0 * nu_mol * rho), Regime::StokesLinear)
    } else if re <= 800.0 {
        (rs * s * re.powf(0.6) / (9.0 * rho * dv), Regime::StokesIntermediate)
    } else {
        (rs * s / (0.163075 * rho * dv), Regime::StokesQuadratic)
    }
}

/// What the drag loop needs to know about one particle of either phase.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DragView {
    /// Position (periodic image applied) \[length\].
    pub x: Vec3,
    /// Velocity [length/time].
    pub v: Vec3,
    /// Mass \[mass\].
    pub m: f64,
    /// Smoothing length \[length\].
    pub h: f64,
    /// Density of its own phase [mass/length³].
    pub rho: f64,
    /// Isothermal sound speed of the gas (gas particles only) \[velocity\].
    pub c_iso: f64,
    /// Non-drag acceleration (hydro, gravity) [length/time²], for the analytic scheme.
    pub a: Vec3,
    /// Velocity whose pair projection sets a non-linear t_s in the implicit scheme's linear
    /// operator (equal to `v` otherwise) [length/time].
    pub v_ref: Vec3,
    /// Mid-step velocity `(v_old + v_new)/2`, for the implicit scheme's heating [length/time].
    pub v_mid: Vec3,
    /// Velocity gradient `∂v_i/∂x_k` of the particle's own phase [1/time] (reconstruction).
    pub grad_v: [[f64; 3]; 3],
    /// Gas density at the particle (dust particles, with `GasDensity::DustSite`; else 0)
    /// [mass/length³].
    pub rho_gas_site: f64,
}

/// The gas density of the pair (gas, dust) in its stopping time.
#[inline]
pub fn pair_gas_density(prm: &DragParams, gas: &DragView, dust: &DragView) -> f64 {
    gas_density_choice(prm, gas.rho, dust.rho_gas_site)
}

/// [`pair_gas_density`] from the gas particle's density and the gas density at the dust
/// particle (0 where it is not kept).
#[inline]
fn gas_density_choice(prm: &DragParams, gas_rho: f64, dust_site_rho: f64) -> f64 {
    match prm.gas_density {
        GasDensity::DustSite if dust_site_rho > 0.0 => dust_site_rho,
        _ => gas_rho,
    }
}

/// How the pair drag is turned into an acceleration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DragScheme {
    /// The instantaneous drag `w / t_s` (PHYSICS.md §2.3).
    Explicit,
    /// Lorén-Aguilar & Bate (2014) exponential pair scheme over a step `dt` (§4.2): the mean
    /// drag acceleration over the step of a pair whose relative velocity obeys
    /// `dw/dt = -w/τ + Δa`, i.e. `(s1 w - s2 Δa)` in place of `w/t_s`, with
    /// `s1 = (1 - e^{-dt/τ})/dt`, `s2 = [τ (1 - e^{-dt/τ}) - dt]/dt`, `τ = t_s`,
    /// `Δa = (a_a - a_j)·r̂` the non-drag accelerations. Exact in a uniform box for any dt.
    Analytic {
        /// The step \[time\].
        dt: f64,
        /// Heat with the mid-step velocities `v_mid` (after the kick is known), which makes the
        /// heating each pair's exact share of the kinetic energy lost; otherwise the pair's
        /// model mean relative speed is used.
        exact_heating: bool,
    },
    /// The linear drag operator of the implicit scheme: `w / t_s` with t_s evaluated from
    /// `v_ref` (so the operator is linear in `v`), no heating.
    Linear,
    /// The heating of the converged implicit step (Monaghan 1997; PHYSICS.md §4.1): each pair
    /// heats the gas by `(w_new / t_s) w_mid`, its exact share of the kinetic energy lost, where
    /// `w_new` uses `v` (the new velocities) and `w_mid` the mid-step velocities `v_mid`.
    ImplicitHeating,
}

/// Drag sums of one particle over its partners of the other phase.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DragSums {
    /// Drag acceleration [length/time²].
    pub a: Vec3,
    /// Drag heating (gas particles) [energy/mass/time].
    pub du_dt: f64,
    /// Smallest pair stopping time \[time\] (infinite without partners).
    pub t_s_min: f64,
}

/// Drag on particle `a` from partners `nb` of the other phase; `a_is_gas` says which member of
/// each pair is the gas (its density and sound speed enter t_s).
///
/// The partners are taken `LANES` at a time: the geometry, the drag kernel and (for the Epstein
/// regime with the projected speed and no reconstruction, the common case) the stopping time are
/// computed for the whole chunk in a pass the compiler vectorises; the rest,
/// and the sums, follow in neighbour order. Every value is the same expression as in a single
/// loop, so the result is the same to the bit.
#[inline]
pub fn drag_sums<'a, K: Kernel>(
    a: &DragView,
    nb: impl IntoIterator<Item = &'a DragView>,
    a_is_gas: bool,
    grain: &Grain,
    prm: &DragParams,
    scheme: DragScheme,
) -> DragSums {
    let mut s = DragSums { t_s_min: f64::INFINITY, ..Default::default() };
    let pair = PairContext { a, a_is_gas, grain, prm };
    for_each_chunk(nb, &NO_PARTNER, |chunk, count| drag_chunk::<K>(&pair, scheme, chunk, count, &mut s));
    s
}

/// A massless point far away, for the lanes past a chunk's last partner.
const NO_PARTNER: DragView = DragView {
    x: [crate::lanes::FAR; 3],
    v: [0.0; 3],
    m: 0.0,
    h: 1.0,
    rho: 1.0,
    c_iso: 1.0,
    a: [0.0; 3],
    v_ref: [0.0; 3],
    v_mid: [0.0; 3],
    grad_v: [[0.0; 3]; 3],
    rho_gas_site: 0.0,
};

/// What every pair of particle `a` shares: the particle, which side is the gas, the grains and
/// the drag law.
struct PairContext<'a> {
    a: &'a DragView,
    a_is_gas: bool,
    grain: &'a Grain,
    prm: &'a DragParams,
}

/// Whether [`PairLanes`]' Epstein stopping time is the pair's: the projected speed without
/// reconstruction sets it, and the scheme takes the particles' own velocities.
fn epstein_in_lanes(prm: &DragParams, scheme: DragScheme) -> bool {
    matches!(prm.law, DragLaw::Epstein | DragLaw::EpsteinStokes)
        && !prm.reconstruct
        && prm.drag_speed == DragSpeed::Projected
        && matches!(scheme, DragScheme::Explicit | DragScheme::Analytic { .. })
}

/// What a chunk of `LANES` pairs of particle `a` needs before its sums, computed lane by lane
/// without branches (lanes past the chunk's partners, and coincident or out-of-reach pairs, are
/// marked invalid).
struct PairLanes {
    valid: [bool; LANES],
    rhat: [Vec3; LANES],
    w_pair: [f64; LANES],
    /// `ν m_b D_ab / (ρ_a + ρ_b)`.
    coef: [f64; LANES],
    /// The Epstein stopping time at the projected speed, and whether the pair is in that regime.
    t_epstein: [f64; LANES],
    is_epstein: [bool; LANES],
}

impl PairLanes {
    /// The lanes of `chunk`'s first `count` partners; the relative velocity along r̂ from the
    /// particles' velocities `v`, or with `reference` from `v_ref` (the implicit operator's).
    fn new<K: Kernel>(pair: &PairContext, chunk: &[&DragView; LANES], count: usize, reference: bool) -> Self {
        // a local copy of the particle: read through the context's reference, its fields could
        // alias the lanes written below, and the loop would not vectorise
        let (a, grain, prm) = (*pair.a, *pair.grain, *pair.prm);
        let (a, a_is_gas, grain, prm) = (&a, pair.a_is_gas, &grain, &prm);
        let velocity = |p: &DragView| if reference { p.v_ref } else { p.v };
        let av = velocity(a);
        // the partners' fields, lane by lane (a far massless point past `count`)
        let mut b = [[0.0; 11]; LANES];
        for (l, row) in b.iter_mut().enumerate() {
            let p = if l < count { chunk[l] } else { &NO_PARTNER };
            let v = velocity(p);
            *row = [p.x[0], p.x[1], p.x[2], v[0], v[1], v[2], p.h, p.m, p.rho, p.c_iso, p.rho_gas_site];
        }
        let mut out = PairLanes {
            valid: [false; LANES],
            rhat: [[0.0; 3]; LANES],
            w_pair: [0.0; LANES],
            coef: [0.0; LANES],
            t_epstein: [0.0; LANES],
            is_epstein: [false; LANES],
        };
        let only_epstein = prm.law == DragLaw::Epstein;
        for l in 0..LANES {
            let [bx, by, bz, bvx, bvy, bvz, bh, bm, brho, bc, bsite] = b[l];
            let dx = [a.x[0] - bx, a.x[1] - by, a.x[2] - bz];
            let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
            let h = a.h.max(bh);
            out.valid[l] = r2 != 0.0 && r2 < (K::SUPPORT * h).powi(2);
            let r = r2.sqrt();
            let rhat = [dx[0] / r, dx[1] / r, dx[2] / r];
            let w_pair = (av[0] - bvx) * rhat[0] + (av[1] - bvy) * rhat[1] + (av[2] - bvz) * rhat[2];
            let (rho_g, rho_d, c_iso) = if a_is_gas {
                (gas_density_choice(prm, a.rho, bsite), brho, a.c_iso)
            } else {
                (gas_density_choice(prm, brho, a.rho_gas_site), a.rho, bc)
            };
            out.t_epstein[l] = epstein(prm, grain, rho_g + rho_d, c_iso, w_pair.abs()).0;
            out.is_epstein[l] = only_epstein || epstein_regime(prm, grain, rho_g);
            out.coef[l] = 3.0 * bm * K::drag(r, h) / (a.rho + brho);
            (out.rhat[l], out.w_pair[l]) = (rhat, w_pair);
        }
        out
    }
}

/// Add the drag of the first `count` partners in `chunk` to `s`, in their order.
#[inline]
fn drag_chunk<K: Kernel>(
    pair: &PairContext,
    scheme: DragScheme,
    chunk: &[&DragView; LANES],
    count: usize,
    s: &mut DragSums,
) {
    let PairContext { a, a_is_gas, grain, prm } = *pair;
    let lanes = PairLanes::new::<K>(pair, chunk, count, false);
    let epstein_lanes = epstein_in_lanes(prm, scheme);
    for (l, b) in chunk.iter().take(count).enumerate() {
        if !lanes.valid[l] {
            continue; // D(0) = 0: coincident pairs exert no drag
        }
        let (rhat, w_pair) = (lanes.rhat[l], lanes.w_pair[l]);
        let proj =
            |va: Vec3, vb: Vec3| (va[0] - vb[0]) * rhat[0] + (va[1] - vb[1]) * rhat[1] + (va[2] - vb[2]) * rhat[2];
        // mid-point reconstruction: w* = w - MC(S_a, S_b), S = r̂·(∇v)·r_ab (symmetric in a, b,
        // so the force stays antisymmetric); the heating keeps the raw w
        let w = if prm.reconstruct {
            let dx = [a.x[0] - b.x[0], a.x[1] - b.x[1], a.x[2] - b.x[2]];
            w_pair - mc_limiter(project_gradient(&a.grad_v, dx, rhat), project_gradient(&b.grad_v, dx, rhat))
        } else {
            w_pair
        };
        let t_s = if epstein_lanes && lanes.is_epstein[l] {
            lanes.t_epstein[l]
        } else {
            let (va, vb) = match scheme {
                DragScheme::Linear | DragScheme::ImplicitHeating => (a.v_ref, b.v_ref),
                _ => (a.v, b.v),
            };
            let speed = match prm.drag_speed {
                DragSpeed::Projected
                    if prm.reconstruct && !matches!(scheme, DragScheme::Linear | DragScheme::ImplicitHeating) =>
                {
                    w.abs()
                }
                DragSpeed::Projected => proj(va, vb).abs(),
                DragSpeed::Full => crate::vec3::norm(crate::vec3::sub(va, vb)),
            };
            let (gas, dust) = if a_is_gas { (a, *b) } else { (*b, a) };
            stopping_time(prm, grain, pair_gas_density(prm, gas, dust), dust.rho, gas.c_iso, speed).0
        };
        s.t_s_min = s.t_s_min.min(t_s);
        if !t_s.is_finite() {
            continue;
        }
        // the pair's relative deceleration along r̂ (rate) and its mean relative speed over the
        // step (for the heating): w/t_s and w explicitly
        let (rate, w_mean) = match scheme {
            DragScheme::Explicit => (w / t_s, w_pair),
            DragScheme::Analytic { dt, exact_heating } => {
                let da = (a.a[0] - b.a[0]) * rhat[0] + (a.a[1] - b.a[1]) * rhat[1] + (a.a[2] - b.a[2]) * rhat[2];
                let one_minus_e = -(-dt / t_s).exp_m1();
                let s1 = one_minus_e / dt;
                let s2 = (t_s * one_minus_e - dt) / dt;
                let w_end = w * (1.0 - one_minus_e) + da * t_s * one_minus_e;
                let w_mean = if exact_heating { proj(a.v_mid, b.v_mid) } else { 0.5 * (w_pair + w_end) };
                (s1 * w - s2 * da, w_mean)
            }
            DragScheme::Linear => (w / t_s, 0.0),
            DragScheme::ImplicitHeating => (w / t_s, proj(a.v_mid, b.v_mid)),
        };
        // ν m_b D_ab / (ρ_a + ρ_b), ν = 3
        let coef = lanes.coef[l];
        for d in 0..3 {
            s.a[d] -= coef * rate * rhat[d];
        }
        if a_is_gas {
            s.du_dt += coef * rate * w_mean;
        }
    }
}

/// One pair of the linear drag operator: the partner's index, `r̂` (from the partner to this
/// particle) and the coefficient `c = ν m_b D_ab / ((ρ_a + ρ_b) t_s)` [1/time], so that the
/// drag on this particle is `-c ((v_a - v_b)·r̂) r̂`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DragPair {
    /// Partner index in its own phase.
    pub j: u32,
    /// Unit vector from the partner to this particle.
    pub rhat: Vec3,
    /// Coefficient [1/time].
    pub c: f64,
}

/// What a pair needs, beside its particles' [`PairMedium`], to refresh a non-linear stopping
/// time without a neighbour search (kept apart from [`DragPair`], which the solver's
/// iterations stream through).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairState {
    /// `c t_s = ν m_b D_ab / (ρ_a + ρ_b)`: the coefficient without the stopping time.
    pub geom: f64,
}

/// The gas and dust a pair's stopping time sees, from its two particles (looked up again at
/// each refresh rather than stored with every pair).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairMedium {
    /// Gas density of the pair ([`pair_gas_density`]).
    pub rho_g: f64,
    /// Dust density of the pair.
    pub rho_d: f64,
    /// Gas isothermal sound speed of the pair.
    pub c_iso: f64,
}

impl PairMedium {
    /// The medium of a pair from its gas particle's density and sound speed and its dust
    /// particle's density and gas density at its site, as [`pair_gas_density`] chooses.
    #[inline]
    pub fn of(prm: &DragParams, gas_rho: f64, c_iso: f64, dust_rho: f64, dust_site_rho: f64) -> Self {
        PairMedium { rho_g: gas_density_choice(prm, gas_rho, dust_site_rho), rho_d: dust_rho, c_iso }
    }
}

impl DragPair {
    /// The same pair seen from the partner: `r̂` reversed and this particle's mass `m_self`
    /// in place of the partner's `m_partner`.
    pub fn reversed(&self, st: &PairState, j: u32, m_self: f64, m_partner: f64) -> (DragPair, PairState) {
        let f = m_self / m_partner;
        (
            DragPair { j, rhat: [-self.rhat[0], -self.rhat[1], -self.rhat[2]], c: self.c * f },
            PairState { geom: st.geom * f },
        )
    }
}

/// A pair's coefficient `c = geom / t_s` along `rhat` ([`DragPair::c`], `geom` its
/// [`PairState::geom`]) with the stopping time at relative velocity `dv` (pairs whose t_s is
/// infinite get `c = 0`), and its Newton coefficient `c (1 + d ln c/d ln w)`, the derivative of
/// its drag `c(w) w` along r̂ with respect to the projected relative velocity `w`
/// ([`speed_exponent`]).
#[inline]
pub fn refreshed_coefficient(
    rhat: Vec3,
    geom: f64,
    md: &PairMedium,
    dv: Vec3,
    grain: &Grain,
    prm: &DragParams,
) -> (f64, f64) {
    let speed = match prm.drag_speed {
        DragSpeed::Projected => crate::vec3::dot(dv, rhat).abs(),
        DragSpeed::Full => crate::vec3::norm(dv),
    };
    let (t_s, regime) = stopping_time(prm, grain, md.rho_g, md.rho_d, md.c_iso, speed);
    let c = if t_s.is_finite() { geom / t_s } else { 0.0 };
    (c, c * (1.0 + speed_exponent(regime, speed, md.c_iso)))
}

/// One chunk of pairs for [`refreshed_coefficients`], as a struct of arrays: each pair's r̂,
/// geometry, medium and relative velocity (lanes past the chunk's count hold any finite values).
#[derive(Clone, Copy, Debug)]
pub struct RefreshLanes {
    /// Unit vectors r̂, component by component.
    pub rhat: [[f64; LANES]; 3],
    /// Relative velocities, component by component.
    pub dv: [[f64; LANES]; 3],
    /// [`PairState::geom`].
    pub geom: [f64; LANES],
    /// [`PairMedium::rho_g`].
    pub rho_g: [f64; LANES],
    /// [`PairMedium::rho_d`].
    pub rho_d: [f64; LANES],
    /// [`PairMedium::c_iso`].
    pub c_iso: [f64; LANES],
}

impl Default for RefreshLanes {
    /// Every lane a harmless finite pair (unit densities and sound speed, at rest).
    fn default() -> Self {
        let one = [1.0; LANES];
        RefreshLanes { rhat: [one; 3], dv: [[0.0; LANES]; 3], geom: one, rho_g: one, rho_d: one, c_iso: one }
    }
}

impl RefreshLanes {
    /// Put pair `(rhat, geom, md, dv)` into lane `l`.
    #[inline(always)]
    pub fn set(&mut self, l: usize, rhat: Vec3, geom: f64, md: &PairMedium, dv: Vec3) {
        for d in 0..3 {
            self.rhat[d][l] = rhat[d];
            self.dv[d][l] = dv[d];
        }
        self.geom[l] = geom;
        self.rho_g[l] = md.rho_g;
        self.rho_d[l] = md.rho_d;
        self.c_iso[l] = md.c_iso;
    }
}

/// [`refreshed_coefficient`] of the first `count` lanes of `p`, bit for bit, into `c` and
/// `jac`. Where every pair is in the Epstein regime (the disc's case), the lanes are computed
/// side by side without branches, as SIMD (six divisions and a square root a pair, eight at a
/// time); other laws and regimes take the scalar path lane by lane.
#[inline]
pub fn refreshed_coefficients(
    p: &RefreshLanes,
    count: usize,
    grain: &Grain,
    prm: &DragParams,
    c: &mut [f64; LANES],
    jac: &mut [f64; LANES],
) {
    let epstein_lanes = match prm.law {
        DragLaw::Epstein => true,
        DragLaw::EpsteinStokes => {
            let mut all = true;
            for l in 0..LANES {
                all &= l >= count || epstein_regime(prm, grain, p.rho_g[l]);
            }
            all
        }
        _ => false,
    };
    let pair = |l: usize| ([p.dv[0][l], p.dv[1][l], p.dv[2][l]], [p.rhat[0][l], p.rhat[1][l], p.rhat[2][l]]);
    if !epstein_lanes {
        for l in 0..count {
            let md = PairMedium { rho_g: p.rho_g[l], rho_d: p.rho_d[l], c_iso: p.c_iso[l] };
            let (dv, r) = pair(l);
            (c[l], jac[l]) = refreshed_coefficient(r, p.geom[l], &md, dv, grain, prm);
        }
        return;
    }
    for l in 0..LANES {
        // `refreshed_coefficient` in the Epstein regime, without its branches
        let (dv, r) = pair(l);
        let speed = match prm.drag_speed {
            DragSpeed::Projected => crate::vec3::dot(dv, r).abs(),
            DragSpeed::Full => crate::vec3::norm(dv),
        };
        let t_s = epstein(prm, grain, p.rho_g[l] + p.rho_d[l], p.c_iso[l], speed).0;
        c[l] = if t_s.is_finite() { p.geom[l] / t_s } else { 0.0 };
        jac[l] = c[l] * (1.0 + speed_exponent(Regime::Epstein, speed, p.c_iso[l]));
    }
}

/// The pairs of the linear drag operator of particle `a` ([`DragScheme::Linear`] with t_s from
/// `v_ref`), for partners `nb` given with their indices; with the reconstruction, each pair's
/// limited mid-point correction `MC(S_a, S_b)` of its relative velocity [length/time] in
/// `recon` (untouched without: the solver's pairs carry nothing they do not use). The pairs are
/// appended to what `out`, `state` and `recon` hold (one group's particles share them).
pub fn drag_pairs<'a, K: Kernel>(
    a: &DragView,
    nb: impl IntoIterator<Item = (u32, &'a DragView)>,
    a_is_gas: bool,
    grain: &Grain,
    prm: &DragParams,
    out: &mut Vec<DragPair>,
    state: &mut Vec<PairState>,
    recon: &mut Vec<f64>,
) {
    let pair = PairContext { a, a_is_gas, grain, prm };
    // the lanes' Epstein stopping time is the pair's in that regime with the projected speed
    let epstein_lanes =
        matches!(prm.law, DragLaw::Epstein | DragLaw::EpsteinStokes) && prm.drag_speed == DragSpeed::Projected;
    for_each_chunk(nb, (0, &NO_PARTNER), |chunk, count| {
        let views: [&DragView; LANES] = std::array::from_fn(|l| chunk[l].1);
        let lanes = PairLanes::new::<K>(&pair, &views, count, true);
        for (l, &(j, b)) in chunk.iter().take(count).enumerate() {
            if !lanes.valid[l] {
                continue;
            }
            let rhat = lanes.rhat[l];
            let t_s = if epstein_lanes && lanes.is_epstein[l] {
                lanes.t_epstein[l]
            } else {
                let dv = crate::vec3::sub(a.v_ref, b.v_ref);
                let speed = match prm.drag_speed {
                    DragSpeed::Projected => crate::vec3::dot(dv, rhat).abs(),
                    DragSpeed::Full => crate::vec3::norm(dv),
                };
                let (gas, dust) = if a_is_gas { (a, b) } else { (b, a) };
                stopping_time(prm, grain, pair_gas_density(prm, gas, dust), dust.rho, gas.c_iso, speed).0
            };
            if t_s.is_finite() {
                if prm.reconstruct {
                    let dx = [a.x[0] - b.x[0], a.x[1] - b.x[1], a.x[2] - b.x[2]];
                    recon
                        .push(mc_limiter(project_gradient(&a.grad_v, dx, rhat), project_gradient(&b.grad_v, dx, rhat)));
                }
                let geom = lanes.coef[l];
                out.push(DragPair { j, rhat, c: geom / t_s });
                state.push(PairState { geom });
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{Cubic, Quintic};
    use std::f64::consts::PI;

    fn params(law: DragLaw) -> DragParams {
        DragParams {
            nonlinear_solver: NonlinearSolver::Newton,
            law,
            k: 0.35,
            t_s: 0.1,
            epstein_prefactor: (8.0 / PI).sqrt(),
            s_eff: S_EFF_CGS,
            reconstruct: false,
            drag_speed: DragSpeed::Projected,
            gas_density: GasDensity::Pair,
        }
    }

    use crate::special::erf;

    /// RMS over 0 < Δv/c ≤ 10 of Kwok's t_s/t_s(0) against the exact free-molecular value
    /// `prefactor / (ψ H(ψ))` (PHYSICS.md §3.1).
    fn kwok_rms(prefactor: f64) -> f64 {
        let prm = params(DragLaw::Epstein);
        let grain = Grain { size: 0.1, density: 1.0 };
        let (rho_g, c) = (1e-13, 1.0);
        let t0 = stopping_time(&prm, &grain, rho_g, 0.0, c, 0.0).0;
        let (mut sum, n) = (0.0, 1000);
        for i in 1..=n {
            let dv = 10.0 * c * i as f64 / n as f64;
            let psi = dv / (std::f64::consts::SQRT_2 * c);
            let hh = (1.0 / psi + 0.5 / psi.powi(3)) * (-psi * psi).exp()
                + (1.0 + 1.0 / (psi * psi) - 0.25 / psi.powi(4)) * PI.sqrt() * erf(psi);
            let exact = prefactor / (psi * hh);
            let kwok = stopping_time(&prm, &grain, rho_g, 0.0, c, dv).0 / t0;
            sum += (kwok - exact).powi(2);
        }
        (sum / n as f64).sqrt()
    }

    /// Supersonic Epstein: Kwok's interpolation against the exact free-molecular drag at Mach
    /// 0–10. Phantom's bound 3.9e-3 holds against Phantom's reference, whose prefactor
    /// `20/(3 sqrt(2π))` is 0.27% below the exact 8/3 (measured 3.87e-3); against the exact
    /// reference Kwok's formula deviates by 5.03e-3 RMS (measured), bounded here at 5.1e-3.
    #[test]
    fn kwok_against_exact_epstein() {
        let phantom = kwok_rms(20.0 / (3.0 * (2.0 * PI).sqrt()));
        assert!(phantom < 3.9e-3, "rms against Phantom's reference {phantom}");
        let exact = kwok_rms(8.0 / 3.0);
        assert!(exact < 5.1e-3, "rms against the exact reference {exact}");
        let c = 1.0;
        let prm = params(DragLaw::Epstein);
        let grain = Grain { size: 0.1, density: 1.0 };
        // and the limits: Kwok factor 1 at rest, supersonic limit π s² ρ |Δv|² (§3.1)
        assert_eq!(kwok_factor(0.0, c), 1.0);
        let dv = 1e4;
        let t_s = stopping_time(&prm, &grain, 1.0, 0.0, c, dv).0;
        let force_per_mass = dv / t_s; // single grain: F/m_gr with rho = rho_g
        let m_gr = 4.0 / 3.0 * PI * grain.size.powi(3) * grain.density;
        let limit = PI * grain.size.powi(2) * dv * dv / m_gr;
        assert!((force_per_mass / limit - 1.0).abs() < 1e-3);
    }

    #[test]
    fn epstein_prefactor_and_two_fluid_density() {
        let grain = Grain { size: 0.1, density: 3.0 };
        let mut prm = params(DragLaw::Epstein);
        let t_phys = stopping_time(&prm, &grain, 1e-10, 1e-12, 1e4, 0.0).0;
        assert!((t_phys - 3.0 * 0.1 / ((1e-10 + 1e-12) * (8.0 / PI).sqrt() * 1e4)).abs() < 1e-12 * t_phys);
        prm.epstein_prefactor = 1.0;
        let t_legacy = stopping_time(&prm, &grain, 1e-10, 1e-12, 1e4, 0.0).0;
        assert!((t_legacy / t_phys - (8.0 / PI).sqrt()).abs() < 1e-12);
        let k = params(DragLaw::ConstantK);
        assert!((stopping_time(&k, &grain, 1.0, 1.0, 1.0, 0.0).0 - 1.0 / 0.7).abs() < 1e-15);
    }

    /// Continuity across s = 9λ/4 on Phantom's grid (§3.3): neighbouring sizes on a 1001-point
    /// log grid change t_s by less than 6.3%.
    #[test]
    fn epstein_stokes_continuity() {
        let prm = params(DragLaw::EpsteinStokes);
        let c = 0.6e5;
        let (mut saw_epstein, mut saw_stokes) = (false, false);
        for k in 0..11 {
            let rho_g = 10f64.powf(-19.0 + k as f64);
            let mut prev: Option<f64> = None;
            for i in 0..1001 {
                let s = 10f64.powf(-6.0 + 14.0 * i as f64 / 1000.0);
                let (t, r) = stopping_time(&prm, &Grain { size: s, density: 1.0 }, rho_g, 0.0, c, 0.01 * c);
                saw_epstein |= r == Regime::Epstein;
                saw_stokes |= r == Regime::StokesLinear;
                if let Some(p) = prev {
                    // Phantom's measure: |Δt_s| / max; the smooth s² growth of linear Stokes
                    // drag between grid points is itself 6.25%
                    assert!((t - p).abs() / t.max(p) < 6.3e-2, "jump at s = {s}, rho = {rho_g}: {p} -> {t}");
                }
                prev = Some(t);
            }
        }
        assert!(saw_epstein && saw_stokes, "both regimes on the grid");
        // at the switch itself the two laws agree (4s/(9λ) = 1, §3.3)
        let rho_g = 1e-12;
        let s = 2.25 * S_EFF_CGS / rho_g;
        let grain = Grain { size: s, density: 1.0 };
        let e = epstein(&prm, &grain, rho_g, c, 1e-6 * c).0;
        let st = stokes(&prm, &grain, rho_g, rho_g, c, 1e-6 * c).0;
        assert!((e / st - 1.0).abs() < 1e-9, "Epstein {e} vs Stokes {st} at s = 9 lambda / 4");
    }

    /// Each Stokes branch against its formula, at Reynolds numbers inside it.
    #[test]
    fn stokes_branches() {
        let prm = params(DragLaw::Stokes);
        let (rho_g, c) = (1e-9, 1e4);
        let lambda = S_EFF_CGS / rho_g;
        let nu = 0.5 * lambda * (8.0 / PI).sqrt() * c;
        let grain = Grain { size: 100.0, density: 2.0 };
        for (re, regime) in
            [(0.5, Regime::StokesLinear), (30.0, Regime::StokesIntermediate), (5000.0, Regime::StokesQuadratic)]
        {
            let dv = re * nu / (2.0 * grain.size);
            let (t, r) = stopping_time(&prm, &grain, rho_g, 0.0, c, dv);
            assert_eq!(r, regime);
            // T_s = 8 ρ_s s / (3 C_D ρ |Δv|), C_D = 24/Re, 24 Re^-0.6, 0.4349
            let cd: f64 = if re <= 1.0 {
                24.0 / re
            } else if re <= 800.0 {
                24.0 * re.powf(-0.6)
            } else {
                24.0 * 800f64.powf(-0.6)
            };
            let expect = 8.0 * grain.density * grain.size / (3.0 * cd * rho_g * dv);
            assert!((t / expect - 1.0).abs() < 1e-4, "Re = {re}: {t} vs {expect}");
        }
        // continuity at Re = 1 and Re = 800
        for re in [1.0, 800.0] {
            let dv = re * nu / (2.0 * grain.size);
            let below = stopping_time(&prm, &grain, rho_g, 0.0, c, dv * (1.0 - 1e-9)).0;
            let above = stopping_time(&prm, &grain, rho_g, 0.0, c, dv * (1.0 + 1e-9)).0;
            assert!((below / above - 1.0).abs() < 1e-3, "Re = {re}: {below} vs {above}");
        }
    }

    fn dv(x: Vec3, v: Vec3, m: f64, h: f64, rho: f64) -> DragView {
        DragView { x, v, m, h, rho, c_iso: 0.7, v_ref: v, v_mid: v, ..Default::default() }
    }

    /// The pair list reproduces the linear operator of `drag_sums`.
    #[test]
    fn pair_list_matches_linear_sums() {
        let prm = DragParams { s_eff: 1e-3, ..params(DragLaw::Epstein) };
        let grain = Grain { size: 0.01, density: 3.0 };
        let g = dv([0.1, 0.2, 0.0], [1.0, -0.3, 0.2], 0.7, 0.5, 1.3);
        let ds = [
            dv([0.3, -0.1, 0.25], [-0.4, 0.1, 0.9], 0.2, 0.4, 0.6),
            dv([-0.2, 0.3, 0.1], [0.2, 0.5, -0.1], 0.3, 0.45, 0.7),
        ];
        let s = drag_sums::<Cubic>(&g, &ds, true, &grain, &prm, DragScheme::Linear);
        let mut pairs = Vec::new();
        drag_pairs::<Cubic>(
            &g,
            ds.iter().enumerate().map(|(j, d)| (j as u32, d)),
            true,
            &grain,
            &prm,
            &mut pairs,
            &mut Vec::new(),
            &mut Vec::new(),
        );
        let mut a = [0.0; 3];
        for p in &pairs {
            let w = crate::vec3::dot(crate::vec3::sub(g.v, ds[p.j as usize].v), p.rhat);
            for k in 0..3 {
                a[k] -= p.c * w * p.rhat[k];
            }
        }
        for k in 0..3 {
            assert!((a[k] - s.a[k]).abs() < 1e-14 * (1.0 + s.a[k].abs()));
        }
    }

    /// Pair drag: equal and opposite central forces; kinetic energy lost = heat gained.
    #[test]
    fn pair_drag_conserves() {
        for law in [DragLaw::ConstantK, DragLaw::Epstein, DragLaw::Stokes, DragLaw::EpsteinStokes] {
            let prm = DragParams { s_eff: 1e-3, ..params(law) };
            let grain = Grain { size: 0.01, density: 3.0 };
            let g = dv([0.1, 0.2, 0.0], [1.0, -0.3, 0.2], 0.7, 0.5, 1.3);
            let d = dv([0.3, -0.1, 0.25], [-0.4, 0.1, 0.9], 0.2, 0.4, 0.6);
            let sg = drag_sums::<Cubic>(&g, &[d], true, &grain, &prm, DragScheme::Explicit);
            let sd = drag_sums::<Cubic>(&d, &[g], false, &grain, &prm, DragScheme::Explicit);
            for k in 0..3 {
                assert!((g.m * sg.a[k] + d.m * sd.a[k]).abs() < 1e-15, "{law:?}");
            }
            let de_kin = g.m * crate::vec3::dot(g.v, sg.a) + d.m * crate::vec3::dot(d.v, sd.a);
            assert!(de_kin < 0.0);
            assert!((de_kin + g.m * sg.du_dt).abs() < 1e-14, "{law:?} energy");
            assert_eq!(sd.du_dt, 0.0);
            assert_eq!(sg.t_s_min, sd.t_s_min);
        }
    }

    /// With reconstruction the pair force stays equal and opposite, and a linear velocity field
    /// (for which the mid-point velocities agree) feels no drag.
    #[test]
    fn reconstructed_drag_is_antisymmetric_and_exact_for_linear_flow() {
        let prm = DragParams { reconstruct: true, ..params(DragLaw::ConstantK) };
        let grain = Grain { size: 0.01, density: 3.0 };
        let grad = [[0.3, 0.1, 0.0], [0.0, -0.2, 0.05], [0.1, 0.0, 0.4]];
        let field = |x: Vec3| {
            [
                grad[0][0] * x[0] + grad[0][1] * x[1] + grad[0][2] * x[2],
                grad[1][0] * x[0] + grad[1][1] * x[1] + grad[1][2] * x[2],
                grad[2][0] * x[0] + grad[2][1] * x[1] + grad[2][2] * x[2],
            ]
        };
        let (xg, xd) = ([0.1, 0.2, 0.0], [0.3, -0.1, 0.25]);
        let g = DragView { grad_v: grad, v_ref: field(xg), v_mid: field(xg), ..dv(xg, field(xg), 0.7, 0.5, 1.3) };
        let d = DragView { grad_v: grad, v_ref: field(xd), v_mid: field(xd), ..dv(xd, field(xd), 0.2, 0.4, 0.6) };
        let sg = drag_sums::<Cubic>(&g, &[d], true, &grain, &prm, DragScheme::Explicit);
        let sd = drag_sums::<Cubic>(&d, &[g], false, &grain, &prm, DragScheme::Explicit);
        assert!(crate::vec3::norm(sg.a) < 1e-15 && crate::vec3::norm(sd.a) < 1e-15, "{:?}", sg.a);
        // a non-linear perturbation: antisymmetric
        let g2 = DragView { v: [1.0, 0.0, 0.0], ..g };
        let sg = drag_sums::<Cubic>(&g2, &[d], true, &grain, &prm, DragScheme::Explicit);
        let sd = drag_sums::<Cubic>(&d, &[g2], false, &grain, &prm, DragScheme::Explicit);
        for k in 0..3 {
            assert!((g2.m * sg.a[k] + d.m * sd.a[k]).abs() < 1e-15);
        }
        assert!(crate::vec3::norm(sg.a) > 0.0);
        assert_eq!(mc_limiter(1.0, 3.0), 2.0);
        assert_eq!(mc_limiter(1.0, -3.0), 0.0);
        assert_eq!(mc_limiter(-1.0, -1.2), -1.1);
    }

    /// The drag sum over a lattice of partners converges to K Δv / ρ_g (the factor ν = 3 and the
    /// kernel normalisation).
    #[test]
    fn lattice_sum_gives_continuum_drag() {
        let prm = params(DragLaw::ConstantK);
        let grain = Grain { size: 1.0, density: 1.0 };
        let (rho_g, rho_d) = (1.0, 0.5);
        let h = 1.5;
        let mut nb = Vec::new();
        for i in -8..=8 {
            for j in -8..=8 {
                for k in -8..=8 {
                    let x = [i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5];
                    nb.push(DragView { x, m: rho_d, h, rho: rho_d, c_iso: 1.0, ..Default::default() });
                }
            }
        }
        let g = DragView { v: [0.01, 0.0, 0.0], m: 1.0, h, rho: rho_g, c_iso: 1.0, ..Default::default() };
        let s = drag_sums::<Quintic>(&g, &nb, true, &grain, &prm, DragScheme::Explicit);
        let expect = -prm.k * 0.01 / rho_g;
        assert!((s.a[0] / expect - 1.0).abs() < 2e-3, "{} vs {expect}", s.a[0]);
        assert!(s.a[1].abs() < 1e-12 && s.a[2].abs() < 1e-12);
    }

    /// The Newton coefficient's exponent `d ln(1/t_s)/d ln w` against a central difference of
    /// the stopping time itself, in every non-linear regime.
    #[test]
    fn refreshed_coefficients_in_lanes_are_the_scalar_ones_bit_for_bit() {
        // pairs of every regime: subsonic and supersonic Epstein, and (dense gas, short mean
        // free path) the three Stokes regimes, mixed in one chunk and alone
        let grain = Grain { size: 0.1, density: 1.0 };
        let pair = |n: usize| {
            let t = n as f64;
            let d = [t.sin(), (1.3 * t).cos(), 0.4 + 0.1 * t];
            let rhat = crate::vec3::scale(d, 1.0 / crate::vec3::norm(d));
            let dv = [0.3 * t.cos(), -0.2 * t, 1e-3 * (t * t - 3.0)];
            let md =
                PairMedium { rho_g: 10f64.powf((n % 5) as f64 - 2.0), rho_d: 0.3 + 0.01 * t, c_iso: 1.0 + 0.1 * t };
            (rhat, 0.7 + 0.05 * t, md, dv)
        };
        for law in [DragLaw::Epstein, DragLaw::Stokes, DragLaw::EpsteinStokes, DragLaw::ConstantK, DragLaw::ConstantTs]
        {
            for speed in [DragSpeed::Projected, DragSpeed::Full] {
                for s_eff in [1e-9, 1e-3, 1.0] {
                    let prm = DragParams { s_eff, drag_speed: speed, ..params(law) };
                    for (first, count) in [(0, LANES), (3, 5), (8, 1), (11, LANES)] {
                        let mut lanes = RefreshLanes::default();
                        for l in 0..count {
                            let (rhat, geom, md, dv) = pair(first + l);
                            lanes.set(l, rhat, geom, &md, dv);
                        }
                        let (mut c, mut jac) = ([f64::NAN; LANES], [f64::NAN; LANES]);
                        refreshed_coefficients(&lanes, count, &grain, &prm, &mut c, &mut jac);
                        for l in 0..count {
                            let (rhat, geom, md, dv) = pair(first + l);
                            let (c1, j1) = refreshed_coefficient(rhat, geom, &md, dv, &grain, &prm);
                            let what = format!("{law:?}, {speed:?}, s_eff {s_eff}, pair {}", first + l);
                            assert!(c1 > 0.0 && j1 >= c1, "{what}: c {c1}, Newton {j1}");
                            assert_eq!(c[l].to_bits(), c1.to_bits(), "{what}: c {} vs {c1}", c[l]);
                            assert_eq!(jac[l].to_bits(), j1.to_bits(), "{what}: Newton {} vs {j1}", jac[l]);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn speed_exponent_is_the_stopping_times_log_slope() {
        let grain = Grain { size: 0.1, density: 1.0 };
        let cases = [
            (DragLaw::Epstein, 0.1, Regime::Epstein),
            (DragLaw::Epstein, 1.0, Regime::EpsteinSupersonic),
            (DragLaw::Epstein, 10.0, Regime::EpsteinSupersonic),
            (DragLaw::Stokes, 1e-3, Regime::StokesLinear),
            (DragLaw::Stokes, 0.1, Regime::StokesIntermediate),
            (DragLaw::Stokes, 10.0, Regime::StokesQuadratic),
        ];
        for (law, w, regime) in cases {
            let prm = DragParams { s_eff: 1e-3, ..params(law) };
            let ts = |w: f64| stopping_time(&prm, &grain, 1.0, 0.5, 1.0, w);
            let (_, r) = ts(w);
            assert_eq!(r, regime, "{law:?} at w = {w}");
            let eps = 1e-6;
            let slope = -(ts(w * (1.0 + eps)).0.ln() - ts(w * (1.0 - eps)).0.ln()) / (2.0 * eps);
            let e = speed_exponent(r, w, 1.0);
            assert!((e - slope).abs() < 1e-6, "{law:?} at w = {w}: exponent {e} vs slope {slope}");
        }
    }
}
