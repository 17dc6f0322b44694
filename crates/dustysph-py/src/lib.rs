//! `dustysph._core`: the Rust simulation core for Python (PyO3). The Python class
//! `dustysph.Simulation` (python/dustysph/simulation.py) wraps [`Core`]; everything here is a
//! thin adapter over the library's setups, engine, driver and I/O.
//!
//! Particle arrays are returned as new numpy arrays: the engine re-sorts the particles along the
//! Morton curve at every tree build, so a view into its memory would be invalidated (and moved)
//! by the next step. The steps run with the GIL released; Ctrl-C is honoured between steps.

use dustysph::config::{apply_override, Config};
use dustysph::driver::{self, RunControl};
use dustysph::{io, setups, Simulation};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::Path;
use std::sync::atomic::AtomicUsize;
use std::sync::Arc;

fn value_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The configuration of a TOML text (may be empty) with `KEY=VALUE` overrides.
fn config_of(text: &str, sets: &[String]) -> PyResult<Config> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| value_err(format!("not valid TOML: {e}")))?;
    for s in sets {
        apply_override(&mut table, s).map_err(value_err)?;
    }
    setups::resolve(&table).map_err(value_err)
}

/// A simulation owned by Python.
#[pyclass(module = "dustysph._core")]
struct Core {
    sim: Simulation,
    snapshots: usize,
}

#[pymethods]
impl Core {
    /// A new simulation of a TOML configuration text with `KEY=VALUE` overrides, at t = 0.
    #[staticmethod]
    fn from_config(py: Python<'_>, text: &str, sets: Vec<String>) -> PyResult<Core> {
        let cfg = config_of(text, &sets)?;
        let sim = py.detach(|| {
            let ic = setups::build(&cfg).map_err(|e| e.to_string())?;
            Simulation::new(cfg, ic).map_err(|e| e.to_string())
        });
        Ok(Core { sim: sim.map_err(value_err)?, snapshots: 0 })
    }

    /// A new simulation from a Phantom full dump (particles, sinks, time, units, grains and EOS
    /// from the dump; the rest from the configuration).
    #[staticmethod]
    fn from_dump(py: Python<'_>, path: &str, text: &str, sets: Vec<String>) -> PyResult<Core> {
        let mut cfg = config_of(text, &sets)?;
        let from = io::phantom_sim::read_initial_conditions(Path::new(path), &mut cfg).map_err(value_err)?;
        let mut sim = py.detach(|| Simulation::new(cfg, from.ic)).map_err(value_err)?;
        sim.t = from.time;
        Ok(Core { sim, snapshots: 0 })
    }

    /// The simulation stored in a checkpoint file, bit for bit.
    #[staticmethod]
    fn from_checkpoint(path: &str) -> PyResult<Core> {
        let cp = io::checkpoint::Checkpoint::read(Path::new(path)).map_err(value_err)?;
        let (sim, snapshots) = driver::simulation_of(&cp).map_err(|e| value_err(format!("{path}: {e}")))?;
        Ok(Core { sim, snapshots })
    }

    /// Every configuration key, dotted (`setup.n_gas`, ...).
    #[staticmethod]
    fn keys() -> Vec<String> {
        Config::all_keys().into_iter().map(|k| k.replace("r#type", "type")).collect()
    }

    /// Take one step of `dt` (default: the step the criteria allow); the step taken.
    #[pyo3(signature = (dt=None))]
    fn step(&mut self, py: Python<'_>, dt: Option<f64>) -> PyResult<f64> {
        let dt = dt.unwrap_or(self.sim.dt_next);
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(value_err(format!("dt = {dt}: must be > 0")));
        }
        let sim = &mut self.sim;
        py.detach(|| sim.step(dt)).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(dt)
    }

    /// Step until t (landing on it exactly); the number of steps.
    fn advance_to(&mut self, py: Python<'_>, t: f64) -> PyResult<u64> {
        let mut steps = 0;
        while self.sim.t < t {
            let sim = &mut self.sim;
            py.detach(|| driver::step_toward(sim, t)).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            steps += 1;
            if py.check_signals().is_err() {
                return Err(PyKeyboardInterrupt::new_err(format!(
                    "interrupted at t = {} after {steps} steps",
                    self.sim.t
                )));
            }
        }
        Ok(steps)
    }

    /// Run to `run.t_end` with the CLI's run loop (snapshots, .ev files, checkpoints) into `out`;
    /// (steps, snapshot paths). A directory that already holds snapshots of this run is
    /// continued (numbering goes on, nothing is overwritten).
    fn run(&mut self, py: Python<'_>, out: &str) -> PyResult<(u64, Vec<String>)> {
        let flag = Arc::new(AtomicUsize::new(0));
        let control = RunControl { stop: Some(Arc::clone(&flag)), resumed: None, quiet: true };
        let dir = Path::new(out);
        let resume = io::next_snapshot_index(dir, &self.sim.cfg.run.name).map(|next| driver::Resume {
            snapshots: next.max(self.snapshots),
            checkpoint: io::checkpoint::list_of(dir, &self.sim.cfg.run.name).last().map_or(0, |(k, _)| *k),
            path: dir.to_path_buf(),
            skipped: Vec::new(),
        });
        let sim = &mut self.sim;
        let summary = py
            .detach(|| driver::run_with(sim, dir, &control, resume.as_ref(), |_| {}))
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        self.snapshots += summary.snapshots.len();
        Ok((summary.steps, summary.snapshots.iter().map(|p| p.display().to_string()).collect()))
    }

    /// Change loop settings (`run.*`, `output.*`) by `KEY=VALUE` overrides.
    fn set(&mut self, sets: Vec<String>) -> PyResult<()> {
        let mut table = toml::Table::new();
        for s in &sets {
            let key = s.split_once('=').map_or(s.as_str(), |(k, _)| k.trim());
            if !(key.starts_with("run.") || key.starts_with("output.")) {
                return Err(value_err(format!("{key}: only run.* and output.* may change during a run")));
            }
            apply_override(&mut table, s).map_err(value_err)?;
        }
        self.sim.cfg.apply_table(&table).map_err(value_err)
    }

    /// Write a snapshot: `format` "hdf5" or "phantom".
    fn write_snapshot(&self, path: &str, format: &str) -> PyResult<()> {
        let p = Path::new(path);
        match format {
            "hdf5" => io::snapshot::write(p, &self.sim).map_err(|e| PyOSError::new_err(format!("{path}: {e}"))),
            "phantom" => io::phantom_sim::write(p, &self.sim, self.snapshots).map_err(PyOSError::new_err),
            other => Err(value_err(format!("format = {other:?}: must be \"hdf5\" or \"phantom\""))),
        }
    }

    /// Write a checkpoint (the whole state, bit for bit).
    fn write_checkpoint(&self, path: &str) -> PyResult<()> {
        driver::checkpoint_of(&self.sim, self.snapshots)
            .write(Path::new(path))
            .map_err(|e| PyOSError::new_err(format!("{path}: {e}")))
    }

    /// A time in code units from a number or a string with units ("100 yr", "2 orbits @ 100 au"),
    /// parsed as the configuration parses run.t_end.
    fn time(&self, text: &str) -> PyResult<f64> {
        let units = self.sim.cfg.unit_system().map_err(value_err)?;
        dustysph::units::parse_quantity(text, dustysph::units::Dim::TIME, &units).map_err(value_err)
    }

    /// The current time [code time].
    #[getter]
    fn t(&self) -> f64 {
        self.sim.t
    }

    /// Steps taken.
    #[getter]
    fn steps(&self) -> u64 {
        self.sim.step
    }

    /// The step the criteria allow next [code time].
    #[getter]
    fn dt_next(&self) -> f64 {
        self.sim.dt_next
    }

    /// Particle updates so far.
    #[getter]
    fn updates(&self) -> u64 {
        self.sim.updates
    }

    /// The resolved configuration as `dustysph params` prints it.
    #[getter]
    fn config(&self) -> String {
        self.sim.cfg.annotated_toml()
    }

    /// Every key as (`section:key`, TOML text).
    #[getter]
    fn parameters(&self) -> Vec<(String, String)> {
        self.sim.cfg.flattened()
    }

    /// Number of dust species.
    #[getter]
    fn n_species(&self) -> usize {
        self.sim.dust.len()
    }

    /// cgs values of the code units: udist, umass, utime.
    fn units(&self) -> PyResult<(f64, f64, f64)> {
        let u = self.sim.cfg.unit_system().map_err(value_err)?;
        Ok((u.udist, u.umass, u.utime))
    }

    /// Kernel support in units of h, hfact, and each species' grain size and density [code].
    fn scheme(&self) -> (f64, f64, Vec<(f64, f64)>) {
        let grains = self.sim.dust.iter().map(|d| (d.grain.size, d.grain.density)).collect();
        (self.sim.cfg.sph.kernel.support(), self.sim.cfg.sph.hfact, grains)
    }

    /// The arrays of phase `phase` (0 gas, k + 1 dust species k), in id order, as new numpy
    /// arrays: iorig, x (n, 3), v (n, 3), a (n, 3), mass, h, rho, u, fixed, and t_s for dust.
    fn arrays<'py>(&self, py: Python<'py>, phase: usize) -> PyResult<Bound<'py, PyDict>> {
        let p = match phase {
            0 => &self.sim.particles,
            k if k <= self.sim.dust.len() => &self.sim.dust[k - 1].particles,
            k => {
                return Err(value_err(format!("phase {k}: 0 is the gas, 1..{} the dust species", self.sim.dust.len())))
            }
        };
        let order = p.order_by_id();
        let d = PyDict::new(py);
        let col = |v: &[f64]| PyArray1::from_vec(py, order.iter().map(|&i| v[i]).collect());
        let vec3 = |v: &[[f64; 3]]| -> PyResult<Bound<'py, PyArray2<f64>>> {
            let flat: Vec<f64> = order.iter().flat_map(|&i| v[i]).collect();
            PyArray1::from_vec(py, flat).reshape([order.len(), 3])
        };
        d.set_item("iorig", PyArray1::from_vec(py, order.iter().map(|&i| p.id[i] as i64).collect()))?;
        d.set_item("x", vec3(&p.x)?)?;
        d.set_item("v", vec3(&p.v)?)?;
        d.set_item("a", vec3(&p.a)?)?;
        d.set_item("mass", col(&p.m))?;
        d.set_item("h", col(&p.h))?;
        d.set_item("rho", col(&p.rho))?;
        d.set_item("u", col(&p.u))?;
        d.set_item("fixed", PyArray1::from_vec(py, order.iter().map(|&i| p.fixed[i]).collect()))?;
        if phase > 0 {
            let t_s = &self.sim.dust[phase - 1].t_s;
            d.set_item(
                "t_s",
                PyArray1::from_vec(py, order.iter().map(|&i| t_s.get(i).copied().unwrap_or(f64::INFINITY)).collect()),
            )?;
        }
        Ok(d)
    }

    /// The sinks: x (n, 3), v (n, 3), m, h (accretion radius), hsoft, maccreted, spin (n, 3).
    fn sinks<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.sim.sinks;
        let d = PyDict::new(py);
        let vec3 = |v: &[[f64; 3]]| -> PyResult<Bound<'py, PyArray2<f64>>> {
            PyArray1::from_vec(py, v.iter().flatten().copied().collect()).reshape([v.len(), 3])
        };
        d.set_item("x", vec3(&s.x)?)?;
        d.set_item("v", vec3(&s.v)?)?;
        d.set_item("spin", vec3(&s.spin)?)?;
        d.set_item("m", PyArray1::from_slice(py, &s.m))?;
        d.set_item("h", PyArray1::from_slice(py, &s.r_acc))?;
        d.set_item("hsoft", PyArray1::from_slice(py, &s.softening))?;
        d.set_item("maccreted", PyArray1::from_slice(py, &s.accreted_mass))?;
        Ok(d)
    }

    /// Conserved totals: mass, momentum, angular momentum, energies [code units].
    fn totals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = self.sim.totals();
        let d = PyDict::new(py);
        d.set_item("mass", t.mass)?;
        d.set_item("ekin", t.ekin)?;
        d.set_item("etherm", t.etherm)?;
        d.set_item("epot", t.epot)?;
        d.set_item("etot", t.ekin + t.etherm + t.epot)?;
        d.set_item("momentum", t.momentum.to_vec())?;
        d.set_item("angular_momentum", t.angular_momentum.to_vec())?;
        d.set_item("sink_mass", t.sink_mass)?;
        d.set_item("dust_mass", t.dust_mass)?;
        Ok(d)
    }
}

/// The module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Core>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
