//! `dustysph bench`: fixed, documented problems timed end to end (docs/performance.md).
//!
//! * `bench disc`: the disc of Phantom's reference figures (issue 8): 12,500 gas + 12,500 dust
//!   particles (1 cm grains of 2.4 g/cm³), R = 10–100 au, Σ ∝ R⁻¹, q = 0.375, H/R = 0.1 at
//!   100 au, the star a sink with a 10 au accretion radius, self-gravity (opening angle 0.5),
//!   individual time steps, locally isothermal, explicit Epstein/Stokes drag, α_AV = 0.1, β = 0,
//!   the quintic kernel (`--kernel` to change it), for 200 yr (`--t-end`). The timed loop starts
//!   after the setup (placement and relaxation, reported apart); steps land on multiples of
//!   20 yr, and one snapshot (HDF5 and Phantom dump) is written at the end as the I/O phase.
//! * `bench gravity`: the tree gravity alone on a Plummer sphere of `--n` particles (kernel
//!   softening at the particles' SPH h, opening angle 0.5 or `--set gravity.opening_angle`):
//!   tree build and one evaluation for every particle, `--steps` times, with the force error
//!   against direct summation over 1000 of them.
//! * `bench decomposition`: the disc of `bench disc` (with its `--set` overrides) cut along
//!   one space-filling curve over all its particles into `--pieces` pieces, as stage 2 of the
//!   MPI design would share it out: each piece's halo for the density, force and drag loops
//!   (`dustysph::halo`) and its locally essential trees for gravity (`dustysph::essential`),
//!   with every particle active (the largest step end), as fractions of its own particles.
//!   Computed in one process: no MPI needed.
//! * `bench drag`: the dusty box (gas and dust lattices, `--n` particles in all) for `--steps`
//!   steps: the drag loop next to the density and force loops.
//! * `bench uniform` (or any setup): `--steps` steps of the tree, density and force loops.

use crate::{engine_failure, resolve, Failure};
use dustysph::comm::Traffic;
use dustysph::config::ConfigValue;
use dustysph::{driver, setups, Simulation};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// The arguments of `dustysph bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// disc (the science case against Phantom's figures), uniform (default) or another setup.
    pub target: Option<String>,
    /// (uniform and other setups) number of particles (uniform: rounded to a close-packed lattice).
    #[arg(long, default_value_t = 100_000)]
    pub n: usize,
    /// (uniform and other setups) steps to time.
    #[arg(long, default_value_t = 3)]
    pub steps: usize,
    /// (disc) simulated time, code units or with units (default "200 yr").
    #[arg(long)]
    pub t_end: Option<String>,
    /// SPH kernel (disc default: quintic, as Phantom's dust build).
    #[arg(long)]
    pub kernel: Option<String>,
    /// Print one line of JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Number of threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Override a config key, as for `run` (e.g. setup.n_gas=125000 setup.n_dust=125000).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// (decomposition) the numbers of pieces of the curve to measure, e.g. 2,4,8,32.
    #[arg(long, value_delimiter = ',', default_values_t = [2usize, 4, 8, 32])]
    pub pieces: Vec<usize>,
    /// (disc) Progress on stderr at every output time even when it is not a terminal, one line
    /// each (for the log of a long run); on a terminal it is always shown, on one line.
    #[arg(long)]
    pub progress: bool,
}

/// Run the benchmark `args` names.
pub fn run(args: &BenchArgs) -> Result<(), Failure> {
    match args.target.as_deref() {
        Some("disc") => disc(args),
        Some("gravity") => gravity(args),
        Some("decomposition") => decomposition(args),
        Some("drag") => loops("dustybox", args),
        other => loops(other.unwrap_or("uniform"), args),
    }
}

/// The kernel's configuration name (`quintic`, `cubic`, ...), as `bench disc` reports it.
fn kernel_key(k: dustysph::kernel::KernelChoice) -> String {
    k.to_toml().unwrap_or_default().trim_matches('"').to_string()
}

/// Peak resident memory of this process \[bytes\] (Linux: VmHWM).
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The machine's load averages over 1, 5 and 15 minutes (`/proc/loadavg`; None elsewhere):
/// on a shared machine a timing means little without them.
fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|w| w.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// The disc benchmark's configuration keys (before the user's `--set`).
fn disc_keys(args: &BenchArgs) -> Vec<String> {
    let kernel = args.kernel.clone().unwrap_or_else(|| "quintic".into());
    let t_end = args.t_end.clone().unwrap_or_else(|| "200 yr".into());
    let t_end = if t_end.parse::<f64>().is_ok() { t_end } else { format!("\"{t_end}\"") };
    let mut keys: Vec<String> = [
        "setup.n_gas=12500",
        "setup.n_dust=12500",
        "setup.R_in=\"10 au\"",
        "setup.R_out=\"100 au\"",
        "setup.p_index=1.0",
        "eos.type=\"locally_isothermal\"",
        "eos.q=0.375",
        "dust.species=[{grain_size=\"1 cm\", grain_density=\"2.4 g/cm^3\"}]",
        "dust.drag=\"epstein_stokes\"",
        "dust.integration=\"explicit\"",
        "gravity.self_gravity=true",
        "gravity.opening_angle=0.5",
        "timestep.individual=true",
        "viscosity.alpha=0.1",
        "viscosity.beta=0.0",
        "run.name=\"bench\"",
    ]
    .map(String::from)
    .to_vec();
    keys.push(format!("sph.kernel=\"{kernel}\""));
    keys.push(format!("run.t_end={t_end}"));
    keys.push("run.dt_output=\"20 yr\"".into());
    keys.extend(args.set.iter().cloned());
    keys
}

/// Time per phase \[s\], in the order of the table.
fn phases(t: &dustysph::engine::LoopTimings, io: f64, wall: f64) -> Vec<(&'static str, f64)> {
    let listed = [
        ("tree build", t.tree.as_secs_f64()),
        ("density (with its neighbour search)", t.density.as_secs_f64()),
        ("hydro force (with its neighbour search)", t.force.as_secs_f64()),
        ("drag", t.drag.as_secs_f64()),
        ("self-gravity", t.gravity.as_secs_f64()),
        ("sink substeps, kicks and drifts", t.substeps.as_secs_f64()),
        ("block-step bins", t.bins.as_secs_f64()),
        ("I/O (one snapshot)", io),
    ];
    let rest = wall - listed.iter().map(|(_, s)| s).sum::<f64>();
    listed.into_iter().chain([("other", rest.max(0.0))]).collect()
}

fn disc(args: &BenchArgs) -> Result<(), Failure> {
    let cfg = resolve(Some("disc"), &disc_keys(args))?;
    let t0 = Instant::now();
    let ic = setups::build(&cfg)?;
    let mut sim = Simulation::new(cfg, ic).map_err(engine_failure)?;
    let setup_s = t0.elapsed().as_secs_f64();
    sim.timings = Default::default();
    let (updates0, limited0, t_end) = (sim.updates, sim.drag_limited_updates, sim.cfg.run.t_end);
    let traffic0 = dustysph::comm::traffic();
    let start = Instant::now();
    // progress on a terminal, or with --progress (a log or a pipe gets the report alone
    // otherwise); rank 0 speaks
    let terminal = std::io::stderr().is_terminal();
    let progress = (terminal || args.progress) && sim.team.is_root();
    let yr = sim.cfg.unit_system().map(|u| u.utime / u.constants.year).unwrap_or(1.0);
    for t_out in driver::output_times(sim.cfg.run.dt_output, t_end) {
        driver::advance_to(&mut sim, t_out).map_err(|e| Failure { message: e.to_string(), status: 1 })?;
        if progress {
            let (done, updates) = (sim.t * yr, sim.updates - updates0);
            let line = format!(
                "  {done:.0} of {:.0} yr, {updates} updates, {:.1} s",
                t_end * yr,
                start.elapsed().as_secs_f64()
            );
            if terminal {
                eprint!("\r{line}  ");
            } else {
                eprintln!("{line}");
            }
        }
    }
    if progress && terminal {
        eprintln!();
    }
    let compute = start.elapsed().as_secs_f64();
    let traffic = dustysph::comm::traffic();
    let dir = std::env::temp_dir().join(format!("dustysph-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Failure { message: format!("{}: {e}", dir.display()), status: 1 })?;
    let t_io = Instant::now();
    let written = sim.with_whole(|s| driver::write_snapshot(s, &dir, 1));
    let io = t_io.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    written.map_err(|e| Failure { message: e.to_string(), status: 1 })?;
    let wall = compute + io;
    let updates = sim.updates - updates0;
    let drag_limited = sim.drag_limited_updates - limited0;
    let n_particles = sim.live_count() + sim.accreted.len() as u64;
    let report = Report {
        kernel: kernel_key(sim.cfg.sph.kernel),
        threads: rayon::current_num_threads(),
        ranks: sim.team.size(),
        comm: traffic.since(&traffic0),
        n_particles,
        t_end_yr: sim.cfg.unit_system().map(|u| t_end * u.utime / u.constants.year).unwrap_or(f64::NAN),
        wall_s: wall,
        setup_s,
        updates,
        drag_limited,
        peak_rss_bytes: peak_rss_bytes().unwrap_or(0),
        load: load_average(),
        block_substeps: sim.block_substeps,
        sink_substeps: sim.substeps,
        phases: phases(&sim.timings, io, wall),
    };
    if args.json {
        say!("{}", report.json());
    } else {
        report.print();
    }
    Ok(())
}

/// What `bench disc` measured.
struct Report {
    kernel: String,
    threads: usize,
    /// MPI ranks (1 without MPI).
    ranks: usize,
    /// Rank 0's collectives during the timed loop.
    comm: Traffic,
    n_particles: u64,
    t_end_yr: f64,
    wall_s: f64,
    setup_s: f64,
    updates: u64,
    /// Of `updates`, those whose step the explicit drag limit 0.9 t_s set.
    drag_limited: u64,
    peak_rss_bytes: u64,
    /// Load averages (1, 5, 15 min) when the timed loop ended.
    load: Option<[f64; 3]>,
    block_substeps: u64,
    sink_substeps: u64,
    phases: Vec<(&'static str, f64)>,
}

impl Report {
    fn rate(&self) -> f64 {
        self.updates as f64 / self.wall_s.max(1e-12)
    }

    fn json(&self) -> String {
        let phases: Vec<String> = self.phases.iter().map(|(k, v)| format!("\"{}\": {v:.6}", key_of(k))).collect();
        format!(
            "{{\"problem\": \"disc\", \"kernel\": \"{}\", \"threads\": {}, \"ranks\": {}, \"n_particles\": {}, \"t_end_yr\": {}, \
             \"wall_s\": {:.6}, \"setup_s\": {:.6}, \"particle_updates\": {}, \"particle_updates_per_s\": {:.3}, \
             \"drag_limited_updates\": {}, \"peak_rss_bytes\": {}, \"step_ends\": {}, \"sink_substeps\": {}, \"comm_calls\": {}, \"comm_bytes_sent\": {}, \
             \"comm_bytes_received\": {}, \"comm_s\": {:.6}, \"load_average\": {}, \"phases_s\": {{{}}}}}",
            self.kernel,
            self.threads,
            self.ranks,
            self.n_particles,
            self.t_end_yr,
            self.wall_s,
            self.setup_s,
            self.updates,
            self.rate(),
            self.drag_limited,
            self.peak_rss_bytes,
            self.block_substeps,
            self.sink_substeps,
            self.comm.calls,
            8 * self.comm.words_sent,
            8 * self.comm.words_received,
            self.comm.seconds,
            self.load.map_or("null".to_string(), |l| format!("[{}, {}, {}]", l[0], l[1], l[2])),
            phases.join(", ")
        )
    }

    fn print(&self) {
        say!(
            "bench disc: {} particles, kernel {}, {} threads x {} ranks, {} yr (setup and relaxation {:.2} s, not timed)",
            self.n_particles,
            self.kernel,
            self.threads,
            self.ranks,
            self.t_end_yr,
            self.setup_s
        );
        say!("  wall time               {:>12.3} s", self.wall_s);
        say!("  particle updates        {:>12}", self.updates);
        say!("  updates per second      {:>12.0}", self.rate());
        say!(
            "  set by the drag limit   {:>12} ({:.1}% of the updates took the explicit drag limit 0.9 t_s)",
            self.drag_limited,
            100.0 * self.drag_limited as f64 / self.updates.max(1) as f64
        );
        say!("  peak memory             {:>12.1} MB", self.peak_rss_bytes as f64 / 1e6);
        say!("  step ends, sink substeps {:>11} {}", self.block_substeps, self.sink_substeps);
        if let Some([l1, l5, l15]) = self.load {
            say!("  machine load (1/5/15 min) {l1:>10.2} {l5:.2} {l15:.2}");
        }
        if self.ranks > 1 {
            say!(
                "  rank 0's collectives    {:>12} calls, {:.1} MB sent, {:.1} MB received, {:.3} s (transfer and waiting)",
                self.comm.calls,
                8e-6 * self.comm.words_sent as f64,
                8e-6 * self.comm.words_received as f64,
                self.comm.seconds
            );
        }
        say!("  time per phase:");
        for (name, s) in &self.phases {
            say!("    {name:<42} {s:>9.3} s {:>6.1}%", 100.0 * s / self.wall_s.max(1e-12));
        }
    }
}

/// A phase's JSON key: its name up to the first parenthesis, lower-case snake_case.
fn key_of(name: &str) -> String {
    let head = name.split(" (").next().unwrap_or(name).to_lowercase();
    let words: Vec<&str> = head.split(|c: char| !c.is_ascii_alphanumeric()).filter(|w| !w.is_empty()).collect();
    words.join("_")
}

/// The tree, density and force loops of a setup, `--steps` steps.
fn loops(target: &str, args: &BenchArgs) -> Result<(), Failure> {
    let mut all = args.set.clone();
    if target == "uniform" {
        // close-packed: N = nx^3 / 2
        let nx = ((2.0 * args.n as f64).cbrt() / 2.0).round() as usize * 2;
        all.insert(0, format!("setup.nx={}", nx.max(4)));
    }
    if target == "dustybox" {
        // gas and dust on close-packed lattices in a 1 x 0.5 x 0.41 box: 0.289 nx^3 each
        let nx = (args.n as f64 / (2.0 * 0.289)).cbrt().round() as usize;
        all.insert(0, format!("setup.nx={}", nx.max(4)));
    }
    if let Some(k) = &args.kernel {
        all.push(format!("sph.kernel=\"{k}\""));
    }
    let cfg = resolve(Some(target), &all)?;
    let ic = setups::build(&cfg)?;
    let n = ic.particles.len();
    let mut sim = Simulation::new(cfg, ic).map_err(engine_failure)?;
    sim.timings = Default::default();
    let steps = args.steps.max(1);
    let (start, updates0) = (Instant::now(), sim.updates);
    for _ in 0..steps {
        let dt = sim.dt_next;
        sim.step(dt).map_err(|e| Failure { message: e.to_string(), status: 1 })?;
    }
    let total = start.elapsed().as_secs_f64();
    let wall = total / steps as f64;
    let t = sim.timings;
    let per = |d: Duration| d.as_secs_f64() / steps as f64;
    let (tree, dens, force, drag) = (per(t.tree), per(t.density), per(t.force), per(t.drag));
    let n_all = sim.active();
    if args.json {
        let updates = sim.updates - updates0;
        say!(
            "{{\"problem\": \"{}\", \"setup\": \"{target}\", \"kernel\": \"{}\", \"threads\": {}, \"n_particles\": {n_all}, \
             \"steps\": {steps}, \"wall_s\": {total:.6}, \"particle_updates\": {updates}, \"particle_updates_per_s\": {:.3}, \
             \"peak_rss_bytes\": {}, \"phases_s\": {{\"tree\": {:.6}, \"density\": {:.6}, \"force\": {:.6}, \"drag\": {:.6}}}}}",
            args.target.as_deref().unwrap_or("uniform"),
            kernel_key(sim.cfg.sph.kernel),
            rayon::current_num_threads(),
            updates as f64 / total,
            peak_rss_bytes().unwrap_or(0),
            tree * steps as f64,
            dens * steps as f64,
            force * steps as f64,
            drag * steps as f64
        );
        return Ok(());
    }
    let neighbours = 4.0 * std::f64::consts::PI / 3.0 * (sim.cfg.sph.kernel.support() * sim.cfg.sph.hfact).powi(3);
    say!(
        "bench {target}: N = {n} gas + {} dust, {} threads, kernel {}, ~{neighbours:.0} neighbours, {steps} steps, {} force re-evaluations",
        n_all - n,
        rayon::current_num_threads(),
        sim.cfg.sph.kernel.name(),
        sim.reevaluations
    );
    say!("{:<10} {:>14} {:>18}", "loop", "s/step", "updates/s");
    for (name, s) in [("tree", tree), ("density", dens), ("force", force), ("drag", drag), ("step", wall)] {
        let rate = if s > 0.0 { format!("{:.4e}", n_all as f64 / s) } else { "-".into() };
        say!("{name:<10} {s:>14.6} {rate:>18}");
    }
    Ok(())
}

/// Words of a halo particle's record for the neighbour loops: curve key, position, velocity,
/// h, mass, density, Ω, sound speed, internal energy, viscosity α, dust fraction or gas
/// density at the site (an estimate of what stage 2's force and drag loops read).
const HALO_RECORD_WORDS: usize = 16;
/// Words of a particle's whole state in the engine (about 200 B: docs/mpi.md).
const STATE_WORDS: usize = 25;

/// `bench decomposition`: what stage 2 of the MPI design would exchange, piece by piece.
fn decomposition(args: &BenchArgs) -> Result<(), Failure> {
    use dustysph::essential::{target_boxes, EssentialTree};
    use dustysph::gravity::Source;
    use dustysph::halo::{exports, group_queries, Query};
    use dustysph::tree::{morton_sort, Reach, Tree};
    let cfg = resolve(Some("disc"), &disc_keys(args))?;
    let sim = Simulation::new(cfg.clone(), setups::build(&cfg)?).map_err(engine_failure)?;
    if sim.team.size() > 1 {
        return decomposition_across_ranks(args, &sim);
    }
    let support = cfg.sph.kernel.support();
    let prm = sim.gravity.clone();
    // one curve over every particle of every phase
    let phases: Vec<&dustysph::particles::Particles> = sim.phases().collect();
    let all_x: Vec<[f64; 3]> = phases.iter().flat_map(|p| p.x.iter().copied()).collect();
    let (order, keys) = morton_sort(&all_x);
    let phase_start: Vec<usize> = std::iter::once(0)
        .chain(phases.iter().scan(0, |n, p| {
            *n += p.len();
            Some(*n)
        }))
        .collect();
    let locate = |g: usize| {
        let k = phase_start.partition_point(|&s| s <= g) - 1;
        (k, g - phase_start[k])
    };
    let n = all_x.len();
    let started = Instant::now();
    say!("bench decomposition: the disc, {n} particles in {} phases, every particle active", phases.len());
    say!("  (halo: density, force and drag neighbours from the other pieces; essential trees: self-gravity)");
    let mut json = Vec::new();
    for &size in &args.pieces {
        let size = size.clamp(1, n);
        // piece r, phase k: its particles in curve order, with their keys and tree
        struct Piece {
            x: Vec<[f64; 3]>,
            h: Vec<f64>,
            m: Vec<f64>,
            tree: Tree,
        }
        let pieces: Vec<Vec<Piece>> = (0..size)
            .map(|r| {
                let range = n * r / size..n * (r + 1) / size;
                (0..phases.len())
                    .map(|k| {
                        let (mut x, mut h, mut m, mut kk) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
                        for g in range.clone() {
                            let (phase, i) = locate(order[g] as usize);
                            if phase == k {
                                x.push(phases[k].x[i]);
                                h.push(phases[k].h[i]);
                                m.push(phases[k].m[i]);
                                kk.push(keys[g]);
                            }
                        }
                        let tree = Tree::build_with_keys(&kk, &x, &h, &m, cfg.sph.bucket_size, cfg.sph.group_size);
                        Piece { x, h, m, tree }
                    })
                    .collect()
            })
            .collect();
        let (mut halo, mut let_words, mut let_particles, mut own) =
            (vec![0usize; size], vec![0usize; size], vec![0usize; size], vec![0usize; size]);
        for r in 0..size {
            own[r] = pieces[r].iter().map(|p| p.x.len()).sum();
            // this piece's queries, per phase: density (gather) and forces (symmetric)
            let gather: Vec<Vec<Query>> =
                pieces[r].iter().map(|p| group_queries(&p.tree, &p.x, &p.h, support * 1.05)).collect();
            let symmetric: Vec<Vec<Query>> =
                pieces[r].iter().map(|p| group_queries(&p.tree, &p.x, &p.h, support)).collect();
            let boxes: Vec<_> = pieces[r].iter().flat_map(|p| target_boxes(&p.tree, &p.x, &p.h)).collect();
            for q in (0..size).filter(|&q| q != r) {
                for (k, src) in pieces[q].iter().enumerate() {
                    // every phase's groups of piece r look for phase k's neighbours: the same
                    // phase for density and forces, gas and dust for the drag
                    let mut found: Vec<u32> = Vec::new();
                    for kt in 0..pieces[r].len() {
                        if kt == k && k == 0 {
                            found.extend(exports(&src.tree, &src.x, &src.h, &sim.domain, &gather[kt], Reach::Gather));
                        }
                        if kt == 0 || k == 0 {
                            let sym = Reach::Symmetric { support };
                            found.extend(exports(&src.tree, &src.x, &src.h, &sim.domain, &symmetric[kt], sym));
                        }
                    }
                    found.sort_unstable();
                    found.dedup();
                    halo[r] += found.len();
                    if let Some(prm) = &prm {
                        let source = Source { tree: &src.tree, x: &src.x, m: &src.m, h: &src.h };
                        let et = EssentialTree::of(&source, prm, &boxes);
                        let mut w = Vec::new();
                        et.put(&mut w);
                        let_words[r] += w.len();
                        let_particles[r] += et.x.len();
                    }
                }
            }
        }
        let mean = |v: &[usize]| v.iter().sum::<usize>() as f64 / size as f64;
        let max = |v: &[usize]| v.iter().copied().max().unwrap_or(0) as f64;
        let own_mean = mean(&own);
        let words = |h: f64, l: f64| h * HALO_RECORD_WORDS as f64 + l;
        let fraction = words(mean(&halo), mean(&let_words)) / (own_mean * STATE_WORDS as f64);
        say!(
            "  {size:>5} pieces: {own_mean:.0} own particles; halo {:.0} ({:.1}%, largest {:.0}); essential trees {:.0} particles, {:.0} words; in all {:.1}% of the piece's own state",
            mean(&halo),
            100.0 * mean(&halo) / own_mean,
            max(&halo),
            mean(&let_particles),
            mean(&let_words),
            100.0 * fraction
        );
        json.push(format!(
            "{{\"pieces\": {size}, \"own\": {own_mean:.0}, \"halo\": {:.0}, \"halo_max\": {:.0}, \"essential_particles\": {:.0}, \"essential_words\": {:.0}, \"fraction_of_state\": {fraction:.4}}}",
            mean(&halo),
            max(&halo),
            mean(&let_particles),
            mean(&let_words)
        ));
    }
    if args.json {
        // no physics is computed: no particle updates
        say!(
            "{{\"problem\": \"decomposition\", \"kernel\": \"{}\", \"threads\": {}, \"n_particles\": {n}, \
             \"wall_s\": {:.6}, \"particle_updates\": 0, \"particle_updates_per_s\": 0, \"peak_rss_bytes\": {}, \
             \"halo_record_words\": {HALO_RECORD_WORDS}, \"state_words\": {STATE_WORDS}, \"cuts\": [{}]}}",
            kernel_key(cfg.sph.kernel),
            rayon::current_num_threads(),
            started.elapsed().as_secs_f64(),
            peak_rss_bytes().unwrap_or(0),
            json.join(", ")
        );
    }
    Ok(())
}

/// `mpirun -np N dustysph bench decomposition`: the gas of the disc with divided memory, end
/// to end over MPI (issue 7, stage 2): the particles dealt out round robin, cut along the
/// curve by `partition` (keys in the common box, balanced cuts, migration), each rank's halo
/// by `halo::exchange`, and the density loop over own + halo particles, compared bit for bit
/// with the same loop over all particles in one process.
fn decomposition_across_ranks(args: &BenchArgs, sim: &Simulation) -> Result<(), Failure> {
    use dustysph::halo::{densities, exchange, exports, group_queries, Ghost};
    use dustysph::partition::{balanced_cuts, common_box, migrate};
    use dustysph::tree::{morton_keys_in, Reach, Tree};
    let (team, gas, cfg) = (&sim.team, &sim.particles, &sim.cfg);
    let (size, rank, n) = (team.size(), team.rank(), gas.len());
    let ghost = |i: usize| Ghost { order: i as u64, x: gas.x[i], h: gas.h[i], m: gas.m[i] };
    // where the particles happen to be: dealt out round robin
    let started = Instant::now();
    let dealt: Vec<Ghost> = (rank..n).step_by(size).map(ghost).collect();
    let x: Vec<[f64; 3]> = dealt.iter().map(|g| g.x).collect();
    let (lo, hi) = common_box(team, &x);
    let keys = morton_keys_in(&x, lo, hi);
    let before = dustysph::comm::traffic();
    let cuts = balanced_cuts(team, &keys, &vec![1.0; keys.len()]);
    let mut own = migrate(team, &cuts, &keys, &dealt);
    own.sort_by_key(|(k, g)| (*k, g.order)); // equal keys: the single-process tie-break
    let migrated = dustysph::comm::traffic().since(&before);
    let (ko, go): (Vec<u64>, Vec<Ghost>) = own.into_iter().unzip();
    let (xo, ho, mo): (Vec<_>, Vec<_>, Vec<_>) =
        (go.iter().map(|g| g.x).collect(), go.iter().map(|g| g.h).collect(), go.iter().map(|g| g.m).collect());
    let tree = Tree::build_with_keys(&ko, &xo, &ho, &mo, cfg.sph.bucket_size, cfg.sph.group_size);
    let queries = group_queries(&tree, &xo, &ho, cfg.sph.kernel.support() * 1.5);
    let before = dustysph::comm::traffic();
    let halo =
        exchange(team, &queries, |q| exports(&tree, &xo, &ho, &sim.domain, q, Reach::Gather), |b| go[b as usize]);
    let halo_traffic = dustysph::comm::traffic().since(&before);
    // own and halo particles in the single-process order, with their keys
    let mut all: Vec<Ghost> = go.iter().chain(&halo).copied().collect();
    all.sort_by_key(|g| g.order);
    let xa: Vec<[f64; 3]> = all.iter().map(|g| g.x).collect();
    let (ha, ma): (Vec<f64>, Vec<f64>) = (all.iter().map(|g| g.h).collect(), all.iter().map(|g| g.m).collect());
    let ka = morton_keys_in(&xa, lo, hi);
    let merged = Tree::build_with_keys(&ka, &xa, &ha, &ma, cfg.sph.bucket_size, cfg.sph.group_size);
    let mine: std::collections::HashSet<u64> = go.iter().map(|g| g.order).collect();
    let prm = (cfg.sph.hfact, cfg.sph.tolh);
    let res = dustysph::with_kernel!(cfg.sph.kernel, K => densities::<K>(&merged, &xa, &ha, &ma, &sim.domain, prm,
        |a| mine.contains(&all[a].order)));
    let mut words = Vec::new();
    for (g, r) in all.iter().zip(&res) {
        if let Some(r) = r {
            words.extend([f64::from_bits(g.order), r.h, r.rho, r.omega, r.neighbours as f64]);
        }
    }
    let per_rank = [go.len() as f64, halo.len() as f64, halo_traffic.words_received as f64, migrated.words_sent as f64];
    // the distributed part's time, slowest rank (the single-process check below is not timed)
    let distributed_s = team.all_gather(&[started.elapsed().as_secs_f64()]).iter().map(|w| w[0]).fold(0.0, f64::max);
    let stats = team.all_gather(&per_rank);
    let results = team.all_gather(&words);
    if !team.is_root() {
        return Ok(());
    }
    // the same loop over every particle in one process, for comparison
    let keys_all = morton_keys_in(&gas.x, lo, hi);
    let whole = Tree::build_with_keys(&keys_all, &gas.x, &gas.h, &gas.m, cfg.sph.bucket_size, cfg.sph.group_size);
    let single = dustysph::with_kernel!(cfg.sph.kernel, K => densities::<K>(&whole, &gas.x, &gas.h, &gas.m, &sim.domain, prm, |_| true));
    let (mut differ, mut seen) = (0usize, vec![0u32; n]);
    for w in results.iter().flat_map(|r| r.chunks_exact(5)) {
        let i = w[0].to_bits() as usize;
        seen[i] += 1;
        let s = single[i].expect("every particle computed");
        let same = s.h.to_bits() == w[1].to_bits()
            && s.rho.to_bits() == w[2].to_bits()
            && s.omega.to_bits() == w[3].to_bits()
            && s.neighbours as f64 == w[4];
        differ += usize::from(!same);
    }
    let missing = seen.iter().filter(|&&s| s != 1).count();
    let col = |k: usize| stats.iter().map(|s| s[k]).collect::<Vec<f64>>();
    let (own_n, halo_n) = (col(0), col(1));
    let fmt = |v: &[f64]| v.iter().map(|x| format!("{x:.0}")).collect::<Vec<_>>().join(", ");
    if args.json {
        say!(
            "{{\"problem\": \"decomposition\", \"kernel\": \"{}\", \"threads\": {}, \"n_particles\": {n}, \
             \"wall_s\": {:.6}, \"particle_updates\": {n}, \"particle_updates_per_s\": {:.3}, \"peak_rss_bytes\": {}, \
             \"ranks\": {size}, \"n_gas\": {n}, \"own\": [{}], \"halo\": [{}], \
             \"halo_words_received\": [{}], \"migration_words_sent\": [{}], \"densities_differing\": {differ}, \
             \"particles_not_once\": {missing}}}",
            kernel_key(cfg.sph.kernel),
            rayon::current_num_threads(),
            distributed_s,
            n as f64 / distributed_s,
            peak_rss_bytes().unwrap_or(0),
            fmt(&own_n),
            fmt(&halo_n),
            fmt(&col(2)),
            fmt(&col(3))
        );
    } else {
        say!("bench decomposition: the gas of the disc, {n} particles, on {size} ranks with divided memory");
        say!("  own particles per rank (cut by partition::balanced_cuts)  {}", fmt(&own_n));
        say!("  halo particles per rank (halo::exchange)                   {}", fmt(&halo_n));
        say!("  words received for the halo per rank                       {}", fmt(&col(2)));
        say!("  densities differing from one process: {differ} of {n}; particles not computed exactly once: {missing}");
    }
    Ok(())
}

/// The softening of `prm` in words.
fn softening_text(prm: &dustysph::gravity::GravityParams) -> String {
    use dustysph::gravity::Softening;
    match (&prm.softening, prm.fixed_h) {
        (Softening::Plummer(eps), _) => format!("Plummer softening {eps}"),
        (Softening::Kernel(_), Some(h)) => format!("kernel softening of fixed length {h}"),
        (Softening::Kernel(_), None) => "kernel softening at each particle's h".into(),
    }
}

/// The sample of about 1000 particles the force errors are measured on, and the quantile
/// function of the relative errors of `a` against direct summation over them.
fn force_errors(
    a: &[dustysph::gravity::GravitySums],
    x: &[[f64; 3]],
    m: &[f64],
    h: &[f64],
    prm: &dustysph::gravity::GravityParams,
) -> (Vec<usize>, impl Fn(f64) -> f64) {
    let sample: Vec<usize> = (0..x.len()).step_by((x.len() / 1000).max(1)).collect();
    let direct = dustysph::gravity::direct_gravity(&sample, x, m, h, prm);
    use dustysph::vec3::{norm, sub};
    let mut err: Vec<f64> = sample.iter().zip(&direct).map(|(&i, d)| norm(sub(a[i].a, d.a)) / norm(d.a)).collect();
    err.sort_by(f64::total_cmp);
    (sample, move |f: f64| err[((err.len() - 1) as f64 * f).round() as usize])
}

/// `bench gravity` on many ranks with divided sources (issue 7, stage 2): each rank keeps only
/// its contiguous Morton segment of the particles, builds its tree over them, exchanges
/// locally essential trees (`dustysph::essential`) and computes gravity on its own particles.
/// Reports the times of each part (slowest rank), the imported nodes and particles, the words
/// received as a fraction of the rank's own particle data, and the force errors against
/// direct summation and against the single-process tree.
fn gravity_across_ranks(
    args: &BenchArgs,
    sim: &Simulation,
    prm: &dustysph::gravity::GravityParams,
    cfg: &dustysph::config::Config,
) -> Result<(), Failure> {
    use dustysph::essential::{exchange, target_boxes, EssentialTree};
    use dustysph::gravity::{tree_gravity, GravitySums, Source};
    use dustysph::tree::{morton_sort, Tree};
    let (team, p) = (&sim.team, &sim.particles);
    let (order, _) = morton_sort(&p.x);
    let xs: Vec<[f64; 3]> = order.iter().map(|&i| p.x[i as usize]).collect();
    let ms: Vec<f64> = order.iter().map(|&i| p.m[i as usize]).collect();
    let hs: Vec<f64> = order.iter().map(|&i| prm.fixed_h.unwrap_or(p.h[i as usize])).collect();
    let (n, size, rank) = (xs.len(), team.size(), team.rank());
    let mine = n * rank / size..n * (rank + 1) / size;
    // this rank's particles in their own Morton order (the tree needs it; its keys are of the
    // rank's own bounding box, which the global order does not follow)
    let (local, keys) = morton_sort(&xs[mine.clone()]);
    let pick = |v: &[f64]| -> Vec<f64> { local.iter().map(|&i| v[mine.start + i as usize]).collect() };
    let x: &[[f64; 3]] = &local.iter().map(|&i| xs[mine.start + i as usize]).collect::<Vec<_>>();
    let (m, h) = (&pick(&ms)[..], &pick(&hs)[..]);
    let steps = args.steps.max(1);
    let (mut t_tree, mut t_exchange, mut t_walk) = (0.0, 0.0, 0.0);
    let (mut a, mut imported, mut words) = (Vec::new(), Vec::new(), 0usize);
    let before = dustysph::comm::traffic();
    for _ in 0..steps {
        let t0 = Instant::now();
        let tree = Tree::build_with_keys(&keys, x, h, m, cfg.sph.bucket_size, cfg.sph.group_size);
        let t1 = Instant::now();
        let own = Source { tree: &tree, x, m, h };
        (imported, words) = exchange(team, &[own], prm, &target_boxes(&tree, x, h));
        let t2 = Instant::now();
        let mut sources = vec![own];
        sources.extend(imported.iter().map(EssentialTree::source));
        a = tree_gravity(&tree, x, h, &[], &sources, prm);
        t_tree += (t1 - t0).as_secs_f64();
        t_exchange += (t2 - t1).as_secs_f64();
        t_walk += t2.elapsed().as_secs_f64();
    }
    let traffic = dustysph::comm::traffic().since(&before);
    let nodes: usize = imported.iter().map(|t| t.tree.nodes.len()).sum();
    let particles: usize = imported.iter().map(|t| t.x.len()).sum();
    let received = (traffic.words_received / steps as u64) as f64;
    let per_rank = [t_tree, t_exchange, t_walk, nodes as f64, particles as f64, received, words as f64];
    let all = team.all_gather(&per_rank);
    let slowest = |k: usize, scale: f64| all.iter().map(|r| r[k]).fold(0.0, f64::max) / scale;
    let mean = |k: usize| all.iter().map(|r| r[k]).sum::<f64>() / size as f64;
    let mut in_global_order = vec![GravitySums::default(); a.len()];
    for (k, &i) in local.iter().enumerate() {
        in_global_order[i as usize] = a[k];
    }
    let a_all: Vec<GravitySums> = team.concat(&in_global_order);
    if !team.is_root() {
        return Ok(());
    }
    // the single-process tree on the error sample, for comparison
    let (sample, pick) = force_errors(&a_all, &xs, &ms, &hs, prm);
    let whole = Tree::build(&xs, &hs, &ms, cfg.sph.bucket_size, cfg.sph.group_size);
    let single = tree_gravity(&whole, &xs, &hs, &[], &[Source { tree: &whole, x: &xs, m: &ms, h: &hs }], prm);
    let (_, pick_single) = force_errors(&single, &xs, &ms, &hs, prm);
    use dustysph::vec3::{norm, sub};
    let mut vs_single: Vec<f64> =
        sample.iter().map(|&i| norm(sub(a_all[i].a, single[i].a)) / norm(single[i].a)).collect();
    vs_single.sort_by(f64::total_cmp);
    let own_words = (n / size * 5) as f64;
    let (tb, te, tw) = (slowest(0, steps as f64), slowest(1, steps as f64), slowest(2, steps as f64));
    let fraction = mean(5) / own_words;
    let others = (n - n / size) as f64;
    let threads = rayon::current_num_threads();
    let theta = prm.theta;
    if args.json {
        say!(
            "{{\"problem\": \"gravity\", \"kernel\": \"{}\", \"ranks\": {size}, \"threads\": {threads}, \"n_particles\": {n}, \
             \"opening_angle\": {theta}, \"tree_build_s\": {tb:.6}, \"exchange_s\": {te:.6}, \"wall_s\": {:.6}, \
             \"particle_updates\": {n}, \"particle_updates_per_s\": {:.3}, \"imported_nodes\": {:.0}, \
             \"imported_particles\": {:.0}, \"imported_particle_fraction\": {:.4}, \"words_received\": {:.0}, \
             \"received_fraction\": {fraction:.4}, \
             \"median_error\": {:.3e}, \"p99_error\": {:.3e}, \"single_median_error\": {:.3e}, \
             \"single_p99_error\": {:.3e}, \"max_difference_from_single\": {:.3e}, \"peak_rss_bytes\": {}}}",
            kernel_key(cfg.sph.kernel),
            te + tw,
            n as f64 / (te + tw),
            mean(3),
            mean(4),
            mean(4) / others,
            mean(5),
            pick(0.5),
            pick(0.99),
            pick_single(0.5),
            pick_single(0.99),
            vs_single.last().copied().unwrap_or(0.0),
            peak_rss_bytes().unwrap_or(0)
        );
    } else {
        say!(
            "bench gravity: Plummer sphere, N = {n} on {size} ranks of {threads} threads, opening angle {theta}, {}, divided sources",
            softening_text(prm)
        );
        say!("  tree build (own particles)  {tb:>12.6} s");
        say!("  essential-tree exchange     {te:>12.6} s");
        say!("  gravity on own particles    {tw:>12.6} s  ({:.4e} particles/s in all)", n as f64 / (te + tw));
        say!(
            "  imported per rank           {:.0} nodes, {:.0} particles ({:.1}% of the others'), {:.0} words ({:.1}% of 5 words per own particle)",
            mean(3),
            mean(4),
            100.0 * mean(4) / others,
            mean(5),
            100.0 * fraction
        );
        say!(
            "  force error vs direct       median {:.2e}, 99th percentile {:.2e} ({} particles)",
            pick(0.5),
            pick(0.99),
            sample.len()
        );
        say!(
            "  single-process tree         median {:.2e}, 99th percentile {:.2e}",
            pick_single(0.5),
            pick_single(0.99)
        );
        say!("  largest difference from it  {:.2e} (relative)", vs_single.last().copied().unwrap_or(0.0));
    }
    Ok(())
}

/// Tree gravity alone on a Plummer sphere: build + evaluation time and accuracy.
fn gravity(args: &BenchArgs) -> Result<(), Failure> {
    use dustysph::gravity::{tree_gravity, GravityParams, Softening, Source};
    use dustysph::tree::{morton_sort, Tree};
    let mut keys = vec![format!("setup.n_gas={}", args.n.max(100))];
    if let Some(k) = &args.kernel {
        keys.push(format!("sph.kernel=\"{k}\""));
    }
    keys.extend(args.set.iter().cloned());
    let cfg = resolve(Some("plummer"), &keys)?;
    let theta = cfg.gravity.opening_angle;
    // the particles with their SPH smoothing lengths (the engine's first density pass)
    let sim = Simulation::new(cfg.clone(), setups::build(&cfg)?).map_err(engine_failure)?;
    let p = &sim.particles;
    // the configured softening (the Plummer setup's default: kernel softening at each h)
    let prm = cfg.gravity_params().unwrap_or(GravityParams {
        g: 1.0,
        theta,
        softening: Softening::Kernel(cfg.softening_table()),
        fixed_h: None,
    });
    let steps = args.steps.max(1);
    if sim.team.size() > 1 {
        return gravity_across_ranks(args, &sim, &prm, &cfg);
    }
    let (mut t_tree, mut t_walk) = (0.0, 0.0);
    let (mut xs, mut ms, mut hs, mut a) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..steps {
        let t0 = Instant::now();
        let (order, sorted) = morton_sort(&p.x);
        xs = order.iter().map(|&i| p.x[i as usize]).collect();
        ms = order.iter().map(|&i| p.m[i as usize]).collect();
        hs = order.iter().map(|&i| prm.fixed_h.unwrap_or(p.h[i as usize])).collect();
        let tree = Tree::build_with_keys(&sorted, &xs, &hs, &ms, cfg.sph.bucket_size, cfg.sph.group_size);
        let t1 = Instant::now();
        let src = Source { tree: &tree, x: &xs, m: &ms, h: &hs };
        a = tree_gravity(&tree, &xs, &hs, &[], &[src], &prm);
        t_tree += (t1 - t0).as_secs_f64();
        t_walk += t1.elapsed().as_secs_f64();
    }
    let (sample, pick) = force_errors(&a, &xs, &ms, &hs, &prm);
    let (tb, tw, n) = (t_tree / steps as f64, t_walk / steps as f64, xs.len());
    let threads = rayon::current_num_threads();
    if args.json {
        say!(
            "{{\"problem\": \"gravity\", \"kernel\": \"{}\", \"threads\": {threads}, \"n_particles\": {n}, \"opening_angle\": {theta}, \
             \"tree_build_s\": {tb:.6}, \"wall_s\": {tw:.6}, \"particle_updates\": {n}, \"particle_updates_per_s\": {:.3}, \
             \"median_error\": {:.3e}, \"p99_error\": {:.3e}, \"peak_rss_bytes\": {}}}",
            kernel_key(cfg.sph.kernel),
            n as f64 / tw,
            pick(0.5),
            pick(0.99),
            peak_rss_bytes().unwrap_or(0)
        );
    } else {
        say!(
            "bench gravity: Plummer sphere, N = {n}, {threads} threads, opening angle {theta}, {}",
            softening_text(&prm)
        );
        say!("  tree build               {tb:>12.6} s");
        say!("  gravity on every particle {tw:>11.6} s  ({:.4e} particles/s)", n as f64 / tw);
        say!(
            "  force error vs direct    median {:.2e}, 99th percentile {:.2e} ({} particles)",
            pick(0.5),
            pick(0.99),
            sample.len()
        );
    }
    Ok(())
}
