//! The simulation's whole state as a checkpoint and back, so that a restarted run continues bit
//! for bit as if it had never stopped: every particle array (the accelerations, time-step bins
//! and step ticks of individual steps included), the sinks, the counters, the configuration as
//! `dustysph params` prints it (it parses back to the same bits), and the quantities carried
//! from one force evaluation to the next. The trees are rebuilt on reading: the particles are
//! stored in the Morton order of their present positions, so the rebuild reproduces them.

use super::{Accreted, DustSpecies, LoopTimings, Simulation};
use crate::config::Config;
use crate::domain::{Domain, FlowBoundary};
use crate::io::checkpoint::Checkpoint;
use crate::particles::Particles;
use crate::sinks::Sinks;
use crate::tree::Tree;
use crate::vec3::Vec3;

fn flat3(v: &[Vec3]) -> Vec<f64> {
    v.iter().flat_map(|x| *x).collect()
}

fn unflat3(v: &[f64], name: &str) -> Result<Vec<Vec3>, String> {
    if !v.len().is_multiple_of(3) {
        return Err(format!("entry `{name}`: {} values is not a whole number of vectors", v.len()));
    }
    Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn put_particles(c: &mut Checkpoint, pre: &str, p: &Particles) {
    let k = |s: &str| format!("{pre}.{s}");
    c.put_u64(&k("id"), p.id.clone());
    c.put_f64(&k("x"), flat3(&p.x));
    c.put_f64(&k("v"), flat3(&p.v));
    c.put_f64(&k("a"), flat3(&p.a));
    c.put_f64(&k("a_ext"), flat3(&p.a_ext));
    c.put_f64(&k("phi"), p.phi.clone());
    c.put_f64(&k("m"), p.m.clone());
    c.put_f64(&k("h"), p.h.clone());
    c.put_f64(&k("rho"), p.rho.clone());
    c.put_f64(&k("omega"), p.omega.clone());
    c.put_f64(&k("u"), p.u.clone());
    c.put_f64(&k("du_dt"), p.du_dt.clone());
    c.put_u8(&k("fixed"), p.fixed.iter().map(|&b| u8::from(b)).collect());
    c.put_u8(&k("active"), p.active.iter().map(|&b| u8::from(b)).collect());
    c.put_u8(&k("bin"), p.bin.clone());
    c.put_u64(&k("step_ticks"), p.step_ticks.iter().flat_map(|t| *t).collect());
    c.put_f64(&k("dt_want"), p.dt_want.clone());
    c.put_f64(&k("soft"), p.soft.clone());
    c.put_f64(&k("grad_v"), p.grad_v.iter().flat_map(|g| g.iter().flatten().copied().collect::<Vec<_>>()).collect());
}

fn get_particles(c: &Checkpoint, pre: &str) -> Result<Particles, String> {
    let k = |s: &str| format!("{pre}.{s}");
    let f = |s: &str| c.f64s(&k(s)).map(<[f64]>::to_vec);
    let v3 = |s: &str| c.f64s(&k(s)).and_then(|v| unflat3(v, &k(s)));
    let flags = |s: &str| c.u8s(&k(s)).map(|v| v.iter().map(|&b| b != 0).collect::<Vec<bool>>());
    let ticks = c.u64s(&k("step_ticks"))?;
    let grad = c.f64s(&k("grad_v"))?;
    let p = Particles {
        id: c.u64s(&k("id"))?.to_vec(),
        x: v3("x")?,
        v: v3("v")?,
        a: v3("a")?,
        a_ext: v3("a_ext")?,
        phi: f("phi")?,
        m: f("m")?,
        h: f("h")?,
        rho: f("rho")?,
        omega: f("omega")?,
        u: f("u")?,
        du_dt: f("du_dt")?,
        fixed: flags("fixed")?,
        active: flags("active")?,
        bin: c.u8s(&k("bin"))?.to_vec(),
        step_ticks: ticks.chunks_exact(2).map(|t| [t[0], t[1]]).collect(),
        dt_want: f("dt_want")?,
        soft: f("soft")?,
        grad_v: grad.chunks_exact(9).map(|g| [[g[0], g[1], g[2]], [g[3], g[4], g[5]], [g[6], g[7], g[8]]]).collect(),
        rho_gas_site: Vec::new(),
    };
    let n = p.id.len();
    let lens = [
        p.x.len(),
        p.v.len(),
        p.a.len(),
        p.a_ext.len(),
        p.phi.len(),
        p.m.len(),
        p.h.len(),
        p.rho.len(),
        p.omega.len(),
        p.u.len(),
        p.du_dt.len(),
        p.fixed.len(),
        p.active.len(),
        p.bin.len(),
        p.step_ticks.len(),
        p.dt_want.len(),
        p.soft.len(),
    ];
    if lens.iter().any(|&l| l != n) || !(p.grad_v.is_empty() || p.grad_v.len() == n) {
        return Err(format!("the arrays of `{pre}` have different lengths ({n} ids)"));
    }
    Ok(p)
}

fn put_sinks(c: &mut Checkpoint, s: &Sinks) {
    c.put_u64("sinks.id", s.id.clone());
    c.put_f64("sinks.m", s.m.clone());
    c.put_f64("sinks.x", flat3(&s.x));
    c.put_f64("sinks.v", flat3(&s.v));
    c.put_f64("sinks.a", flat3(&s.a));
    c.put_f64("sinks.spin", flat3(&s.spin));
    c.put_f64("sinks.r_acc", s.r_acc.clone());
    c.put_f64("sinks.softening", s.softening.clone());
    c.put_f64("sinks.accreted_mass", s.accreted_mass.clone());
    c.put_u64("sinks.accreted_count", s.accreted_count.clone());
}

fn get_sinks(c: &Checkpoint) -> Result<Sinks, String> {
    let v3 = |s: &str| c.f64s(s).and_then(|v| unflat3(v, s));
    Ok(Sinks {
        id: c.u64s("sinks.id")?.to_vec(),
        m: c.f64s("sinks.m")?.to_vec(),
        x: v3("sinks.x")?,
        v: v3("sinks.v")?,
        a: v3("sinks.a")?,
        spin: v3("sinks.spin")?,
        r_acc: c.f64s("sinks.r_acc")?.to_vec(),
        softening: c.f64s("sinks.softening")?.to_vec(),
        accreted_mass: c.f64s("sinks.accreted_mass")?.to_vec(),
        accreted_count: c.u64s("sinks.accreted_count")?.to_vec(),
    })
}

/// The accreted particles (none in checkpoints written before they were recorded).
fn get_accreted(c: &Checkpoint) -> Result<Vec<Accreted>, String> {
    if !c.entries.contains_key("accreted.id") {
        return Ok(Vec::new());
    }
    let (id, phase, m, h) =
        (c.u64s("accreted.id")?, c.u64s("accreted.phase")?, c.f64s("accreted.m")?, c.f64s("accreted.h")?);
    let (x, v) = (unflat3(c.f64s("accreted.x")?, "accreted.x")?, unflat3(c.f64s("accreted.v")?, "accreted.v")?);
    let n = id.len();
    if [phase.len(), m.len(), h.len(), x.len(), v.len()].iter().any(|&l| l != n) {
        return Err(format!("the accreted-particle arrays have different lengths ({n} ids)"));
    }
    Ok((0..n).map(|i| Accreted { id: id[i], phase: phase[i] as usize, x: x[i], v: v[i], m: m[i], h: h[i] }).collect())
}

/// An optional pair of numbers: empty when None.
fn opt_pair(v: Option<(f64, f64)>) -> Vec<f64> {
    v.map(|(a, b)| vec![a, b]).unwrap_or_default()
}

/// FNV-1a over 64-bit words.
struct Digest(u64);

impl Digest {
    fn words(&mut self, w: impl IntoIterator<Item = u64>) {
        for w in w {
            for byte in w.to_le_bytes() {
                self.0 = (self.0 ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    fn floats<'a>(&mut self, x: impl IntoIterator<Item = &'a f64>) {
        self.words(x.into_iter().map(|v| v.to_bits()));
    }
}

impl Simulation {
    /// A digest of the evolving state (time, step, every particle's id, position, velocity,
    /// h, u, bin and step ticks, and the sinks): equal on every rank of an MPI run, as they
    /// hold the same replicated state (`crate::comm`).
    pub fn digest(&self) -> u64 {
        let mut d = Digest(0xcbf2_9ce4_8422_2325);
        d.floats(&[self.t, self.dt_next]);
        d.words([self.step, self.updates]);
        for p in self.phases() {
            d.words(p.id.iter().copied());
            d.floats(p.x.iter().chain(&p.v).flatten());
            d.floats(p.h.iter().chain(&p.u));
            d.words(p.bin.iter().map(|&b| u64::from(b)));
            d.words(p.step_ticks.iter().flatten().copied());
        }
        let s = &self.sinks;
        d.words(s.id.iter().copied());
        d.floats(s.m.iter().chain(s.x.iter().chain(&s.v).flatten()));
        d.0
    }

    /// The whole state as a checkpoint.
    pub fn to_checkpoint(&self) -> Checkpoint {
        let mut c = Checkpoint::default();
        c.put_text("config", &self.cfg.annotated_toml());
        c.put_text("version", env!("CARGO_PKG_VERSION"));
        put_particles(&mut c, "gas", &self.particles);
        c.put_u64("dust.count", vec![self.dust.len() as u64]);
        for (k, d) in self.dust.iter().enumerate() {
            put_particles(&mut c, &format!("dust{k}"), &d.particles);
            c.put_f64(&format!("dust{k}.t_s"), d.t_s.clone());
            c.put_f64(&format!("dust{k}.rho_gas_site"), d.particles.rho_gas_site.clone());
        }
        let d = &self.domain;
        c.put_f64("domain.lo", d.lo.to_vec());
        c.put_f64("domain.hi", d.hi.to_vec());
        c.put_u8("domain.periodic", d.periodic.iter().map(|&p| u8::from(p)).collect());
        c.put_f64("flow", self.flow.map(|f| vec![f.x_in, f.x_out]).unwrap_or_default());
        c.put_f64("t", vec![self.t]);
        c.put_u64("step", vec![self.step]);
        c.put_f64("dt_next", vec![self.dt_next]);
        c.put_f64("pressure", self.pressure.clone());
        c.put_f64("sound_speed", self.sound_speed.clone());
        c.put_f64("correction_error", vec![self.correction_error]);
        c.put_u64("reevaluations", vec![self.reevaluations]);
        c.put_f64("dt_drag", vec![self.dt_drag]);
        c.put_u64("gas_t_s.count", vec![self.gas_t_s.len() as u64]);
        for (k, t) in self.gas_t_s.iter().enumerate() {
            c.put_f64(&format!("gas_t_s.{k}"), t.clone());
        }
        put_sinks(&mut c, &self.sinks);
        c.put_f64("external_accreted", vec![self.external_accreted]);
        let acc = &self.accreted;
        c.put_u64("accreted.id", acc.iter().map(|a| a.id).collect());
        c.put_u64("accreted.phase", acc.iter().map(|a| a.phase as u64).collect());
        c.put_f64("accreted.x", acc.iter().flat_map(|a| a.x).collect());
        c.put_f64("accreted.v", acc.iter().flat_map(|a| a.v).collect());
        c.put_f64("accreted.m", acc.iter().map(|a| a.m).collect());
        c.put_f64("accreted.h", acc.iter().map(|a| a.h).collect());
        c.put_u64("counters", vec![self.substeps, self.updates, self.block_substeps, self.h_capped as u64]);
        c.put_f64("relaxation", opt_pair(self.relaxation));
        c.put_f64("spun_down", opt_pair(self.spun_down.map(|(t, n)| (t, n as f64))));
        c.put_f64("omega_max", vec![self.omega_max]);
        c.put_u64("a_grav.count", vec![self.a_grav.len() as u64]);
        for (k, a) in self.a_grav.iter().enumerate() {
            c.put_f64(&format!("a_grav.{k}"), flat3(a));
        }
        c
    }

    /// A simulation continued from a checkpoint: the same state, bit for bit, with fresh trees
    /// and zeroed loop timings.
    pub fn from_checkpoint(c: &Checkpoint) -> Result<Simulation, String> {
        let text = c.text("config")?;
        let table: toml::Table = toml::from_str(text).map_err(|e| format!("the stored configuration: {e}"))?;
        let mut cfg = Config::default();
        cfg.apply_table(&table).map_err(|e| format!("the stored configuration: {e}"))?;
        let grains = cfg.grains();
        let n_dust = c.u64("dust.count")? as usize;
        if n_dust != grains.len() {
            return Err(format!("{n_dust} dust species stored but the configuration lists {}", grains.len()));
        }
        let mut dust = Vec::with_capacity(n_dust);
        for (k, grain) in grains.into_iter().enumerate() {
            let mut particles = get_particles(c, &format!("dust{k}"))?;
            particles.rho_gas_site = c.f64s(&format!("dust{k}.rho_gas_site"))?.to_vec();
            if !particles.rho_gas_site.is_empty() && particles.rho_gas_site.len() != particles.len() {
                return Err(format!(
                    "dust{k}.rho_gas_site has {} entries for {} particles",
                    particles.rho_gas_site.len(),
                    particles.len()
                ));
            }
            dust.push(DustSpecies {
                grain,
                particles,
                t_s: c.f64s(&format!("dust{k}.t_s"))?.to_vec(),
                tree: Tree::default(),
            });
        }
        let arr3 = |name: &str| -> Result<[f64; 3], String> {
            c.f64s(name)?.try_into().map_err(|_| format!("entry `{name}` must hold 3 values"))
        };
        let periodic = c.u8s("domain.periodic")?;
        if periodic.len() != 3 {
            return Err("entry `domain.periodic` must hold 3 values".into());
        }
        let domain = Domain {
            lo: arr3("domain.lo")?,
            hi: arr3("domain.hi")?,
            periodic: [periodic[0] != 0, periodic[1] != 0, periodic[2] != 0],
        };
        let flow = match c.f64s("flow")? {
            [x_in, x_out] => Some(FlowBoundary { x_in: *x_in, x_out: *x_out }),
            _ => None,
        };
        let counters = c.u64s("counters")?;
        if counters.len() != 4 {
            return Err("entry `counters` must hold 4 values".into());
        }
        let pair = |name: &str| -> Result<Option<(f64, f64)>, String> {
            Ok(match c.f64s(name)? {
                [a, b] => Some((*a, *b)),
                _ => None,
            })
        };
        let gas_t_s = (0..c.u64("gas_t_s.count")?)
            .map(|k| c.f64s(&format!("gas_t_s.{k}")).map(<[f64]>::to_vec))
            .collect::<Result<_, _>>()?;
        let a_grav = (0..c.u64("a_grav.count")?)
            .map(|k| {
                let name = format!("a_grav.{k}");
                c.f64s(&name).and_then(|v| unflat3(v, &name))
            })
            .collect::<Result<_, _>>()?;
        let mut sim = Simulation {
            eos: cfg.eos(),
            hydro: cfg.hydro_params(),
            drag: cfg.drag_params(),
            gravity: cfg.gravity_params(),
            softening_table: cfg.softening_table(),
            cfg,
            particles: get_particles(c, "gas")?,
            dust,
            domain,
            flow,
            t: c.f64("t")?,
            step: c.u64("step")?,
            dt_next: c.f64("dt_next")?,
            timings: LoopTimings::default(),
            pressure: c.f64s("pressure")?.to_vec(),
            sound_speed: c.f64s("sound_speed")?.to_vec(),
            correction_error: c.f64("correction_error")?,
            reevaluations: c.u64("reevaluations")?,
            dt_drag: c.f64("dt_drag")?,
            gas_t_s,
            sinks: get_sinks(c)?,
            external_accreted: c.f64("external_accreted")?,
            accreted: get_accreted(c)?,
            substeps: counters[0],
            updates: counters[1],
            drag_limited_updates: 0,
            block_substeps: counters[2],
            h_capped: counters[3] as usize,
            spare_rows: Default::default(),
            relaxation: pair("relaxation")?,
            spun_down: pair("spun_down")?.map(|(t, n)| (t, n as u64)),
            omega_max: c.f64("omega_max")?,
            a_grav,
            tree: Tree::default(),
            refits_since_build: 0,
            team: crate::comm::world(),
            dividing: false,
            sort_keys: Vec::new(),
            cuts: Default::default(),
            pending_widen: None,
        };
        let ids_before: Vec<Vec<u64>> = sim.phases().map(|p| p.id.clone()).collect();
        // every rank holds the whole set; divided memory cuts it at the first step's build
        sim.rebuild_whole_trees();
        sim.follow_mpi_memory();
        let ids_after: Vec<Vec<u64>> = sim.phases().map(|p| p.id.clone()).collect();
        if ids_before != ids_after {
            return Err(
                "the stored particles are not in the Morton order of their positions (a damaged checkpoint?)".into()
            );
        }
        Ok(sim)
    }
}
