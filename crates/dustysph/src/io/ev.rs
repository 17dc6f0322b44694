//! Global diagnostics in Phantom's `.ev` text layout (ECOSYSTEM.md §1.10), read by sarracen's
//! `read_phantom_ev`, plonk's `load_ev` and `splash -ev`.
//!
//! Header: `#` then one `(1x,'[',i2.2,1x,a11,']',2x)` label per column; rows: `1pe18.10,1x` per
//! column. Phantom's columns come first (emag, epot, erad are 0 for gas-only hydro without
//! gravity), followed by dustysph's extra columns: the linear and angular momentum vectors, the
//! number of particles (gas + dust), and the mass and momentum of each dust species. All values
//! in code units.

use crate::engine::Totals;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

/// Column labels, in order.
pub const COLUMNS: [&str; 25] = [
    "time",
    "ekin",
    "etherm",
    "emag",
    "epot",
    "etot",
    "erad",
    "totmom",
    "angtot",
    "rho max",
    "rho ave",
    "dt",
    "totentrop",
    "rmsmach",
    "vrms",
    "xcom",
    "ycom",
    "zcom",
    "px",
    "py",
    "pz",
    "Lx",
    "Ly",
    "Lz",
    "npart",
];

/// Fortran `1pe18.10`: one digit before the point, 10 after, `E±XX` exponent, width 18.
pub fn fortran_e18_10(x: f64) -> String {
    if !x.is_finite() {
        return format!(
            "{:>18}",
            if x.is_nan() {
                "NaN"
            } else if x > 0.0 {
                "Infinity"
            } else {
                "-Infinity"
            }
        );
    }
    let s = format!("{x:.10E}");
    let (mant, exp) = s.split_once('E').expect("exponent");
    let e: i32 = exp.parse().expect("integer exponent");
    let exp_txt =
        if e.abs() < 100 { format!("E{}{:02}", if e < 0 { '-' } else { '+' }, e.abs()) } else { format!("{e:+04}") };
    format!("{:>18}", format!("{mant}{exp_txt}"))
}

/// Column labels for a run with `n_species` dust species: Phantom's, dustysph's, then the mass
/// and momentum of each species.
pub fn columns(n_species: usize) -> Vec<String> {
    let mut c: Vec<String> = COLUMNS.iter().map(|s| s.to_string()).collect();
    for k in 1..=n_species {
        for q in ["mdust", "pxdust", "pydust", "pzdust"] {
            c.push(format!("{q}{k:03}"));
        }
    }
    c
}

/// The header line.
pub fn header(n_species: usize) -> String {
    header_of(columns(n_species).iter().map(String::as_str))
}

/// The header line of the labels `cols`: `#` then `(1x,'[',i2.2,1x,a11,']',2x)` per column.
fn header_of<'a>(cols: impl IntoIterator<Item = &'a str>) -> String {
    let mut s = String::from("#");
    for (i, c) in cols.into_iter().enumerate() {
        s.push_str(&format!(" [{:02} {:>11}]  ", i + 1, c));
    }
    s
}

/// Append one row of `1pe18.10,1x` values and flush it.
fn write_values(out: &mut BufWriter<File>, values: &[f64]) -> io::Result<()> {
    let row: String = values.iter().map(|&v| format!("{} ", fortran_e18_10(v))).collect();
    writeln!(out, "{}", row.trim_end())?;
    out.flush()
}

/// An open `.ev` file.
pub struct EvFile {
    out: BufWriter<File>,
}

impl EvFile {
    /// Create (truncating) and write the header.
    pub fn create(path: &Path, n_species: usize) -> io::Result<Self> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{}", header(n_species))?;
        Ok(EvFile { out })
    }

    /// Append one row and flush it.
    pub fn write_row(&mut self, t: f64, dt: f64, tot: &Totals, npart: usize, mean_c_s: f64) -> io::Result<()> {
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let etot = tot.ekin + tot.etherm + tot.epot;
        let mach = if mean_c_s > 0.0 { tot.v_rms / mean_c_s } else { 0.0 };
        let mut values = vec![
            t,
            tot.ekin,
            tot.etherm,
            0.0,
            tot.epot,
            etot,
            0.0,
            norm(tot.momentum),
            norm(tot.angular_momentum),
            tot.rho_max,
            tot.rho_mean,
            dt,
            0.0,
            mach,
            tot.v_rms,
            tot.com[0],
            tot.com[1],
            tot.com[2],
            tot.momentum[0],
            tot.momentum[1],
            tot.momentum[2],
            tot.angular_momentum[0],
            tot.angular_momentum[1],
            tot.angular_momentum[2],
            npart as f64,
        ];
        for (m, p) in tot.dust_mass.iter().zip(&tot.dust_momentum) {
            values.extend([*m, p[0], p[1], p[2]]);
        }
        write_values(&mut self.out, &values)
    }
}

/// Columns of a per-sink `.ev` file (Phantom's `<name>Sink<NNNN>N01.ev` layout, first 12
/// columns, then the number of particles accreted), code units.
pub const SINK_COLUMNS: [&str; 13] =
    ["time", "x", "y", "z", "mass", "vx", "vy", "vz", "spinx", "spiny", "spinz", "macc", "nacc"];

/// An open per-sink `.ev` file.
pub struct SinkEvFile {
    out: BufWriter<File>,
}

impl SinkEvFile {
    /// Create (truncating) and write the header.
    pub fn create(path: &Path) -> io::Result<Self> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{}", header_of(SINK_COLUMNS))?;
        Ok(SinkEvFile { out })
    }

    /// Append the state of sink `s` at time `t` and flush.
    pub fn write_row(&mut self, t: f64, sinks: &crate::sinks::Sinks, s: usize) -> io::Result<()> {
        let (x, v, sp) = (sinks.x[s], sinks.v[s], sinks.spin[s]);
        let values = [
            t,
            x[0],
            x[1],
            x[2],
            sinks.m[s],
            v[0],
            v[1],
            v[2],
            sp[0],
            sp[1],
            sp[2],
            sinks.accreted_mass[s],
            sinks.accreted_count[s] as f64,
        ];
        write_values(&mut self.out, &values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_format() {
        assert_eq!(fortran_e18_10(1.0), "  1.0000000000E+00");
        assert_eq!(fortran_e18_10(-0.00123), " -1.2300000000E-03");
        assert_eq!(fortran_e18_10(0.0), "  0.0000000000E+00");
        assert_eq!(fortran_e18_10(1.5e120), "  1.5000000000+120");
        assert!(header(0).starts_with("# [01        time]   [02        ekin]"));
        assert!(header(2).ends_with("[33   pzdust002]  "));
    }
}
