//! The simulation box: periodic or open in each of x, y, z.
//!
//! Periodic dimensions wrap positions into `[lo, hi)` and use the minimum-image convention for
//! separations; open dimensions let particles go anywhere (`lo`, `hi` are then only nominal and
//! set the box written to snapshots when all particles lie inside it).

use crate::vec3::Vec3;

/// An axis-aligned box with per-dimension periodicity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Domain {
    /// Lower corner \[length\].
    pub lo: Vec3,
    /// Upper corner \[length\].
    pub hi: Vec3,
    /// Periodic in x, y, z.
    pub periodic: [bool; 3],
}

impl Domain {
    /// A box open in every dimension.
    pub fn open(lo: Vec3, hi: Vec3) -> Self {
        Domain { lo, hi, periodic: [false; 3] }
    }

    /// A box periodic in every dimension.
    pub fn periodic(lo: Vec3, hi: Vec3) -> Self {
        Domain { lo, hi, periodic: [true; 3] }
    }

    /// Side lengths \[length\].
    pub fn size(&self) -> Vec3 {
        [self.hi[0] - self.lo[0], self.hi[1] - self.lo[1], self.hi[2] - self.lo[2]]
    }

    /// Wrap a position into the box along periodic dimensions.
    #[inline]
    pub fn wrap(&self, mut x: Vec3) -> Vec3 {
        for d in 0..3 {
            if self.periodic[d] {
                let l = self.hi[d] - self.lo[d];
                let mut s = x[d] - self.lo[d];
                s -= l * (s / l).floor();
                if s >= l {
                    s -= l;
                }
                x[d] = self.lo[d] + s;
            }
        }
        x
    }

    /// Minimum-image separation `a - b`.
    #[inline]
    pub fn separation(&self, a: Vec3, b: Vec3) -> Vec3 {
        let mut dx = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        for d in 0..3 {
            if self.periodic[d] {
                let l = self.hi[d] - self.lo[d];
                dx[d] -= l * (dx[d] / l).round();
            }
        }
        dx
    }

    /// Smallest periodic side length (infinite if no dimension is periodic).
    pub fn min_periodic_size(&self) -> f64 {
        (0..3).filter(|&d| self.periodic[d]).map(|d| self.hi[d] - self.lo[d]).fold(f64::INFINITY, f64::min)
    }

    /// The periodic image shifts (0 or ±L per periodic dimension) a neighbour search must try,
    /// the unshifted one first. No allocation: this runs once per leaf.
    pub fn image_shifts(&self) -> impl Iterator<Item = Vec3> + '_ {
        let n = |d: usize| if self.periodic[d] { 3 } else { 1 };
        let offset = move |d: usize, k: usize| -> f64 {
            let l = self.hi[d] - self.lo[d];
            [0.0, -l, l][k]
        };
        let (nx, ny, nz) = (n(0), n(1), n(2));
        (0..nx * ny * nz).map(move |i| [offset(0, i % nx), offset(1, (i / nx) % ny), offset(2, i / (nx * ny))])
    }
}

/// An inflow and an outflow plane normal to x: particles between them are live, the others are
/// boundary particles that feel no force and move at constant velocity. Upstream of `x_in` a
/// reservoir of boundary particles streams in and becomes live on crossing it; a live particle
/// crossing `x_out` freezes its velocity and streams out (a steady-flow boundary, e.g. a standing
/// shock in its own frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlowBoundary {
    /// Inflow plane \[length\].
    pub x_in: f64,
    /// Outflow plane \[length\].
    pub x_out: f64,
}

impl FlowBoundary {
    /// True if a particle at `x` is live.
    #[inline]
    pub fn is_live(&self, x: Vec3) -> bool {
        x[0] >= self.x_in && x[0] < self.x_out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_and_minimum_image() {
        let d = Domain { lo: [-0.5; 3], hi: [0.5; 3], periodic: [true, true, false] };
        let w = d.wrap([0.7, -0.6, 0.7]);
        assert!((w[0] + 0.3).abs() < 1e-15 && (w[1] - 0.4).abs() < 1e-15 && w[2] == 0.7);
        let s = d.separation([0.45, 0.0, 0.45], [-0.45, 0.0, -0.45]);
        assert!((s[0] + 0.1).abs() < 1e-12 && (s[2] - 0.9).abs() < 1e-12);
        assert_eq!(d.image_shifts().count(), 9);
        assert_eq!(d.image_shifts().next(), Some([0.0; 3]));
    }
}
