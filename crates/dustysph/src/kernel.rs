//! SPH smoothing kernels behind one trait.
//!
//! `W(r, h) = (C_norm / h^3) f(q)`, `q = r/h`, compact support `q < R_kern` (PHYSICS.md §1.1).
//! **h convention:** Phantom's. The M4 cubic spline has support 2h; Wendland kernels are written
//! with h equal to half their support radius (GADGET/SWIFT use H = R_kern h).
//!
//! * M4, M5, M6: Schoenberg (1946) B-splines, Monaghan & Lattanzio (1985), Price (2012, JCP 231, 759).
//! * Wendland C2, C4, C6: Wendland (1995), 3D forms as in Dehnen & Aly (2012, MNRAS 425, 1068) and
//!   Phantom's `kernel_WendlandC*.f90`.
//!
//! Derived quantities (all in code units):
//! * gradient magnitude `F(r, h) = (C_norm / h^4) f'(q)` (≤ 0), `∇_a W_ab = F r̂_ab`;
//! * `∂W/∂h = -(C_norm / h^4) [3 f(q) + q f'(q)]`.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A 3D SPH kernel: dimensionless shape `f(q)`, its derivative, and its constants.
pub trait Kernel: Copy + Send + Sync + 'static {
    /// Human-readable name, e.g. "Cubic spline (M4)".
    const NAME: &'static str;
    /// Compact support radius in units of h (`R_kern`).
    const SUPPORT: f64;
    /// 3D normalisation constant `C_norm`.
    const C_NORM: f64;
    /// Default `h_fact` (Phantom's).
    const DEFAULT_HFACT: f64;
    /// Second moment `<q²> = ∫ q² W dV` in units of h² (PHYSICS.md §1.1); normalises the drag
    /// kernel `D = (C_norm / <q²>) q² f(q) / h³`.
    const Q2_MOMENT: f64;
    /// Shape function `f(q)`, zero for `q >= SUPPORT`.
    fn f(q: f64) -> f64;
    /// Derivative `f'(q)`.
    fn df(q: f64) -> f64;

    /// Kernel value `W(r, h)` [1/length^3].
    #[inline(always)]
    fn w(r: f64, h: f64) -> f64 {
        let h_inv = 1.0 / h;
        Self::C_NORM * h_inv * h_inv * h_inv * Self::f(r * h_inv)
    }
    /// Gradient magnitude `F(r, h) = dW/dr` [1/length^4].
    #[inline(always)]
    fn grad(r: f64, h: f64) -> f64 {
        let h_inv = 1.0 / h;
        Self::C_NORM * h_inv.powi(4) * Self::df(r * h_inv)
    }
    /// Double-hump drag kernel `D(r, h) = C_norm q² f(q) / (<q²> h³)` [1/length^3], normalised to
    /// `∫ D dV = 1` (Laibe & Price 2012a; Phantom `wkern_drag`).
    #[inline(always)]
    fn drag(r: f64, h: f64) -> f64 {
        let h_inv = 1.0 / h;
        let q = r * h_inv;
        Self::C_NORM / Self::Q2_MOMENT * h_inv * h_inv * h_inv * q * q * Self::f(q)
    }
    /// `∂W/∂h` [1/length^4].
    #[inline(always)]
    fn dw_dh(r: f64, h: f64) -> f64 {
        let h_inv = 1.0 / h;
        let q = r * h_inv;
        -Self::C_NORM * h_inv.powi(4) * (3.0 * Self::f(q) + q * Self::df(q))
    }
}

/// `max(x, 0)`: kernels are written with truncated powers `(x)₊^n`, which are zero outside the
/// support without a branch.
#[inline(always)]
fn pos(x: f64) -> f64 {
    x.max(0.0)
}
#[inline(always)]
fn p2(x: f64) -> f64 {
    let t = pos(x);
    t * t
}
#[inline(always)]
fn p3(x: f64) -> f64 {
    let t = pos(x);
    t * t * t
}
#[inline(always)]
fn p4(x: f64) -> f64 {
    let t = pos(x);
    let t2 = t * t;
    t2 * t2
}
#[inline(always)]
fn p5(x: f64) -> f64 {
    let t = pos(x);
    let t2 = t * t;
    t2 * t2 * t
}

/// M4 cubic spline (default), support 2h.
#[derive(Clone, Copy, Debug, Default)]
pub struct Cubic;
impl Kernel for Cubic {
    const NAME: &'static str = "Cubic spline (M4)";
    const SUPPORT: f64 = 2.0;
    const C_NORM: f64 = 1.0 / PI;
    const DEFAULT_HFACT: f64 = 1.2;
    const Q2_MOMENT: f64 = 0.9;
    #[inline(always)]
    fn f(q: f64) -> f64 {
        // Schoenberg truncated-power form: branch-free, so the neighbour loops vectorise
        0.25 * p3(2.0 - q) - p3(1.0 - q)
    }
    #[inline(always)]
    fn df(q: f64) -> f64 {
        -0.75 * p2(2.0 - q) + 3.0 * p2(1.0 - q)
    }
}

/// M5 quartic spline, support 2.5h.
#[derive(Clone, Copy, Debug, Default)]
pub struct Quartic;
impl Kernel for Quartic {
    const NAME: &'static str = "Quartic spline (M5)";
    const SUPPORT: f64 = 2.5;
    const C_NORM: f64 = 1.0 / (20.0 * PI);
    const DEFAULT_HFACT: f64 = 1.1;
    const Q2_MOMENT: f64 = 23.0 / 20.0;
    #[inline(always)]
    fn f(q: f64) -> f64 {
        p4(2.5 - q) - 5.0 * p4(1.5 - q) + 10.0 * p4(0.5 - q)
    }
    #[inline(always)]
    fn df(q: f64) -> f64 {
        -4.0 * (p3(2.5 - q) - 5.0 * p3(1.5 - q) + 10.0 * p3(0.5 - q))
    }
}

/// M6 quintic spline, support 3h.
#[derive(Clone, Copy, Debug, Default)]
pub struct Quintic;
impl Kernel for Quintic {
    const NAME: &'static str = "Quintic spline (M6)";
    const SUPPORT: f64 = 3.0;
    const C_NORM: f64 = 1.0 / (120.0 * PI);
    const DEFAULT_HFACT: f64 = 1.0;
    const Q2_MOMENT: f64 = 7.0 / 5.0;
    #[inline(always)]
    fn f(q: f64) -> f64 {
        p5(3.0 - q) - 6.0 * p5(2.0 - q) + 15.0 * p5(1.0 - q)
    }
    #[inline(always)]
    fn df(q: f64) -> f64 {
        -5.0 * (p4(3.0 - q) - 6.0 * p4(2.0 - q) + 15.0 * p4(1.0 - q))
    }
}

/// Wendland C2 (3D form), support 2h.
#[derive(Clone, Copy, Debug, Default)]
pub struct WendlandC2;
impl Kernel for WendlandC2 {
    const NAME: &'static str = "Wendland C2";
    const SUPPORT: f64 = 2.0;
    const C_NORM: f64 = 21.0 / (16.0 * PI);
    const DEFAULT_HFACT: f64 = 1.3;
    const Q2_MOMENT: f64 = 0.8;
    #[inline(always)]
    fn f(q: f64) -> f64 {
        let t = pos(1.0 - 0.5 * q);
        t * t * t * t * (2.0 * q + 1.0)
    }
    #[inline(always)]
    fn df(q: f64) -> f64 {
        let t = pos(1.0 - 0.5 * q);
        -5.0 * q * t * t * t
    }
}

/// Wendland C4 (3D form), support 2h.
#[derive(Clone, Copy, Debug, Default)]
pub struct WendlandC4;
impl Kernel for WendlandC4 {
    const NAME: &'static str = "Wendland C4";
    const SUPPORT: f64 = 2.0;
    const C_NORM: f64 = 495.0 / (256.0 * PI);
    const DEFAULT_HFACT: f64 = 1.5;
    const Q2_MOMENT: f64 = 8.0 / 13.0;
    #[inline(always)]
    fn f(q: f64) -> f64 {
        let t = pos(1.0 - 0.5 * q);
        t.powi(6) * (35.0 / 12.0 * q * q + 3.0 * q + 1.0)
    }
    #[inline(always)]
    fn df(q: f64) -> f64 {
        let t = pos(1.0 - 0.5 * q);
        -14.0 / 3.0 * q * (1.0 + 2.5 * q) * t.powi(5)
    }
}

/// Wendland C6 (3D form), support 2h.
#[derive(Clone, Copy, Debug, Default)]
pub struct WendlandC6;
impl Kernel for WendlandC6 {
    const NAME: &'static str = "Wendland C6";
    const SUPPORT: f64 = 2.0;
    const C_NORM: f64 = 1365.0 / (512.0 * PI);
    const DEFAULT_HFACT: f64 = 1.6;
    const Q2_MOMENT: f64 = 0.5;
    #[inline(always)]
    fn f(q: f64) -> f64 {
        let t = pos(1.0 - 0.5 * q);
        t.powi(8) * (4.0 * q * q * q + 6.25 * q * q + 4.0 * q + 1.0)
    }
    #[inline(always)]
    fn df(q: f64) -> f64 {
        let t = pos(1.0 - 0.5 * q);
        -5.5 * q * t.powi(7) * (4.0 * q * q + 3.5 * q + 1.0)
    }
}

/// The kernel chosen at run time (`sph.kernel`). The engine matches on it once per loop
/// ([`with_kernel!`](crate::with_kernel)) and runs a loop monomorphised for that kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KernelChoice {
    /// M4 cubic spline.
    #[default]
    Cubic,
    /// M5 quartic spline.
    Quartic,
    /// M6 quintic spline.
    Quintic,
    /// Wendland C2.
    WendlandC2,
    /// Wendland C4.
    WendlandC4,
    /// Wendland C6.
    WendlandC6,
}

impl KernelChoice {
    /// All choices, in the order `params` lists them.
    pub const ALL: [KernelChoice; 6] = [
        KernelChoice::Cubic,
        KernelChoice::Quartic,
        KernelChoice::Quintic,
        KernelChoice::WendlandC2,
        KernelChoice::WendlandC4,
        KernelChoice::WendlandC6,
    ];
    /// Support radius in units of h.
    pub fn support(self) -> f64 {
        crate::with_kernel!(self, K => K::SUPPORT)
    }
    /// Default h_fact.
    pub fn default_hfact(self) -> f64 {
        crate::with_kernel!(self, K => K::DEFAULT_HFACT)
    }
    /// Human-readable name.
    pub fn name(self) -> &'static str {
        crate::with_kernel!(self, K => K::NAME)
    }
}

/// Run `$body` with `$K` bound to the kernel type selected by `$choice`.
#[macro_export]
macro_rules! with_kernel {
    ($choice:expr, $K:ident => $body:expr) => {
        match $choice {
            $crate::kernel::KernelChoice::Cubic => {
                type $K = $crate::kernel::Cubic;
                $body
            }
            $crate::kernel::KernelChoice::Quartic => {
                type $K = $crate::kernel::Quartic;
                $body
            }
            $crate::kernel::KernelChoice::Quintic => {
                type $K = $crate::kernel::Quintic;
                $body
            }
            $crate::kernel::KernelChoice::WendlandC2 => {
                type $K = $crate::kernel::WendlandC2;
                $body
            }
            $crate::kernel::KernelChoice::WendlandC4 => {
                type $K = $crate::kernel::WendlandC4;
                $body
            }
            $crate::kernel::KernelChoice::WendlandC6 => {
                type $K = $crate::kernel::WendlandC6;
                $body
            }
        }
    };
}

#[cfg(test)]
mod tests {
    //! One generic suite run over every kernel.
    use super::*;

    /// 4π ∫ W q² dq by composite Simpson with n intervals.
    fn normalisation<K: Kernel>() -> f64 {
        let n = 20_000;
        let dq = K::SUPPORT / n as f64;
        let mut s = 0.0;
        for i in 0..=n {
            let q = i as f64 * dq;
            let wgt = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            s += wgt * K::f(q) * q * q;
        }
        4.0 * PI * K::C_NORM * s * dq / 3.0
    }

    fn suite<K: Kernel>(f0: f64, q2_moment: f64, neighbours: f64) {
        // normalisation integral = 1 (a wrong pi or factor 2 in C_norm fails by far)
        let norm = normalisation::<K>();
        assert!((norm - 1.0).abs() < 1e-10, "{}: normalisation {norm}", K::NAME);
        // derivative against central finite differences
        for i in 1..200 {
            let q = i as f64 * K::SUPPORT / 200.0 + 1e-3;
            let eps = 1e-6;
            let fd = (K::f(q + eps) - K::f(q - eps)) / (2.0 * eps);
            assert!((fd - K::df(q)).abs() < 1e-6 * (1.0 + K::df(q).abs()), "{} df at q={q}", K::NAME);
        }
        // dW/dh against finite differences in h
        let (r, h) = (0.7, 0.9);
        let fd = (K::w(r, h + 1e-7) - K::w(r, h - 1e-7)) / 2e-7;
        assert!((fd - K::dw_dh(r, h)).abs() < 1e-6, "{} dW/dh", K::NAME);
        // self-contribution f(0) and compact support
        assert!((K::f(0.0) - f0).abs() < 1e-12, "{}: f(0) = {}", K::NAME, K::f(0.0));
        assert_eq!(K::f(K::SUPPORT), 0.0);
        assert_eq!(K::df(K::SUPPORT + 0.1), 0.0);
        assert!(K::f(K::SUPPORT - 1e-3) > 0.0);
        // second moment <q^2> (PHYSICS.md §1.1)
        let n = 20_000;
        let dq = K::SUPPORT / n as f64;
        let m2: f64 = (0..n)
            .map(|i| {
                let q = (i as f64 + 0.5) * dq;
                4.0 * PI * K::C_NORM * K::f(q) * q.powi(4) * dq
            })
            .sum();
        assert!((m2 - q2_moment).abs() < 1e-6, "{}: <q^2> = {m2}", K::NAME);
        assert_eq!(K::Q2_MOMENT, q2_moment);
        // the drag kernel integrates to 1 and vanishes at r = 0
        let n = 20_000;
        let dq = K::SUPPORT / n as f64;
        let h = 0.7;
        let d_int: f64 = (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dq * h;
                4.0 * PI * r * r * K::drag(r, h) * dq * h
            })
            .sum();
        assert!((d_int - 1.0).abs() < 1e-6, "{}: drag kernel integral {d_int}", K::NAME);
        assert_eq!(K::drag(0.0, h), 0.0);
        // neighbour number at the default h_fact
        let nn = 4.0 * PI / 3.0 * (K::SUPPORT * K::DEFAULT_HFACT).powi(3);
        assert!((nn - neighbours).abs() < 1.0, "{}: {nn} neighbours", K::NAME);
    }

    #[test]
    fn cubic() {
        suite::<Cubic>(1.0, 0.9, 57.9);
    }
    #[test]
    fn quartic() {
        suite::<Quartic>(115.0 / 8.0, 23.0 / 20.0, 87.1);
    }
    #[test]
    fn quintic() {
        suite::<Quintic>(66.0, 7.0 / 5.0, 113.0);
    }
    #[test]
    fn wendland_c2() {
        suite::<WendlandC2>(1.0, 0.8, 73.6);
    }
    #[test]
    fn wendland_c4() {
        suite::<WendlandC4>(1.0, 8.0 / 13.0, 113.0);
    }
    #[test]
    fn wendland_c6() {
        suite::<WendlandC6>(1.0, 0.5, 137.0);
    }
    #[test]
    fn dispatch_matches_types() {
        for k in KernelChoice::ALL {
            assert!(k.support() >= 2.0 && k.default_hfact() >= 1.0 && !k.name().is_empty());
        }
    }
}
