//! Fixed-width lanes for the neighbour sums, so that the compiler vectorises them.
//!
//! A sum over neighbours written as one running total is a chain of dependent additions that
//! the compiler may not reorder (floating-point addition is not associative), so it stays
//! scalar. The hot sums here instead keep `LANES` partial sums, one per position in a chunk of
//! `LANES` neighbours, and add the partial sums in a fixed order at the end: the compiler then
//! turns each chunk into SIMD instructions (AVX-512 holds 8 `f64`), and the result depends only
//! on the neighbour list, never on the thread count. The neighbour arrays are padded to a
//! multiple of `LANES` with massless points far away, whose terms are exactly zero.

/// Width of a chunk: 8 `f64` fill an AVX-512 register (two AVX2 or four SSE2 registers).
pub const LANES: usize = 8;

/// Coordinate of a padding point: far enough that every kernel and softening vanishes, small
/// enough that its square stays finite.
pub const FAR: f64 = 1e100;

/// The sum of the partial sums, in lane order.
#[inline(always)]
pub fn total(partial: &[f64; LANES]) -> f64 {
    partial.iter().sum()
}

/// Call `f(chunk, count)` on the items of `items` taken `LANES` at a time, in order: the first
/// `count` entries of `chunk` are the next items (`count` is `LANES` except for the last chunk);
/// the entries past them are unspecified (`fill` or earlier items), for `f` to mask or pad.
#[inline(always)]
pub fn for_each_chunk<T: Copy>(items: impl IntoIterator<Item = T>, fill: T, mut f: impl FnMut(&[T; LANES], usize)) {
    let mut chunk = [fill; LANES];
    let mut count = 0;
    for item in items {
        chunk[count] = item;
        count += 1;
        if count == LANES {
            f(&chunk, LANES);
            count = 0;
        }
    }
    if count > 0 {
        f(&chunk, count);
    }
}

/// Number of padding entries that bring `n` to a multiple of `LANES`.
#[inline(always)]
pub fn padding(n: usize) -> usize {
    (LANES - n % LANES) % LANES
}

/// Neighbour positions and masses, struct of arrays, padded to a multiple of `LANES`.
#[derive(Clone, Debug, Default)]
pub struct Neighbours {
    /// x coordinates.
    pub x: Vec<f64>,
    /// y coordinates.
    pub y: Vec<f64>,
    /// z coordinates.
    pub z: Vec<f64>,
    /// Masses (0 for padding).
    pub m: Vec<f64>,
}

impl Neighbours {
    /// The points `pos` with masses `m`, padded.
    pub fn from_points(pos: &[crate::vec3::Vec3], m: &[f64]) -> Self {
        let mut nb = Neighbours::default();
        for (p, &mb) in pos.iter().zip(m) {
            nb.push(*p, mb);
        }
        nb.pad();
        nb
    }

    /// Empty the set, keeping its memory.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.m.clear();
    }

    /// Append one point.
    #[inline]
    pub fn push(&mut self, p: crate::vec3::Vec3, m: f64) {
        self.x.push(p[0]);
        self.y.push(p[1]);
        self.z.push(p[2]);
        self.m.push(m);
    }

    /// Pad to a multiple of `LANES` with massless points at `FAR`.
    pub fn pad(&mut self) {
        for _ in 0..padding(self.x.len()) {
            self.push([FAR; 3], 0.0);
        }
    }

    /// Number of entries, padding included.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True if there is no entry.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_reaches_a_multiple_of_the_width() {
        for n in 0..3 * LANES {
            assert_eq!((n + padding(n)) % LANES, 0);
            assert!(padding(n) < LANES);
        }
        let nb = Neighbours::from_points(&[[1.0, 2.0, 3.0]; 3], &[1.0; 3]);
        assert_eq!(nb.len(), LANES);
        assert_eq!(nb.m.iter().filter(|&&m| m == 0.0).count(), LANES - 3);
        assert!((FAR * FAR).is_finite());
    }
}
