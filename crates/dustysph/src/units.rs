//! Code units and physical constants.
//!
//! Code units have G = 1: the user picks the length and mass units (`[units] length`, `mass`,
//! default au and Msun) and the time unit follows as `utime = sqrt(udist^3 / (G umass))`
//! (PHYSICS.md §0). The default constants are Phantom's (`src/main/physcon.f90`), so that a
//! Phantom dump written by dustysph restarts in Phantom (ECOSYSTEM.md §0: Phantom insists on
//! |G_code - 1| < 1e-12 with its own G). With these, the time unit is yr/2π ≈ 5.0226e6 s.
//!
//! Values in configuration files may carry units, e.g. `"1000 yr"`, `"2.4 g/cm^3"`, `"10 au"`:
//! [`parse_quantity`] turns such a string into code units after checking its dimension.

use std::fmt;

/// A set of physical constants in cgs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constants {
    /// Gravitational constant [cm^3 g^-1 s^-2].
    pub g: f64,
    /// Astronomical unit \[cm\].
    pub au: f64,
    /// Solar mass \[g\].
    pub msun: f64,
    /// Year \[s\].
    pub year: f64,
    /// Parsec \[cm\].
    pub pc: f64,
    /// Jupiter mass \[g\].
    pub mjup: f64,
    /// Earth mass \[g\].
    pub mearth: f64,
    /// Solar radius \[cm\].
    pub rsun: f64,
}

impl Constants {
    /// Phantom's constants (`physcon.f90`), the default.
    pub const PHANTOM: Constants = Constants {
        g: 6.672041e-8,
        au: 1.496e13,
        msun: 1.9891e33,
        year: 3.1556926e7,
        pc: 3.086e18,
        mjup: 1.898e30,
        mearth: 5.979e27,
        rsun: 6.959500e10,
    };
    /// CODATA 2018 / IAU 2015 nominal values.
    pub const CODATA: Constants = Constants {
        g: 6.67430e-8,
        au: 1.495978707e13,
        msun: 1.98841e33,
        year: 3.15576e7,
        pc: 3.0856775814913673e18,
        mjup: 1.89813e30,
        mearth: 5.9722e27,
        rsun: 6.957e10,
    };
}

/// Powers of length, mass and time of a physical quantity.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dim {
    /// Power of length.
    pub l: i32,
    /// Power of mass.
    pub m: i32,
    /// Power of time.
    pub t: i32,
}

impl Dim {
    /// Dimensionless.
    pub const NONE: Dim = Dim { l: 0, m: 0, t: 0 };
    /// Length.
    pub const LENGTH: Dim = Dim { l: 1, m: 0, t: 0 };
    /// Mass.
    pub const MASS: Dim = Dim { l: 0, m: 1, t: 0 };
    /// Time.
    pub const TIME: Dim = Dim { l: 0, m: 0, t: 1 };
    /// Velocity.
    pub const VELOCITY: Dim = Dim { l: 1, m: 0, t: -1 };
    /// Density.
    pub const DENSITY: Dim = Dim { l: -3, m: 1, t: 0 };
    /// Pressure (energy per volume).
    pub const PRESSURE: Dim = Dim { l: -1, m: 1, t: -2 };
    /// Energy.
    pub const ENERGY: Dim = Dim { l: 2, m: 1, t: -2 };
    /// Specific energy (energy per mass).
    pub const SPECIFIC_ENERGY: Dim = Dim { l: 2, m: 0, t: -2 };
    /// Acceleration.
    pub const ACCELERATION: Dim = Dim { l: 1, m: 0, t: -2 };

    fn mul(self, o: Dim, sign: i32) -> Dim {
        Dim { l: self.l + sign * o.l, m: self.m + sign * o.m, t: self.t + sign * o.t }
    }
    fn pow(self, p: i32) -> Dim {
        Dim { l: self.l * p, m: self.m * p, t: self.t * p }
    }
}

impl fmt::Display for Dim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = match (self.l, self.m, self.t) {
            (0, 0, 0) => "dimensionless",
            (1, 0, 0) => "length",
            (0, 1, 0) => "mass",
            (0, 0, 1) => "time",
            (1, 0, -1) => "velocity",
            (-3, 1, 0) => "density",
            (-1, 1, -2) => "pressure",
            (2, 1, -2) => "energy",
            (2, 0, -2) => "specific energy",
            (1, 0, -2) => "acceleration",
            _ => return write!(f, "length^{} mass^{} time^{}", self.l, self.m, self.t),
        };
        f.write_str(name)
    }
}

/// The code-unit system: cgs values of the code units of length, mass and time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitSystem {
    /// Code length unit \[cm\].
    pub udist: f64,
    /// Code mass unit \[g\].
    pub umass: f64,
    /// Code time unit \[s\], derived so that G = 1.
    pub utime: f64,
    /// The constants used.
    pub constants: Constants,
}

impl UnitSystem {
    /// Units with G = 1 from a length and a mass unit in cgs.
    pub fn new(udist: f64, umass: f64, constants: Constants) -> Self {
        let utime = (udist.powi(3) / (constants.g * umass)).sqrt();
        UnitSystem { udist, umass, utime, constants }
    }

    /// The default: au, Msun, Phantom constants.
    pub fn default_au_msun() -> Self {
        let c = Constants::PHANTOM;
        Self::new(c.au, c.msun, c)
    }

    /// cgs value of one code unit of the given dimension.
    pub fn cgs_per_code(&self, d: Dim) -> f64 {
        self.udist.powi(d.l) * self.umass.powi(d.m) * self.utime.powi(d.t)
    }

    /// Gravitational constant in code units (1 by construction, up to round-off).
    pub fn g_code(&self) -> f64 {
        self.constants.g * self.umass * self.utime.powi(2) / self.udist.powi(3)
    }
}

impl Default for UnitSystem {
    fn default() -> Self {
        Self::default_au_msun()
    }
}

/// A named unit: its cgs factor and dimension.
fn named_unit(name: &str, c: &Constants) -> Option<(f64, Dim)> {
    use Dim as D;
    let u = match name {
        "cm" => (1.0, D::LENGTH),
        "m" => (1e2, D::LENGTH),
        "mm" => (1e-1, D::LENGTH),
        "um" | "µm" | "micron" => (1e-4, D::LENGTH),
        "km" => (1e5, D::LENGTH),
        "au" | "AU" => (c.au, D::LENGTH),
        "pc" => (c.pc, D::LENGTH),
        "Rsun" | "rsun" => (c.rsun, D::LENGTH),
        "g" => (1.0, D::MASS),
        "kg" => (1e3, D::MASS),
        "Msun" | "msun" | "Msol" => (c.msun, D::MASS),
        "Mjup" | "mjup" => (c.mjup, D::MASS),
        "Mearth" | "mearth" => (c.mearth, D::MASS),
        "s" => (1.0, D::TIME),
        "min" => (60.0, D::TIME),
        "h" | "hr" => (3600.0, D::TIME),
        "d" | "day" => (86400.0, D::TIME),
        "yr" => (c.year, D::TIME),
        "kyr" => (1e3 * c.year, D::TIME),
        "Myr" => (1e6 * c.year, D::TIME),
        "erg" => (1.0, D::ENERGY),
        "J" => (1e7, D::ENERGY),
        _ => return None,
    };
    Some(u)
}

/// Units accepted in quantity strings, for error messages.
pub const KNOWN_UNITS: &str =
    "cm m mm um km au pc Rsun g kg Msun Mjup Mearth s min h day yr kyr Myr erg J, combined with * / ^";

/// Parse a unit expression such as `g/cm^3` or `km/s` into (cgs factor, dimension).
pub fn parse_unit_expr(expr: &str, c: &Constants) -> Result<(f64, Dim), String> {
    let mut factor = 1.0;
    let mut dim = Dim::NONE;
    let mut sign = 1;
    let mut token = String::new();
    let flush = |tok: &str, sign: i32, factor: &mut f64, dim: &mut Dim| -> Result<(), String> {
        let tok = tok.trim();
        if tok.is_empty() {
            return Err(format!("empty unit in `{expr}`"));
        }
        let (name, power) = match tok.split_once('^') {
            Some((n, p)) => (n.trim(), p.trim().parse::<i32>().map_err(|_| format!("bad power `{p}` in `{expr}`"))?),
            None => (tok, 1),
        };
        let (f, d) = named_unit(name, c).ok_or_else(|| format!("unknown unit `{name}` (known: {KNOWN_UNITS})"))?;
        *factor *= f.powi(sign * power);
        *dim = dim.mul(d.pow(power), sign);
        Ok(())
    };
    for ch in expr.chars() {
        match ch {
            '*' | '/' => {
                flush(&token, sign, &mut factor, &mut dim)?;
                token.clear();
                sign = if ch == '/' { -1 } else { 1 };
            }
            _ => token.push(ch),
        }
    }
    flush(&token, sign, &mut factor, &mut dim)?;
    Ok((factor, dim))
}

/// `text` split into its leading number and the rest: at the first space (`"60 yr"`), or else
/// after the longest leading number (`"60yr"`, `"2.4g/cm^3"`, `"1e-5m"`).
fn split_number(text: &str) -> (&str, &str) {
    let split = text.find(|ch: char| ch.is_whitespace()).unwrap_or(text.len());
    if text[..split].parse::<f64>().is_ok() {
        return text.split_at(split);
    }
    let numeric = text.find(|ch: char| !(ch.is_ascii_digit() || "+-.eE".contains(ch))).unwrap_or(text.len());
    (1..=numeric).rev().find(|&end| text[..end].parse::<f64>().is_ok()).map_or((text, ""), |end| text.split_at(end))
}

/// Parse `"<number> <unit>"` (or a bare number, meaning code units) into code units, checking that
/// the unit has dimension `want`.
/// Times may also be given in orbits at a radius, `"10 orbits @ 100 au"`: the Keplerian period
/// `2π sqrt(R³/(G M))` about one code mass (the default 1 Msun star), N times.
pub fn parse_quantity(text: &str, want: Dim, units: &UnitSystem) -> Result<f64, String> {
    let text = text.trim();
    if want == Dim::TIME {
        if let Some((count, radius)) = text.split_once('@') {
            let count = count.trim();
            let n_text = count
                .strip_suffix("orbits")
                .or_else(|| count.strip_suffix("orbit"))
                .ok_or_else(|| format!("`{text}`: expected \"N orbits @ RADIUS\", e.g. \"10 orbits @ 100 au\""))?;
            let n: f64 =
                n_text.trim().parse().map_err(|_| format!("`{text}` does not start with a number of orbits"))?;
            let r = parse_quantity(radius, Dim::LENGTH, units)?;
            if r.is_nan() || r <= 0.0 {
                return Err(format!("`{text}`: the radius must be > 0"));
            }
            return Ok(n * 2.0 * std::f64::consts::PI * (r * r * r).sqrt());
        }
    }
    let (num, unit) = split_number(text);
    let value: f64 = num.parse().map_err(|_| format!("`{text}` does not start with a number"))?;
    let unit = unit.trim();
    if unit.is_empty() {
        return Ok(value);
    }
    let (factor, dim) = parse_unit_expr(unit, &units.constants)?;
    if dim != want {
        return Err(format!("`{text}` is a {dim}, expected a {want}"));
    }
    Ok(value * factor / units.cgs_per_code(want))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_unit_may_follow_its_number_without_a_space() {
        let u = UnitSystem::default();
        let spaced = parse_quantity("60 yr", Dim::TIME, &u).unwrap();
        assert_eq!(parse_quantity("60yr", Dim::TIME, &u), Ok(spaced));
        assert_eq!(parse_quantity("2.4g/cm^3", Dim::DENSITY, &u), parse_quantity("2.4 g/cm^3", Dim::DENSITY, &u));
        assert_eq!(parse_quantity("1e-5m", Dim::LENGTH, &u), parse_quantity("1e-5 m", Dim::LENGTH, &u));
        assert_eq!(parse_quantity("1.5e3", Dim::LENGTH, &u), Ok(1.5e3));
        let err = parse_quantity("yr60", Dim::TIME, &u).unwrap_err();
        assert!(err.contains("does not start with a number"), "{err}");
        let err = parse_quantity("60yrs", Dim::TIME, &u).unwrap_err();
        assert!(!err.contains("does not start with a number"), "the number is read, the unit is not: {err}");
    }

    #[test]
    fn g_is_one_in_code_units() {
        let u = UnitSystem::default();
        assert!((u.g_code() - 1.0).abs() < 1e-12);
        // yr/2pi with Phantom constants
        let yr_over_2pi = Constants::PHANTOM.year / (2.0 * std::f64::consts::PI);
        assert!((u.utime / yr_over_2pi - 1.0).abs() < 2e-3, "utime = {}", u.utime);
    }

    #[test]
    fn quantities_convert() {
        let u = UnitSystem::default();
        let one_year = parse_quantity("1 yr", Dim::TIME, &u).unwrap();
        assert!((one_year - 2.0 * std::f64::consts::PI).abs() < 0.02);
        let rho = parse_quantity("2.4 g/cm^3", Dim::DENSITY, &u).unwrap();
        let back = rho * u.umass / u.udist.powi(3);
        assert!((back / 2.4 - 1.0).abs() < 1e-12);
        assert_eq!(parse_quantity("0.25", Dim::TIME, &u).unwrap(), 0.25);
        // one orbit at 1 au is one year (G M = 1 in code units); ten at 100 au are 1e4 yr
        let orbit = parse_quantity("1 orbit @ 1 au", Dim::TIME, &u).unwrap();
        assert!((orbit - 2.0 * std::f64::consts::PI).abs() < 1e-12);
        let ten = parse_quantity("10 orbits @ 100 au", Dim::TIME, &u).unwrap();
        assert!((ten / one_year - 1e4).abs() < 30.0, "{}", ten / one_year);
        assert!(parse_quantity("10 turns @ 100 au", Dim::TIME, &u).is_err());
        assert!(parse_quantity("3 au", Dim::TIME, &u).unwrap_err().contains("length"));
        assert!(parse_quantity("3 parsnips", Dim::LENGTH, &u).is_err());
        let v = parse_quantity("1 km/s", Dim::VELOCITY, &u).unwrap();
        assert!((v * u.udist / u.utime - 1e5).abs() < 1e-6);
    }
}
