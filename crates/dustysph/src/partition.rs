//! Sharing divided particles out along the space-filling curve (issue 7, stage 2): keys in a
//! box common to all ranks, cut keys that balance the measured work, the migration of
//! particles to the rank that owns their key, and the rule for when to cut again.
//!
//! The decomposition of Warren & Salmon (1993) and GADGET-2 (Springel 2005, MNRAS 364, 1105,
//! §5.1): the Morton curve through the common box orders every particle of every rank; rank r
//! owns the keys in `[cut_r, cut_{r+1})`. The cuts are found by bisection on the key, each
//! round one all-gather of every rank's work below the candidate cuts (`size - 1` words), so
//! they balance the work to one particle's weight with no rank ever holding all keys, and are
//! the same on every rank and for any initial distribution of the particles (sums in rank
//! order). With individual time steps the weight of a particle is its measured cost, e.g.
//! its updates per step end.

use crate::comm::{Team, Words};
use crate::tree::morton_keys_in;
use crate::vec3::Vec3;

/// The box enclosing every rank's positions (collective): the frame of the common keys.
pub fn common_box(team: &Team, x: &[Vec3]) -> (Vec3, Vec3) {
    let (lo, hi) = crate::tree::bounding_box(x);
    let all = team.all_gather(&[lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]]);
    let mut b = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for w in &all {
        for d in 0..3 {
            b.0[d] = b.0[d].min(w[d]);
            b.1[d] = b.1[d].max(w[3 + d]);
        }
    }
    b
}

/// The Morton keys of `x` in the box common to all ranks (collective).
pub fn common_keys(team: &Team, x: &[Vec3]) -> Vec<u64> {
    let (lo, hi) = common_box(team, x);
    morton_keys_in(x, lo, hi)
}

/// Where the curve is cut: rank r owns the keys `k` with `at[r] <= k < at[r + 1]` (`at[0]`
/// is 0, and the last rank owns every key from its cut up).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Cuts {
    /// The first key of each rank.
    pub at: Vec<u64>,
}

impl Cuts {
    /// The rank that owns `key`.
    pub fn owner(&self, key: u64) -> usize {
        self.at.partition_point(|&c| c <= key) - 1
    }
}

/// Cuts of the curve that share the total weight equally (collective): `keys` and `weights`
/// are this rank's particles' (any order). Each cut is the smallest key with at least
/// `r/size` of the total weight below it, found by 64 rounds of bisection on the key, each
/// one all-gather of `size - 1` words. With whole-number weights (counts of updates) every sum
/// is exact, so the cuts do not depend on how the particles were distributed before; with
/// fractional weights, only to rounding.
pub fn balanced_cuts(team: &Team, keys: &[u64], weights: &[f64]) -> Cuts {
    let size = team.size();
    // this rank's weight below any key: prefix sums in key order
    let mut sorted: Vec<(u64, f64)> = keys.iter().copied().zip(weights.iter().copied()).collect();
    sorted.sort_by_key(|&(k, _)| k);
    let prefix: Vec<f64> = std::iter::once(0.0)
        .chain(sorted.iter().scan(0.0, |s, &(_, w)| {
            *s += w;
            Some(*s)
        }))
        .collect();
    let below = |cuts: &[u64]| -> Vec<f64> {
        // every rank's weight below each candidate, summed in rank order
        let mine: Vec<f64> = cuts.iter().map(|&c| prefix[sorted.partition_point(|&(k, _)| k < c)]).collect();
        let all = team.all_gather(&mine);
        (0..cuts.len()).map(|i| all.iter().map(|w| w[i]).sum()).collect()
    };
    let total: f64 = team.all_gather(&[prefix[sorted.len()]]).iter().map(|w| w[0]).sum();
    let targets: Vec<f64> = (1..size).map(|r| total * r as f64 / size as f64).collect();
    // for each cut, the smallest key c with weight(< c) >= target: bisect on [lo, hi]
    let (mut lo, mut hi) = (vec![0u64; size - 1], vec![u64::MAX; size - 1]);
    while lo.iter().zip(&hi).any(|(l, h)| l < h) {
        let mid: Vec<u64> = lo.iter().zip(&hi).map(|(&l, &h)| l + (h - l) / 2).collect();
        for (i, w) in below(&mid).into_iter().enumerate() {
            if lo[i] < hi[i] {
                if w >= targets[i] {
                    hi[i] = mid[i];
                } else {
                    lo[i] = mid[i] + 1;
                }
            }
        }
    }
    let mut at = vec![0];
    at.extend(lo);
    Cuts { at }
}

/// Send every record to the rank that owns its key and receive this rank's (collective).
/// Returns what this rank now holds, as `(key, record)`, sorted by key and then in the order
/// the ranks sent them (rank order, each rank's in its order): the same on every number of
/// ranks when equal keys come from one rank. Nothing is lost or duplicated: each record goes
/// to exactly one rank.
pub fn migrate<T: Words>(team: &Team, cuts: &Cuts, keys: &[u64], records: &[T]) -> Vec<(u64, T)> {
    let mut to_each = vec![Vec::new(); team.size()];
    for (&k, rec) in keys.iter().zip(records) {
        let out = &mut to_each[cuts.owner(k)];
        k.put(out);
        rec.put(out);
    }
    let mut got: Vec<(u64, T)> = team
        .all_to_all(&to_each)
        .iter()
        .flat_map(|w| w.chunks_exact(1 + T::WORDS).map(|c| (u64::get(&c[..1]), T::get(&c[1..]))))
        .collect();
    got.sort_by_key(|(k, _)| *k); // stable: equal keys keep the ranks' order
    got
}

/// Whether the work is out of balance by more than `threshold` (collective; the same answer
/// on every rank): the largest rank's weight over the mean, minus one.
pub fn imbalance(team: &Team, my_weight: f64) -> f64 {
    let all: Vec<f64> = team.all_gather(&[my_weight]).iter().map(|w| w[0]).collect();
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let max = all.iter().copied().fold(0.0, f64::max);
    if mean > 0.0 {
        max / mean - 1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::InProcess;

    /// A particle's id and position, as a record.
    #[derive(Clone, Copy, Debug, PartialEq)]
    struct Body {
        id: u64,
        x: Vec3,
    }

    impl Words for Body {
        const WORDS: usize = 4;
        fn put(&self, out: &mut Vec<f64>) {
            out.extend([f64::from_bits(self.id), self.x[0], self.x[1], self.x[2]]);
        }
        fn get(w: &[f64]) -> Self {
            Body { id: w[0].to_bits(), x: [w[1], w[2], w[3]] }
        }
    }

    fn bodies(n: usize) -> Vec<Body> {
        let mut s = 99u64;
        let mut u = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (0..n as u64)
            .map(|id| {
                // a dense clump, as a disc's inner region, and a sparse rest
                let x = if id % 2 == 0 { [0.1 * u(), 0.1 * u(), 0.05 * u()] } else { [u(), u(), 0.5 * u()] };
                Body { id, x }
            })
            .collect()
    }

    /// Work per particle: heavier in the clump, as inner-disc particles on short steps.
    fn weight(b: &Body) -> f64 {
        if b.x[0] < 0.1 && b.x[1] < 0.1 {
            8.0
        } else {
            1.0
        }
    }

    /// On `size` ranks, deal the bodies out by `deal(id)`, cut and migrate: returns each
    /// rank's cuts and what it holds.
    fn cut_and_migrate(size: usize, all: &[Body], deal: impl Fn(u64) -> usize + Sync) -> Vec<(Cuts, Vec<(u64, Body)>)> {
        InProcess::run(size, |team| {
            let mine: Vec<Body> = all.iter().copied().filter(|b| deal(b.id) == team.rank()).collect();
            let x: Vec<Vec3> = mine.iter().map(|b| b.x).collect();
            let keys = common_keys(&team, &x);
            let w: Vec<f64> = mine.iter().map(weight).collect();
            let cuts = balanced_cuts(&team, &keys, &w);
            let held = migrate(&team, &cuts, &keys, &mine);
            (cuts, held)
        })
    }

    #[test]
    fn migration_keeps_every_particle_once_on_the_rank_that_owns_its_key() {
        let all = bodies(5000);
        for size in [1, 2, 3, 4, 7] {
            let ranks = cut_and_migrate(size, &all, |id| (id.wrapping_mul(2654435761) % size as u64) as usize);
            let mut seen = vec![0u32; all.len()];
            for (r, (cuts, held)) in ranks.iter().enumerate() {
                assert_eq!(cuts, &ranks[0].0, "every rank has the same cuts");
                for (k, b) in held {
                    assert_eq!(cuts.owner(*k), r, "{size} ranks: body {} on rank {r}", b.id);
                    assert_eq!(*b, all[b.id as usize], "the record arrives whole");
                    seen[b.id as usize] += 1;
                }
                assert!(held.windows(2).all(|w| w[0].0 <= w[1].0), "sorted by key");
            }
            assert!(seen.iter().all(|&s| s == 1), "{size} ranks: a body lost or duplicated");
        }
    }

    #[test]
    fn the_cuts_balance_the_work_and_do_not_depend_on_where_the_particles_were() {
        let all = bodies(6000);
        let total: f64 = all.iter().map(weight).sum();
        for size in [2, 3, 5, 8] {
            let dealt = cut_and_migrate(size, &all, |id| id as usize % size);
            let blocks = cut_and_migrate(size, &all, |id| id as usize * size / all.len());
            assert_eq!(dealt[0].0, blocks[0].0, "{size} ranks: the cuts depend on the first distribution");
            for (r, (_, held)) in dealt.iter().enumerate() {
                let w: f64 = held.iter().map(|(_, b)| weight(b)).sum();
                // to within one particle's weight (several, where particles share a key)
                assert!((w - total / size as f64).abs() <= 2.0 * 8.0, "{size} ranks: rank {r} holds {w} of {total}");
            }
            // the clump's weight makes a cut by particle count unbalanced: the test can fail
            let counts: Vec<usize> = dealt.iter().map(|(_, h)| h.len()).collect();
            assert!(counts.iter().max().unwrap() - counts.iter().min().unwrap() > 100, "{counts:?}");
        }
    }

    #[test]
    fn imbalance_is_the_largest_share_over_the_mean() {
        let out = InProcess::run(4, |team| imbalance(&team, [1.0, 1.0, 1.0, 2.0][team.rank()]));
        for x in out {
            assert!((x - 0.6).abs() < 1e-15, "{x}");
        }
        assert_eq!(imbalance(&Team::serial(), 3.0), 0.0);
    }
}
