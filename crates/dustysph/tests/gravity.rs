//! Tree gravity against direct summation (PHYSICS.md §6.2), the softening kernels against the
//! closed forms of §6.1, and the uniform sphere's potential energy.
use dustysph::gravity::{direct_gravity, tree_gravity, GravityParams, GravitySums, Softening, SofteningTable, Source};
use dustysph::kernel::{Cubic, Quintic, WendlandC2};
use dustysph::setups::uniform::SplitMix;
use dustysph::tree::{morton_sort, Tree};
use dustysph::vec3::Vec3;
use std::f64::consts::PI;

/// Points sorted into Morton order with their tree.
struct Cloud {
    x: Vec<Vec3>,
    m: Vec<f64>,
    h: Vec<f64>,
    tree: Tree,
}

fn cloud(mut x: Vec<Vec3>, h: f64) -> Cloud {
    let n = x.len();
    let (order, keys) = morton_sort(&x);
    x = order.iter().map(|&i| x[i as usize]).collect();
    let m = vec![1.0 / n as f64; n];
    let h = vec![h; n];
    let tree = Tree::build_with_keys(&keys, &x, &h, &m, 8, 32);
    Cloud { x, m, h, tree }
}

fn uniform_sphere(n: usize, rng: &mut SplitMix) -> Vec<Vec3> {
    let mut x = Vec::with_capacity(n);
    while x.len() < n {
        let p = [2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0];
        if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < 1.0 {
            x.push(p);
        }
    }
    x
}

fn plummer(n: usize, rng: &mut SplitMix) -> Vec<Vec3> {
    (0..n)
        .map(|_| {
            let r = loop {
                let u: f64 = rng.uniform().max(1e-12);
                let r = 1.0 / (u.powf(-2.0 / 3.0) - 1.0).sqrt();
                if r < 10.0 {
                    break r;
                }
            };
            let (ct, ph) = (2.0 * rng.uniform() - 1.0, 2.0 * PI * rng.uniform());
            let st = (1.0 - ct * ct).sqrt();
            [r * st * ph.cos(), r * st * ph.sin(), r * ct]
        })
        .collect()
}

/// Σ ∝ 1/R over 0.1 < R < 1 (uniform in R), Gaussian in z with H/R = 0.05.
fn thin_disc(n: usize, rng: &mut SplitMix) -> Vec<Vec3> {
    (0..n)
        .map(|_| {
            let r = 0.1 + 0.9 * rng.uniform();
            let ph = 2.0 * PI * rng.uniform();
            [r * ph.cos(), r * ph.sin(), 0.05 * r * rng.normal()]
        })
        .collect()
}

fn params(theta: f64) -> GravityParams {
    GravityParams { g: 1.0, theta, softening: Softening::Kernel(SofteningTable::new::<Cubic>()), fixed_h: None }
}

/// Median, 99th percentile and maximum relative force error of the tree over every 10th particle.
fn force_errors(c: &Cloud, theta: f64) -> (f64, f64, f64) {
    force_errors_with(c, &params(theta))
}

/// [`force_errors`] with the given parameters.
fn force_errors_with(c: &Cloud, prm: &GravityParams) -> (f64, f64, f64) {
    let prm = prm.clone();
    let src = Source { tree: &c.tree, x: &c.x, m: &c.m, h: &c.h };
    let tree = tree_gravity(&c.tree, &c.x, &c.h, &[], &[src], &prm);
    let idx: Vec<usize> = (0..c.x.len()).step_by(10).collect();
    let direct = direct_gravity(&idx, &c.x, &c.m, &c.h, &prm);
    let norm = |a: Vec3| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let mut e: Vec<f64> = idx
        .iter()
        .zip(&direct)
        .map(|(&i, d)| norm([tree[i].a[0] - d.a[0], tree[i].a[1] - d.a[1], tree[i].a[2] - d.a[2]]) / norm(d.a))
        .collect();
    e.sort_by(f64::total_cmp);
    let pick = |f: f64| e[((e.len() - 1) as f64 * f).round() as usize];
    (pick(0.5), pick(0.99), *e.last().unwrap())
}

/// Relative force errors against direct summation for N = 4000 (every 10th particle checked),
/// θ = 0.3, 0.5, 0.7, kernel softening far below the spacing. Measured (median / 99th pct):
///
/// | set | θ = 0.3 | θ = 0.5 | θ = 0.7 |
/// |---|---|---|---|
/// | uniform sphere | 7.1e-5 / 5.1e-4 | 4.3e-4 / 3.2e-3 | 1.2e-3 / 1.3e-2 |
/// | Plummer | 4.8e-5 / 2.9e-4 | 3.0e-4 / 1.6e-3 | 9.4e-4 / 6.5e-3 |
/// | thin disc (H/R = 0.05) | 8.0e-5 / 4.3e-4 | 4.6e-4 / 4.7e-3 | 1.6e-3 / 1.5e-2 |
///
/// close to PHYSICS.md §6.2's particle–node table (uniform medians 5.8e-5 / 5.1e-4 / 2.1e-3), and
/// falling as ~θ^3.5 from 0.5 to 0.3, as a quadrupole expansion should (a monopole-only tree
/// falls as θ²). Bounds: measured + 50% (the sets are seeded, so the numbers are reproducible).
#[test]
fn tree_force_errors_against_direct_summation() {
    let mut rng = SplitMix::new(3);
    let sets = [
        (
            "uniform sphere",
            cloud(uniform_sphere(4000, &mut rng), 1e-3),
            [7.1e-5, 4.33e-4, 1.24e-3],
            [5.05e-4, 3.23e-3, 1.31e-2],
        ),
        ("plummer", cloud(plummer(4000, &mut rng), 1e-3), [4.83e-5, 3.02e-4, 9.4e-4], [2.86e-4, 1.63e-3, 6.49e-3]),
        ("thin disc", cloud(thin_disc(4000, &mut rng), 1e-4), [7.97e-5, 4.63e-4, 1.58e-3], [4.26e-4, 4.69e-3, 1.54e-2]),
    ];
    for (name, c, medians, p99s) in &sets {
        for (k, theta) in [0.3, 0.5, 0.7].into_iter().enumerate() {
            let (median, p99, max) = force_errors(c, theta);
            eprintln!("{name} theta = {theta}: median {median:.2e}, 99th {p99:.2e}, max {max:.2e}");
            assert!(
                median < 1.5 * medians[k] && p99 < 1.5 * p99s[k],
                "{name} theta = {theta}: median {median:.2e}, 99th {p99:.2e}"
            );
        }
        // third-order convergence in θ (monopole-only: second order, ratio 2.8)
        let ratio = force_errors(c, 0.5).0 / force_errors(c, 0.3).0;
        assert!(ratio > 4.0, "{name}: error ratio {ratio:.2} between theta 0.5 and 0.3");
    }
}

/// With a fixed kernel softening far above the spacing (quintic, h = 0.3 on the Plummer sphere of
/// scale radius 1 and h = 0.05 on the thin disc of radius 1: hundreds of particles inside each
/// support), the tree accepts nodes inside the softening as softened multipoles
/// (`gravity::softened_multipole_field`) instead of summing every pair within the support. Its
/// errors against direct summation stay those of the Newtonian tree, and fall at third order in
/// θ. Measured (median / 99th pct):
///
/// | set | θ = 0.3 | θ = 0.5 | θ = 0.7 |
/// |---|---|---|---|
/// | Plummer, h = 0.3 | 4.9e-5 / 2.4e-4 | 2.7e-4 / 1.2e-3 | 9.5e-4 / 3.9e-3 |
/// | thin disc, h = 0.05 | 1.2e-4 / 8.5e-4 | 7.1e-4 / 6.1e-3 | 2.1e-3 / 1.3e-2 |
///
/// Opening every node inside the support instead (the walk for adaptive softening) gives
/// 1.4e-4 / 8.2e-4 and 5.4e-4 / 3.1e-3 at θ = 0.5: the softened nodes cost a factor 1.3–2 in
/// the error, which stays at the Newtonian tree's level of the test above. Bounds: measured + 50%.
#[test]
fn tree_force_errors_with_a_fixed_softening_above_the_spacing() {
    let mut rng = SplitMix::new(7);
    let sets = [
        ("plummer", cloud(plummer(4000, &mut rng), 0.3), 0.3, [4.93e-5, 2.72e-4, 9.46e-4], [2.39e-4, 1.21e-3, 3.92e-3]),
        (
            "thin disc",
            cloud(thin_disc(4000, &mut rng), 0.05),
            0.05,
            [1.16e-4, 7.1e-4, 2.07e-3],
            [8.46e-4, 6.13e-3, 1.25e-2],
        ),
    ];
    for (name, c, h, medians, p99s) in &sets {
        let prm = |theta: f64| GravityParams {
            g: 1.0,
            theta,
            softening: Softening::Kernel(SofteningTable::new::<Quintic>()),
            fixed_h: Some(*h),
        };
        for (k, theta) in [0.3, 0.5, 0.7].into_iter().enumerate() {
            let (median, p99, max) = force_errors_with(c, &prm(theta));
            eprintln!("{name} h = {h} theta = {theta}: median {median:.2e}, 99th {p99:.2e}, max {max:.2e}");
            assert!(
                median < 1.5 * medians[k] && p99 < 1.5 * p99s[k],
                "{name} theta = {theta}: median {median:.2e}, 99th {p99:.2e}"
            );
        }
        let ratio = force_errors_with(c, &prm(0.5)).0 / force_errors_with(c, &prm(0.3)).0;
        eprintln!("{name}: ratio {ratio:.2}");
        assert!(ratio > 4.0, "{name}: error ratio {ratio:.2} between theta 0.5 and 0.3");
    }
}

/// The tree is not momentum-conserving, but its net force is small against Σ|F|.
#[test]
fn tree_net_force_is_small() {
    let mut rng = SplitMix::new(5);
    let c = cloud(plummer(4000, &mut rng), 1e-3);
    let src = Source { tree: &c.tree, x: &c.x, m: &c.m, h: &c.h };
    let g = tree_gravity(&c.tree, &c.x, &c.h, &[], &[src], &params(0.5));
    let mut net = [0.0; 3];
    let mut total = 0.0;
    for (i, s) in g.iter().enumerate() {
        for (n, a) in net.iter_mut().zip(s.a) {
            *n += c.m[i] * a;
        }
        total += c.m[i] * (s.a[0].powi(2) + s.a[1].powi(2) + s.a[2].powi(2)).sqrt();
    }
    let rel = (net[0].powi(2) + net[1].powi(2) + net[2].powi(2)).sqrt() / total;
    eprintln!("net force / sum |F| = {rel:.2e}");
    assert!(rel < 1e-4, "net force {rel:.2e}");
}

/// A uniform sphere of mass 1 and radius 1 (cubic lattice, 33,000 particles) has potential
/// energy -3/5 G M²/R; the tree's ½ Σ m Φ matches it to the lattice's surface roughness.
#[test]
fn uniform_sphere_potential_energy() {
    let n_side = 40;
    let dx = 2.0 / n_side as f64;
    let mut x = Vec::new();
    for i in 0..n_side {
        for j in 0..n_side {
            for k in 0..n_side {
                let p = [-1.0 + (i as f64 + 0.5) * dx, -1.0 + (j as f64 + 0.5) * dx, -1.0 + (k as f64 + 0.5) * dx];
                if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < 1.0 {
                    x.push(p);
                }
            }
        }
    }
    let c = cloud(x, 0.5 * dx);
    let src = Source { tree: &c.tree, x: &c.x, m: &c.m, h: &c.h };
    let g: Vec<GravitySums> = tree_gravity(&c.tree, &c.x, &c.h, &[], &[src], &params(0.5));
    let epot: f64 = 0.5 * g.iter().zip(&c.m).map(|(s, m)| m * s.phi).sum::<f64>();
    // the lattice sphere's volume differs from 4π/3 by its surface steps: use its own radius
    let r_eff = (c.x.len() as f64 * dx.powi(3) * 3.0 / (4.0 * PI)).cbrt();
    let exact = -0.6 / r_eff;
    eprintln!("N = {}: E_pot = {epot:.6}, -3/5 GM²/R_eff = {exact:.6}, rel {:.2e}", c.x.len(), (epot - exact) / exact);
    assert!(((epot - exact) / exact).abs() < 5e-3);
}

/// The tabulated softening of the cubic spline matches PHYSICS.md §6.1's closed forms, and every
/// kernel's is Newtonian beyond its support and finite at the centre.
#[test]
fn softening_tables() {
    let t = SofteningTable::new::<Cubic>();
    for q in [0.0f64, 0.3, 0.9, 1.0, 1.5, 1.99, 2.5] {
        let (phi, dphi) = if q < 1.0 {
            (
                2.0 / 3.0 * q * q - 0.3 * q.powi(4) + 0.1 * q.powi(5) - 1.4,
                4.0 / 3.0 * q - 1.2 * q.powi(3) + 0.5 * q.powi(4),
            )
        } else if q < 2.0 {
            (
                4.0 / 3.0 * q * q - q.powi(3) + 0.3 * q.powi(4) - q.powi(5) / 30.0 - 1.6 + 1.0 / (15.0 * q),
                8.0 / 3.0 * q - 3.0 * q * q + 1.2 * q.powi(3) - q.powi(4) / 6.0 - 1.0 / (15.0 * q * q),
            )
        } else {
            (-1.0 / q, 1.0 / (q * q))
        };
        let (g, p) = t.eval(q);
        assert!((p - phi).abs() < 1e-6, "q = {q}: potential {p} vs {phi}");
        if q > 0.0 {
            assert!((g * q - dphi).abs() < 1e-6 * dphi.max(1.0), "q = {q}: force {} vs {dphi}", g * q);
        }
    }
    for (name, t) in
        [("quintic", SofteningTable::new::<Quintic>()), ("wendland c2", SofteningTable::new::<WendlandC2>())]
    {
        let r = t.support;
        let (g, p) = t.eval(r * (1.0 - 1e-9));
        assert!(
            (g * r.powi(3) - 1.0).abs() < 1e-6 && (p * r + 1.0).abs() < 1e-6,
            "{name}: not Newtonian at the support"
        );
        assert!(t.eval(0.0).1.is_finite() && t.eval(0.0).1 < -1.0 / r, "{name}: central potential");
    }
}
