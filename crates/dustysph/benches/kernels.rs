//! Criterion benchmarks of the innermost loops: kernel evaluations, the density sum over one
//! particle's neighbours (in lanes, `dustysph::lanes`), the h–ρ solve, and one target's
//! multipole/direct gravity through a whole tree. Run with `cargo bench -p dustysph`.
//! Whole-problem timings are `dustysph bench` (docs/performance.md).

use criterion::{criterion_group, criterion_main, Criterion};
use dustysph::density::{density_sums, solve_h};
use dustysph::gravity::{tree_gravity, GravityParams, Softening, SofteningTable, Source};
use dustysph::kernel::{Cubic, Kernel, Quintic, WendlandC4};
use dustysph::lanes::Neighbours;
use dustysph::setups::uniform::SplitMix;
use dustysph::tree::{morton_sort, Tree};
use std::hint::black_box;

/// A glass-like neighbourhood: `n` points uniformly in a sphere of radius `r`, unit masses.
fn neighbourhood(n: usize, r: f64) -> Neighbours {
    let mut rng = SplitMix::new(7);
    let mut pos = Vec::with_capacity(n);
    while pos.len() < n {
        let p = [r * (2.0 * rng.uniform() - 1.0), r * (2.0 * rng.uniform() - 1.0), r * (2.0 * rng.uniform() - 1.0)];
        if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < r * r {
            pos.push(p);
        }
    }
    Neighbours::from_points(&pos, &vec![1.0; n])
}

fn kernels(c: &mut Criterion) {
    let q: Vec<f64> = (0..1024).map(|i| 3.0 * i as f64 / 1024.0).collect();
    let mut g = c.benchmark_group("kernel f and df over 1024 q");
    g.bench_function("cubic", |b| b.iter(|| q.iter().map(|&q| Cubic::f(q) + Cubic::df(q)).sum::<f64>()));
    g.bench_function("quintic", |b| b.iter(|| q.iter().map(|&q| Quintic::f(q) + Quintic::df(q)).sum::<f64>()));
    g.bench_function("wendland_c4", |b| {
        b.iter(|| q.iter().map(|&q| WendlandC4::f(q) + WendlandC4::df(q)).sum::<f64>())
    });
    g.finish();
}

fn density(c: &mut Criterion) {
    // ~113 neighbours within 3h for the quintic at h_fact 1 (unit spacing, h = 1), searched
    // with 5% headroom as the engine does
    let nb = neighbourhood(140, 3.15);
    let mut g = c.benchmark_group("density of one particle, 140 neighbours");
    g.bench_function("quintic sums", |b| {
        b.iter(|| density_sums::<Quintic>(black_box([0.01, -0.02, 0.03]), black_box(1.0), &nb))
    });
    g.bench_function("quintic h-rho solve", |b| {
        b.iter(|| solve_h::<Quintic>(black_box([0.01, -0.02, 0.03]), 1.0, 0.9, 1.0, 1e-4, 1.05, &nb))
    });
    g.finish();
}

fn gravity(c: &mut Criterion) {
    let n = 20_000;
    let mut rng = SplitMix::new(11);
    let x: Vec<[f64; 3]> = (0..n).map(|_| [rng.uniform(), rng.uniform(), rng.uniform()]).collect();
    let (order, keys) = morton_sort(&x);
    let x: Vec<[f64; 3]> = order.iter().map(|&i| x[i as usize]).collect();
    let (m, h) = (vec![1.0 / n as f64; n], vec![0.02; n]);
    let tree = Tree::build_with_keys(&keys, &x, &h, &m, 16, 64);
    let prm = GravityParams {
        g: 1.0,
        theta: 0.5,
        softening: Softening::Kernel(SofteningTable::new::<Quintic>()),
        fixed_h: None,
    };
    let src = Source { tree: &tree, x: &x, m: &m, h: &h };
    // one active particle (a block step's typical group) and every particle
    let mut one = vec![false; n];
    one[n / 2] = true;
    let mut g = c.benchmark_group("tree gravity, 20000 particles");
    g.sample_size(10);
    g.bench_function("one active target", |b| b.iter(|| tree_gravity(&tree, &x, &h, &one, &[src], &prm)));
    g.bench_function("every target", |b| b.iter(|| tree_gravity(&tree, &x, &h, &[], &[src], &prm)));
    g.finish();
}

criterion_group!(benches, kernels, density, gravity);
criterion_main!(benches);
