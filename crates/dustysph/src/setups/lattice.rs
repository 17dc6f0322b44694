//! Particle lattices filling a box: simple cubic and close-packed (face-centred cubic).

use crate::config::Lattice;
use crate::vec3::Vec3;

/// Points of a lattice filling `[lo, hi)` with about `n_x` particles across x. Counts in y and z
/// are rounded so that the lattice is exactly periodic in the box. Returns the points and the
/// volume per particle.
pub fn fill_box(lo: Vec3, hi: Vec3, n_x: usize, lattice: Lattice) -> (Vec<Vec3>, f64) {
    let size = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let mut pts = Vec::new();
    match lattice {
        Lattice::Cubic => {
            let dx = size[0] / n_x as f64;
            let n = [n_x, ((size[1] / dx).round() as usize).max(1), ((size[2] / dx).round() as usize).max(1)];
            let d = [size[0] / n[0] as f64, size[1] / n[1] as f64, size[2] / n[2] as f64];
            for k in 0..n[2] {
                for j in 0..n[1] {
                    for i in 0..n[0] {
                        pts.push([
                            lo[0] + (i as f64 + 0.5) * d[0],
                            lo[1] + (j as f64 + 0.5) * d[1],
                            lo[2] + (k as f64 + 0.5) * d[2],
                        ]);
                    }
                }
            }
        }
        Lattice::Fcc => {
            // face-centred cubic: cubic cells of side a with 4 points; 2 particle layers per
            // cell along x
            let cells_x = (n_x / 2).max(1);
            let a = size[0] / cells_x as f64;
            let n = [cells_x, ((size[1] / a).round() as usize).max(1), ((size[2] / a).round() as usize).max(1)];
            let c = [size[0] / n[0] as f64, size[1] / n[1] as f64, size[2] / n[2] as f64];
            let basis = [[0.25, 0.25, 0.25], [0.75, 0.75, 0.25], [0.75, 0.25, 0.75], [0.25, 0.75, 0.75]];
            for k in 0..n[2] {
                for j in 0..n[1] {
                    for i in 0..n[0] {
                        for b in basis {
                            pts.push([
                                lo[0] + (i as f64 + b[0]) * c[0],
                                lo[1] + (j as f64 + b[1]) * c[1],
                                lo[2] + (k as f64 + b[2]) * c[2],
                            ]);
                        }
                    }
                }
            }
        }
        Lattice::ClosePacked => {
            // hexagonal close packing (Phantom's `closepacked`): rows along x at spacing dx,
            // rows in y at dx √3/2 shifted by dx/2 on alternate rows, layers in z at dx √(2/3)
            // shifted by (dx/2, dy/3) on alternate layers; even row and layer counts keep the
            // lattice periodic, and the y and z spacings are adjusted to fill the box exactly
            let dx = size[0] / n_x as f64;
            let even = |x: f64| ((x / 2.0).round() as usize).max(1) * 2;
            let ny = even(size[1] / (dx * 3f64.sqrt() / 2.0));
            let nz = even(size[2] / (dx * (2.0f64 / 3.0).sqrt()));
            let (dy, dz) = (size[1] / ny as f64, size[2] / nz as f64);
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..n_x {
                        let x_shift = 0.5 * ((j + k) % 2) as f64;
                        let y_shift = if k % 2 == 1 { 1.0 / 3.0 } else { 0.0 };
                        pts.push([
                            lo[0] + (i as f64 + 0.25 + x_shift) * dx,
                            lo[1] + (j as f64 + 0.25 + y_shift) * dy,
                            lo[2] + (k as f64 + 0.5) * dz,
                        ]);
                    }
                }
            }
        }
    }
    let vol = size[0] * size[1] * size[2] / pts.len() as f64;
    (pts, vol)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_volumes() {
        let (p, v) = fill_box([0.0; 3], [1.0; 3], 8, Lattice::Cubic);
        assert_eq!(p.len(), 512);
        assert!((v - 1.0 / 512.0).abs() < 1e-15);
        let (p, v) = fill_box([0.0; 3], [1.0, 0.5, 0.5], 8, Lattice::Fcc);
        assert_eq!(p.len(), 4 * 4 * 2 * 2);
        assert!((v * p.len() as f64 - 0.25).abs() < 1e-14);
        // a box that holds the hexagonal lattice exactly: every particle has twelve nearest
        // neighbours at distance dx (periodic minimum image)
        let dx = 1.0 / 8.0;
        let size = [1.0, 4.0 * dx * 3f64.sqrt() / 2.0, 4.0 * dx * (2.0f64 / 3.0).sqrt()];
        let (p, v) = fill_box([0.0; 3], size, 8, Lattice::ClosePacked);
        assert_eq!(p.len(), 8 * 4 * 4);
        assert!((v - dx.powi(3) / 2f64.sqrt()).abs() < 1e-15, "close packing: volume dx^3/sqrt(2)");
        for x0 in [p[0], p[37], p[101]] {
            let near = p.iter().filter(|q| {
                let d2: f64 = (0..3)
                    .map(|d| {
                        let mut s = q[d] - x0[d];
                        s -= size[d] * (s / size[d]).round();
                        s * s
                    })
                    .sum();
                d2 > 0.0 && (d2.sqrt() - dx).abs() < 1e-9
            });
            assert_eq!(near.count(), 12);
        }
    }
}
