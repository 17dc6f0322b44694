//! The typed configuration: every key, its meaning, unit, default and valid range.
//!
//! One struct per section (`[units]`, `[run]`, `[setup]`, `[sph]`, `[viscosity]`, `[eos]`,
//! `[timestep]`), declared once with `config_section!`; the same declaration gives the parser
//! (with key paths and closest-key suggestions in errors), the validation, the annotated listing
//! of `dustysph params`, and the flattened `Section:key` strings stored in snapshots.
//!
//! Values are TOML. A dimensional value may be a bare number (code units) or a string with
//! units, e.g. `t_end = "1000 yr"` (see [`crate::units`]).

use crate::drag::{DragLaw, DragParams, DragSpeed, GasDensity, Grain, NonlinearSolver, S_EFF_CGS};
use crate::eos::{Eos, RadiusKind};
use crate::gravity::{GravityParams, Softening, SofteningTable};
use crate::hydro::{HydroParams, Viscosity};
use crate::kernel::KernelChoice;
use crate::units::{parse_quantity, parse_unit_expr, Constants, Dim, UnitSystem};
use std::fmt;

/// A configuration error: the key, the value given and what is allowed.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigError {
    /// Dotted key path, e.g. `run.t_end`, or a file name.
    pub key: String,
    /// The value given (TOML syntax) or empty.
    pub value: String,
    /// What is allowed, or what went wrong.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.value.is_empty() {
            write!(f, "{}: {}", self.key, self.message)
        } else {
            write!(f, "{} = {}: {}", self.key, self.value, self.message)
        }
    }
}

impl std::error::Error for ConfigError {}

/// The valid range of a numeric key.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// Lower bound and whether it is included.
    pub min: Option<(f64, bool)>,
    /// Upper bound and whether it is included.
    pub max: Option<(f64, bool)>,
}

impl Range {
    /// No restriction.
    pub const ANY: Range = Range { min: None, max: None };
    /// `> x`.
    pub const fn gt(x: f64) -> Range {
        Range { min: Some((x, false)), max: None }
    }
    /// `>= x`.
    pub const fn ge(x: f64) -> Range {
        Range { min: Some((x, true)), max: None }
    }
    /// `[a, b]`.
    pub const fn within(a: f64, b: f64) -> Range {
        Range { min: Some((a, true)), max: Some((b, true)) }
    }
    /// `(a, b]`.
    pub const fn above_upto(a: f64, b: f64) -> Range {
        Range { min: Some((a, false)), max: Some((b, true)) }
    }
    /// Whether `x` is inside.
    pub fn contains(&self, x: f64) -> bool {
        let lo = match self.min {
            Some((m, true)) => x >= m,
            Some((m, false)) => x > m,
            None => true,
        };
        let hi = match self.max {
            Some((m, true)) => x <= m,
            Some((m, false)) => x < m,
            None => true,
        };
        lo && hi && !x.is_nan()
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.min, self.max) {
            (None, None) => write!(f, "any"),
            (Some((a, inc)), None) => write!(f, "{} {a}", if inc { ">=" } else { ">" }),
            (None, Some((b, inc))) => write!(f, "{} {b}", if inc { "<=" } else { "<" }),
            (Some((a, ia)), Some((b, ib))) => {
                write!(f, "{}{a}, {b}{}", if ia { "[" } else { "(" }, if ib { "]" } else { ")" })
            }
        }
    }
}

/// A type that can be a configuration value.
pub trait ConfigValue: Sized + Clone + PartialEq {
    /// Parse from TOML; `dim` is the physical dimension of the key (for unit strings).
    fn from_toml(v: &toml::Value, dim: Dim, units: &UnitSystem) -> Result<Self, String>;
    /// TOML text of the value (None for an unset optional value).
    fn to_toml(&self) -> Option<String>;
    /// What kind of value is expected, for messages and `params`.
    fn kind() -> String;
    /// The value as a number, for range checks.
    fn as_number(&self) -> Option<f64> {
        None
    }
}

/// TOML text of a float that parses back to the same bits.
pub fn float_text(x: f64) -> String {
    if x.is_nan() {
        "nan".into()
    } else if x.is_infinite() {
        if x > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        }
    } else {
        let s = format!("{x:?}");
        if s.contains('.') || s.contains('e') {
            s
        } else {
            format!("{s}.0")
        }
    }
}

impl ConfigValue for f64 {
    fn from_toml(v: &toml::Value, dim: Dim, units: &UnitSystem) -> Result<Self, String> {
        match v {
            toml::Value::Float(x) => Ok(*x),
            toml::Value::Integer(i) => Ok(*i as f64),
            toml::Value::String(s) => parse_quantity(s, dim, units),
            other => Err(format!("expected a number, got {}", other.type_str())),
        }
    }
    fn to_toml(&self) -> Option<String> {
        Some(float_text(*self))
    }
    fn kind() -> String {
        "number".into()
    }
    fn as_number(&self) -> Option<f64> {
        Some(*self)
    }
}

impl ConfigValue for usize {
    fn from_toml(v: &toml::Value, _: Dim, _: &UnitSystem) -> Result<Self, String> {
        match v {
            toml::Value::Integer(i) if *i >= 0 => Ok(*i as usize),
            toml::Value::Integer(_) => Err("expected a non-negative integer".into()),
            other => Err(format!("expected an integer, got {}", other.type_str())),
        }
    }
    fn to_toml(&self) -> Option<String> {
        Some(self.to_string())
    }
    fn kind() -> String {
        "integer".into()
    }
    fn as_number(&self) -> Option<f64> {
        Some(*self as f64)
    }
}

impl ConfigValue for bool {
    fn from_toml(v: &toml::Value, _: Dim, _: &UnitSystem) -> Result<Self, String> {
        v.as_bool().ok_or_else(|| format!("expected true or false, got {}", v.type_str()))
    }
    fn to_toml(&self) -> Option<String> {
        Some(self.to_string())
    }
    fn kind() -> String {
        "boolean".into()
    }
}

impl ConfigValue for String {
    fn from_toml(v: &toml::Value, _: Dim, _: &UnitSystem) -> Result<Self, String> {
        v.as_str().map(str::to_owned).ok_or_else(|| format!("expected a string, got {}", v.type_str()))
    }
    fn to_toml(&self) -> Option<String> {
        Some(toml::Value::String(self.clone()).to_string())
    }
    fn kind() -> String {
        "string".into()
    }
}

impl<T: ConfigValue> ConfigValue for Option<T> {
    fn from_toml(v: &toml::Value, dim: Dim, units: &UnitSystem) -> Result<Self, String> {
        match v {
            toml::Value::String(s) if s == "none" || s.is_empty() => Ok(None),
            _ => T::from_toml(v, dim, units).map(Some),
        }
    }
    fn to_toml(&self) -> Option<String> {
        self.as_ref().and_then(T::to_toml)
    }
    fn kind() -> String {
        format!("{} (optional)", T::kind())
    }
    fn as_number(&self) -> Option<f64> {
        self.as_ref().and_then(T::as_number)
    }
}

/// Make an enum with serde names usable as a configuration value.
macro_rules! enum_config_value {
    ($ty:ty, [$($variant:expr),* $(,)?]) => {
        impl ConfigValue for $ty {
            fn from_toml(v: &toml::Value, _: Dim, _: &UnitSystem) -> Result<Self, String> {
                let allowed = Self::kind();
                let s = v.as_str().ok_or_else(|| format!("expected one of {allowed}"))?;
                toml::Value::String(s.to_owned())
                    .try_into::<$ty>()
                    .map_err(|_| format!("unknown choice; allowed: {allowed}"))
            }
            fn to_toml(&self) -> Option<String> {
                Some(format!("\"{}\"", enum_name(self)))
            }
            fn kind() -> String {
                let names: Vec<String> = [$($variant),*].iter().map(|v| format!("\"{}\"", enum_name(v))).collect();
                format!("one of {}", names.join(", "))
            }
        }
    };
}

fn enum_name<T: serde::Serialize>(v: &T) -> String {
    toml::Value::try_from(v).ok().and_then(|t| t.as_str().map(str::to_owned)).unwrap_or_default()
}

/// The equation of state named by `eos.type`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EosKind {
    /// `P = c_0² ρ`.
    Isothermal,
    /// `P = c_s(R)² ρ`, `c_s = c_0 (R/R_0)^-q`.
    LocallyIsothermal,
    /// `P = (γ-1) ρ u`, u evolved.
    Adiabatic,
}

/// Which physical constants define the code units.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConstantsKind {
    /// Phantom's (bit-compatible restarts with Phantom).
    Phantom,
    /// CODATA 2018 / IAU 2015.
    Codata,
}

/// Particle lattice of the lattice setups.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lattice {
    /// Simple cubic.
    Cubic,
    /// Hexagonal close packed (Phantom's `closepacked`).
    ClosePacked,
    /// Face-centred cubic.
    Fcc,
}

/// How the drag is integrated in time (`dust.integration`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DragIntegration {
    /// Explicit pair drag in the leapfrog, with the time step limited to 0.9 t_s.
    Explicit,
    /// Lorén-Aguilar & Bate (2014) exponential pair scheme, operator-split from the leapfrog:
    /// exact relaxation of each pair over the step, any dt/t_s.
    Analytic,
    /// Monaghan (1997) pairwise backward Euler, solved to convergence, operator-split from the
    /// leapfrog: unconditionally stable, momentum and energy exact.
    Implicit,
}

/// How the analytic drag relaxes the step (`dust.analytic_form`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AnalyticForm {
    /// `pair` with one dust species, `operator` with several.
    Auto,
    /// Each gas–dust pair relaxed as if alone (Lorén-Aguilar & Bate 2014): exact for one
    /// species in a uniform mixture.
    Pair,
    /// The coupled linear drag system relaxed exactly (Krylov exponential): exact for any number
    /// of species.
    Operator,
}

/// How a disc's star is represented (`setup.star`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StarKind {
    /// A live sink particle that accretes (momentum conserved).
    Sink,
    /// A fixed external point-mass potential (particles inside the accretion radius removed).
    Potential,
}

/// Initial dust velocities of a disc (`setup.dust_velocity`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DustVelocity {
    /// Keplerian (the original study's start).
    Keplerian,
    /// The Nakagawa, Sekiya & Hayashi (1986) steady drift of dust and gas.
    Nsh,
}

/// How a disc starts (`setup.relax`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiscStart {
    /// The equilibrium disc itself, relaxed toward force balance.
    Direct,
    /// The original study's start: a rotating prolate spheroid of gas that collapses and spins
    /// down to a disc, then the dust is added on it.
    Spheroid,
}

/// The built-in setups.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SetupName {
    /// 3D Sod shock tube.
    Sod,
    /// Sedov–Taylor blast wave.
    Sedov,
    /// Uniform periodic box.
    Uniform,
    /// Uniform gas and dust with a relative velocity (Laibe & Price 2011).
    Dustybox,
    /// Sound wave in a dusty gas (Laibe & Price 2011).
    Dustywave,
    /// Dusty Sod tube in the strong-coupling limit (Laibe & Price 2012a).
    Dustyshock,
    /// Steady isothermal dusty shock with finite drag (Lehmann & Wardle 2018).
    DustyshockSteady,
    /// Pressureless uniform sphere collapsing under its own gravity.
    ColdCollapse,
    /// Evrard (1988) adiabatic collapse of a cold 1/r sphere.
    Evrard,
    /// Test particles and a sink on circular and eccentric orbits (and an optional gas disc).
    Kepler,
    /// Plummer sphere in virial equilibrium, gravity only.
    Plummer,
    /// The dusty protoplanetary disc of the science case.
    Disc,
    /// Dust settling in a vertical disc column (Price & Laibe 2015).
    Dustsettle,
}

enum_config_value!(
    KernelChoice,
    [
        KernelChoice::Cubic,
        KernelChoice::Quartic,
        KernelChoice::Quintic,
        KernelChoice::WendlandC2,
        KernelChoice::WendlandC4,
        KernelChoice::WendlandC6
    ]
);
enum_config_value!(Viscosity, [Viscosity::SignalVelocity, Viscosity::MonaghanGingold]);
enum_config_value!(EosKind, [EosKind::Isothermal, EosKind::LocallyIsothermal, EosKind::Adiabatic]);
enum_config_value!(RadiusKind, [RadiusKind::Cylindrical, RadiusKind::Spherical]);
enum_config_value!(ConstantsKind, [ConstantsKind::Phantom, ConstantsKind::Codata]);
enum_config_value!(Lattice, [Lattice::Cubic, Lattice::ClosePacked, Lattice::Fcc]);
enum_config_value!(
    SetupName,
    [
        SetupName::Sod,
        SetupName::Sedov,
        SetupName::Uniform,
        SetupName::Dustybox,
        SetupName::Dustywave,
        SetupName::Dustyshock,
        SetupName::DustyshockSteady,
        SetupName::ColdCollapse,
        SetupName::Evrard,
        SetupName::Kepler,
        SetupName::Plummer,
        SetupName::Disc,
        SetupName::Dustsettle
    ]
);
enum_config_value!(
    DragLaw,
    [DragLaw::Off, DragLaw::ConstantK, DragLaw::ConstantTs, DragLaw::Epstein, DragLaw::Stokes, DragLaw::EpsteinStokes]
);
enum_config_value!(DragSpeed, [DragSpeed::Projected, DragSpeed::Full]);
enum_config_value!(GasDensity, [GasDensity::Pair, GasDensity::DustSite]);
enum_config_value!(NonlinearSolver, [NonlinearSolver::Newton, NonlinearSolver::Picard]);
enum_config_value!(StarKind, [StarKind::Sink, StarKind::Potential]);
enum_config_value!(DustVelocity, [DustVelocity::Keplerian, DustVelocity::Nsh]);
enum_config_value!(DiscStart, [DiscStart::Direct, DiscStart::Spheroid]);
enum_config_value!(AnalyticForm, [AnalyticForm::Auto, AnalyticForm::Pair, AnalyticForm::Operator]);
enum_config_value!(DragIntegration, [DragIntegration::Explicit, DragIntegration::Implicit, DragIntegration::Analytic]);

/// Gravitational softening of gas and dust pairs (`gravity.softening`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SofteningChoice {
    /// Kernel softening with each particle's own h, with the ζ/Ω terms that conserve energy.
    Adaptive,
    /// Kernel softening with the fixed length `gravity.softening_length` (the kernel's h).
    Fixed,
    /// Plummer softening with ε = `gravity.softening_length`.
    Plummer,
    /// Kernel softening with this fixed length (a length given directly as the value).
    Length(f64),
}

impl SofteningChoice {
    /// The fixed softening length, if any (`softening_length` unless a length was given).
    pub fn fixed_length(&self, softening_length: f64) -> Option<f64> {
        match self {
            SofteningChoice::Adaptive => None,
            SofteningChoice::Fixed | SofteningChoice::Plummer => Some(softening_length),
            SofteningChoice::Length(l) => Some(*l),
        }
    }
}

impl ConfigValue for SofteningChoice {
    fn from_toml(v: &toml::Value, _: Dim, units: &UnitSystem) -> Result<Self, String> {
        match v.as_str() {
            Some("adaptive") => Ok(SofteningChoice::Adaptive),
            Some("fixed") => Ok(SofteningChoice::Fixed),
            Some("plummer") => Ok(SofteningChoice::Plummer),
            _ => {
                let l = f64::from_toml(v, Dim::LENGTH, units).map_err(|e| format!("{e}; allowed: {}", Self::kind()))?;
                if l > 0.0 && l.is_finite() {
                    Ok(SofteningChoice::Length(l))
                } else {
                    Err("a softening length must be > 0".into())
                }
            }
        }
    }
    fn to_toml(&self) -> Option<String> {
        Some(match self {
            SofteningChoice::Adaptive => "\"adaptive\"".into(),
            SofteningChoice::Fixed => "\"fixed\"".into(),
            SofteningChoice::Plummer => "\"plummer\"".into(),
            SofteningChoice::Length(l) => float_text(*l),
        })
    }
    fn kind() -> String {
        "\"adaptive\", \"fixed\", \"plummer\", or a length (fixed kernel softening, e.g. \"1 au\")".into()
    }
}

/// One sink particle (`[[sinks]]`), e.g. the central star.
#[derive(Clone, Debug, PartialEq)]
pub struct SinkConfig {
    /// Mass [code mass].
    pub mass: f64,
    /// Position [code length].
    pub position: [f64; 3],
    /// Velocity [code velocity].
    pub velocity: [f64; 3],
    /// Accretion radius h_acc [code length] (0: accretes nothing).
    pub accretion_radius: f64,
    /// Radius within which its gravity is kernel-softened [code length] (0: unsoftened).
    pub softening: f64,
    /// Spin angular momentum [code mass length²/time].
    pub spin: [f64; 3],
}

impl SinkConfig {
    const KEYS: [&'static str; 6] = ["mass", "position", "velocity", "accretion_radius", "softening", "spin"];

    fn vector(v: &toml::Value, dim: Dim, units: &UnitSystem, key: &str) -> Result<[f64; 3], String> {
        let arr = v.as_array().filter(|a| a.len() == 3).ok_or(format!("{key}: expected an array of 3 numbers"))?;
        let mut out = [0.0; 3];
        for (o, x) in out.iter_mut().zip(arr) {
            *o = f64::from_toml(x, dim, units).map_err(|e| format!("{key}: {e}"))?;
            if !o.is_finite() {
                return Err(format!("{key}: components must be finite"));
            }
        }
        Ok(out)
    }

    /// Parse one `[[sinks]]` table.
    pub fn from_table(t: &toml::Table, units: &UnitSystem) -> Result<Self, (String, String, String)> {
        let mut s = SinkConfig {
            mass: f64::NAN,
            position: [0.0; 3],
            velocity: [0.0; 3],
            accretion_radius: 0.0,
            softening: 0.0,
            spin: [0.0; 3],
        };
        for (k, val) in t {
            let err = |m: String| (k.clone(), val.to_string(), m);
            let scalar = |dim: Dim| -> Result<f64, (String, String, String)> {
                let x = f64::from_toml(val, dim, units).map_err(err)?;
                if x >= 0.0 && x.is_finite() {
                    Ok(x)
                } else {
                    Err(err("out of range; allowed: >= 0".into()))
                }
            };
            match k.as_str() {
                "mass" => s.mass = scalar(Dim::MASS)?,
                "accretion_radius" => s.accretion_radius = scalar(Dim::LENGTH)?,
                "softening" => s.softening = scalar(Dim::LENGTH)?,
                "position" => s.position = Self::vector(val, Dim::LENGTH, units, k).map_err(err)?,
                "velocity" => s.velocity = Self::vector(val, Dim::VELOCITY, units, k).map_err(err)?,
                "spin" => s.spin = Self::vector(val, Dim { l: 2, m: 1, t: -1 }, units, k).map_err(err)?,
                other => {
                    let hint =
                        closest(other, Self::KEYS).map(|c| format!(" (did you mean `{c}`?)")).unwrap_or_default();
                    return Err((
                        k.clone(),
                        String::new(),
                        format!("unknown key{hint}; keys are {}", Self::KEYS.join(", ")),
                    ));
                }
            }
        }
        if s.mass.is_nan() {
            return Err(("mass".into(), String::new(), "every sink needs a mass (>= 0)".into()));
        }
        Ok(s)
    }

    /// The table as TOML text (one line).
    pub fn to_toml(&self) -> String {
        let v = |x: [f64; 3]| format!("[{}, {}, {}]", float_text(x[0]), float_text(x[1]), float_text(x[2]));
        format!(
            "mass = {}\nposition = {}\nvelocity = {}\naccretion_radius = {}\nsoftening = {}\nspin = {}\n",
            float_text(self.mass),
            v(self.position),
            v(self.velocity),
            float_text(self.accretion_radius),
            float_text(self.softening),
            v(self.spin)
        )
    }
}

/// One dust species (`[[dust.species]]`).
#[derive(Clone, Debug, PartialEq)]
pub struct SpeciesConfig {
    /// Grain radius s [code length; e.g. "1 mm"].
    pub grain_size: f64,
    /// Intrinsic grain density [code density]; unset: `dust.grain_density`.
    pub grain_density: Option<f64>,
}

impl ConfigValue for Vec<SpeciesConfig> {
    fn from_toml(v: &toml::Value, _: Dim, units: &UnitSystem) -> Result<Self, String> {
        let arr = v.as_array().ok_or("expected an array of tables such as [{ grain_size = \"1 mm\" }]")?;
        arr.iter()
            .enumerate()
            .map(|(i, t)| {
                let t = t.as_table().ok_or(format!("species {i}: expected a table"))?;
                let mut sp = SpeciesConfig { grain_size: f64::NAN, grain_density: None };
                for (k, val) in t {
                    match k.as_str() {
                        "grain_size" => sp.grain_size = f64::from_toml(val, Dim::LENGTH, units)?,
                        "grain_density" => sp.grain_density = Some(f64::from_toml(val, Dim::DENSITY, units)?),
                        other => return Err(format!("species {i}: unknown key `{other}` (grain_size, grain_density)")),
                    }
                }
                if !(sp.grain_size > 0.0 && sp.grain_size.is_finite()) {
                    return Err(format!("species {i}: grain_size must be given and > 0"));
                }
                if sp.grain_density.is_some_and(|d| d <= 0.0 || d.is_nan()) {
                    return Err(format!("species {i}: grain_density must be > 0"));
                }
                Ok(sp)
            })
            .collect()
    }
    fn to_toml(&self) -> Option<String> {
        let items: Vec<String> = self
            .iter()
            .map(|sp| match sp.grain_density {
                Some(d) => {
                    format!("{{ grain_size = {}, grain_density = {} }}", float_text(sp.grain_size), float_text(d))
                }
                None => format!("{{ grain_size = {} }}", float_text(sp.grain_size)),
            })
            .collect();
        Some(format!("[{}]", items.join(", ")))
    }
    fn kind() -> String {
        "array of { grain_size, grain_density (optional) } tables".into()
    }
}

/// Description of one key.
#[derive(Clone, Debug)]
pub struct FieldInfo {
    /// Key name inside its section.
    pub name: &'static str,
    /// Meaning.
    pub doc: &'static str,
    /// Unit, in words.
    pub unit: &'static str,
    /// Physical dimension (for unit strings).
    pub dim: Dim,
    /// Valid range of numbers.
    pub range: Range,
    /// Kind of value.
    pub kind: String,
}

/// A configuration section: a struct whose fields are keys.
pub trait Section: Default + Clone + PartialEq {
    /// The section's TOML table name.
    const KEY: &'static str;
    /// One line on what the section is for.
    const DOC: &'static str;
    /// Its keys.
    fn fields() -> Vec<FieldInfo>;
    /// Set key `name` from a TOML value (unit strings resolved with `units`), checking its range.
    fn set(&mut self, name: &str, v: &toml::Value, units: &UnitSystem) -> Result<(), String>;
    /// TOML text of key `name`'s value.
    fn get(&self, name: &str) -> Option<String>;
}

/// Declare a configuration section: struct, `Default`, and [`Section`] impl, from one list of
/// `key: Type = default, unit, dimension, range;` entries, each with its doc comment.
macro_rules! config_section {
    (
        $(#[doc = $sdoc:literal])*
        $name:ident $key:literal {
            $( $(#[doc = $doc:literal])+ $field:ident : $ty:ty = $default:expr, $unit:literal, $dim:expr, $range:expr; )*
        }
    ) => {
        $(#[doc = $sdoc])*
        #[derive(Clone, Debug, PartialEq)]
        #[allow(non_snake_case)]
        pub struct $name {
            $( $(#[doc = $doc])+ pub $field: $ty, )*
        }
        impl Default for $name {
            fn default() -> Self {
                Self { $( $field: $default, )* }
            }
        }
        impl Section for $name {
            const KEY: &'static str = $key;
            const DOC: &'static str = concat!($($sdoc),*);
            fn fields() -> Vec<FieldInfo> {
                vec![$( FieldInfo {
                    name: stringify!($field),
                    doc: concat!($($doc),+),
                    unit: $unit,
                    dim: $dim,
                    range: $range,
                    kind: <$ty as ConfigValue>::kind(),
                }, )*]
            }
            fn set(&mut self, name: &str, v: &toml::Value, units: &UnitSystem) -> Result<(), String> {
                match name {
                    $( stringify!($field) => {
                        let val = <$ty as ConfigValue>::from_toml(v, $dim, units)?;
                        let range: Range = $range;
                        if let Some(x) = val.as_number() {
                            if !range.contains(x) {
                                return Err(format!("out of range; allowed: {range}"));
                            }
                        }
                        self.$field = val;
                        Ok(())
                    } )*
                    _ => Err("unknown key".into()),
                }
            }
            fn get(&self, name: &str) -> Option<String> {
                match name {
                    $( stringify!($field) => self.$field.to_toml(), )*
                    _ => None,
                }
            }
        }
    };
}

config_section! {
    /// Code units: G = 1, time unit derived from the length and mass units.
    UnitsConfig "units" {
        /// Code length unit: a unit name or a quantity, e.g. "au", "10 au", "1.496e13 cm".
        length: String = "au".into(), "", Dim::NONE, Range::ANY;
        /// Code mass unit, e.g. "Msun", "0.5 Msun", "1 g".
        mass: String = "Msun".into(), "", Dim::NONE, Range::ANY;
        /// Physical constants that define the units (phantom keeps Phantom restarts exact).
        constants: ConstantsKind = ConstantsKind::Phantom, "", Dim::NONE, Range::ANY;
    }
}

config_section! {
    /// Run control and output times.
    RunConfig "run" {
        /// Run name: prefix of every output file (NAME_00000.h5, NAME01.ev).
        name: String = "sod".into(), "", Dim::NONE, Range::ANY;
        /// End time of the run.
        t_end: f64 = 0.2, "code time (or a string with units, e.g. \"1000 yr\")", Dim::TIME, Range::gt(0.0);
        /// Interval between snapshots (snapshots land exactly on multiples of it and on t_end).
        dt_output: f64 = 0.05, "code time", Dim::TIME, Range::gt(0.0);
        /// Stop after this many steps (0: no limit); a checkpoint is written at the stop.
        max_steps: usize = 0, "", Dim::NONE, Range::ANY;
        /// Wall-clock budget of this process, e.g. "23.5 h" or "90 min": before a step would
        /// overrun it (judged by the longest step so far, leaving out steps that held a
        /// SIGSTOP/SIGCONT pause), write a checkpoint and exit cleanly.
        wallclock_limit: WallClock = WallClock(None), "wall-clock time", Dim::NONE, Range::ANY;
        /// How MPI ranks hold the particles: "replicated" (every rank holds all, each computes
        /// its share of every loop), "divided" (each rank holds its segment of the
        /// space-filling curve and a halo; docs/mpi.md) or "auto" (divided on more than one
        /// rank). The same bits either way, but for self-gravity (to the tree's accuracy).
        mpi_memory: MpiMemory = MpiMemory::Auto, "", Dim::NONE, Range::ANY;
        /// With `run.mpi_memory = "divided"`: the halo's reach over the kernel support of the
        /// smoothing lengths at the tree build (h may grow by up to this over 1.1 before the
        /// next build).
        mpi_halo_margin: f64 = 1.5, "", Dim::NONE, Range::within(1.1, 10.0);
    }
}

/// How MPI ranks hold the particles (`run.mpi_memory`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MpiMemory {
    /// Every rank holds every particle and computes its share of each loop (stage 1).
    Replicated,
    /// Each rank holds its own segment of the curve and a halo (stage 2).
    Divided,
    /// Divided on more than one rank; one process holds everything.
    Auto,
}

impl MpiMemory {
    /// Whether a run on `ranks` ranks divides the particles between them.
    pub fn divides(self, ranks: usize) -> bool {
        match self {
            MpiMemory::Replicated => false,
            MpiMemory::Divided => true,
            MpiMemory::Auto => ranks > 1,
        }
    }
}

enum_config_value!(MpiMemory, [MpiMemory::Replicated, MpiMemory::Divided, MpiMemory::Auto]);

config_section! {
    /// Initial conditions of the built-in setups (keys marked with a setup apply to it only).
    SetupConfig "setup" {
        /// Which built-in setup builds the initial conditions.
        name: SetupName = SetupName::Sod, "", Dim::NONE, Range::ANY;
        /// Particles across x in the densest region of a lattice setup (fcc: rounded down to even);
        /// (dustyshock_steady) upstream gas particles per code length.
        nx: usize = 64, "", Dim::NONE, Range::within(4.0, 4096.0);
        /// Particle lattice.
        lattice: Lattice = Lattice::Cubic, "", Dim::NONE, Range::ANY;
        /// (sod) density left of x = 0.
        rho_left: f64 = 1.0, "code density", Dim::DENSITY, Range::gt(0.0);
        /// (sod) pressure left of x = 0.
        p_left: f64 = 1.0, "code pressure", Dim::PRESSURE, Range::gt(0.0);
        /// (sod) density right of x = 0.
        rho_right: f64 = 0.125, "code density", Dim::DENSITY, Range::gt(0.0);
        /// (sod) pressure right of x = 0.
        p_right: f64 = 0.1, "code pressure", Dim::PRESSURE, Range::gt(0.0);
        /// (sod, dustywave, dustyshock_steady) cross-section width in y and z, in units of the
        /// (right-hand, upstream) particle spacing.
        cross_section: usize = 6, "right-hand particle spacings", Dim::NONE, Range::within(4.0, 1024.0);
        /// (sedov, uniform) background density.
        rho0: f64 = 1.0, "code density", Dim::DENSITY, Range::gt(0.0);
        /// (sedov) blast energy, deposited as u uniform in mass within 2 h_fact dx of the centre.
        blast_energy: f64 = 0.1, "code energy", Dim::ENERGY, Range::gt(0.0);
        /// (sedov) specific internal energy of the background gas.
        u_ambient: f64 = 0.0, "code specific energy", Dim::SPECIFIC_ENERGY, Range::ge(0.0);
        /// (uniform) side of the periodic cube.
        box_size: f64 = 1.0, "code length", Dim::LENGTH, Range::gt(0.0);
        /// (uniform) rms of random initial velocities per component.
        v_rms: f64 = 0.0, "code velocity", Dim::VELOCITY, Range::ge(0.0);
        /// (uniform) seed of the random velocities.
        seed: usize = 1, "", Dim::NONE, Range::ANY;
        /// (dust setups) dust-to-gas mass ratio, shared equally between the species.
        dust_to_gas: f64 = 0.01, "", Dim::NONE, Range::ge(0.0);
        /// (dustywave) relative amplitude A of the wave.
        amplitude: f64 = 1e-4, "", Dim::NONE, Range::within(0.0, 0.5);
        /// (dustybox) initial dust velocity along x (the gas starts at rest).
        dv0: f64 = 1.0, "code velocity", Dim::VELOCITY, Range::ANY;
        /// (dustyshock_steady) upstream speed of gas and dust in the shock frame (> eos.cs0).
        v0: f64 = 2.0, "code velocity", Dim::VELOCITY, Range::gt(0.0);
        /// (dustyshock_steady) length L of the live region behind the shock (live from -0.2 L).
        x_downstream: f64 = 5.0, "code length", Dim::LENGTH, Range::gt(0.0);
        /// (disc, kepler) number of gas particles in the disc (kepler: 0 = test particles only);
        /// (plummer) number of particles.
        n_gas: usize = 0, "", Dim::NONE, Range::ANY;
        /// (disc) number of dust particles of each species.
        n_dust: usize = 0, "", Dim::NONE, Range::ANY;
        /// (disc, kepler) inner radius of the gas disc.
        R_in: f64 = 1.0, "code length", Dim::LENGTH, Range::gt(0.0);
        /// (disc, kepler) outer radius of the gas disc.
        R_out: f64 = 5.0, "code length", Dim::LENGTH, Range::gt(0.0);
        /// (disc, kepler) mass of the gas disc.
        disc_mass: f64 = 1e-3, "code mass", Dim::MASS, Range::gt(0.0);
        /// (disc) power-law index p of the surface density, Σ ∝ R^-p.
        p_index: f64 = 1.0, "", Dim::NONE, Range::within(0.0, 3.0);
        /// (disc) mass of the star.
        M_star: f64 = 1.0, "code mass", Dim::MASS, Range::gt(0.0);
        /// (disc) the star as a live sink or a fixed external potential.
        star: StarKind = StarKind::Sink, "", Dim::NONE, Range::ANY;
        /// (disc) accretion radius of the star; unset: setup.R_in (as Phantom does).
        accretion_radius: Option<f64> = None, "code length", Dim::LENGTH, Range::ge(0.0);
        /// (disc) iterations of the relaxation of the gas toward force balance before the run
        /// (particles shifted in height and azimuth along their residual force, so that the
        /// radial mass profile is kept exactly; 0: none).
        relax_iterations: usize = 0, "", Dim::NONE, Range::within(0.0, 10000.0);
        /// (disc) initial dust velocities: keplerian (the original study) or nsh (Nakagawa,
        /// Sekiya & Hayashi 1986 drift equilibrium of dust and gas).
        dust_velocity: DustVelocity = DustVelocity::Keplerian, "", Dim::NONE, Range::ANY;
        /// (disc) initial dust scale height as a fraction of the gas's (1: the dust overlaid on
        /// the gas, as the original; below 1: an already settled Gaussian layer).
        dust_height_ratio: f64 = 1.0, "", Dim::NONE, Range::within(1e-3, 1.0);
        /// (disc) the start: direct (the equilibrium disc, relaxed) or spheroid (the original's:
        /// a rotating prolate spheroid of gas around the star, each particle with the angular
        /// momentum of a circular orbit at its cylindrical radius, collapses and spins down for
        /// setup.spheroid_time, then the dust is added on the gas).
        relax: DiscStart = DiscStart::Direct, "", Dim::NONE, Range::ANY;
        /// (disc, spheroid start) vertical over radial semi-axis of the spheroid (> 1: prolate).
        spheroid_axis_ratio: f64 = 1.5, "", Dim::NONE, Range::within(0.05, 10.0);
        /// (disc, spheroid start) how long the gas spins down before the dust is added; unset:
        /// two orbits at setup.R_out.
        spheroid_time: Option<f64> = None, "code time", Dim::TIME, Range::gt(0.0);
        /// (disc, spheroid start) viscosity α and β during the spin-down only (the collapse's
        /// shocks need shock-capturing values; the run then has viscosity.alpha and .beta).
        spheroid_alpha: f64 = 1.0, "", Dim::NONE, Range::within(0.0, 10.0);
        /// (disc, spheroid start) see setup.spheroid_alpha.
        spheroid_beta: f64 = 2.0, "", Dim::NONE, Range::within(0.0, 10.0);
    }
}

config_section! {
    /// SPH discretisation.
    SphConfig "sph" {
        /// Smoothing kernel (Phantom h convention: cubic support 2h).
        kernel: KernelChoice = KernelChoice::Cubic, "", Dim::NONE, Range::ANY;
        /// h = hfact (m/rho)^(1/3); follows the kernel's default unless given.
        hfact: f64 = 1.2, "", Dim::NONE, Range::within(0.8, 3.0);
        /// Relative tolerance of the h-rho iterations.
        tolh: f64 = 1e-4, "", Dim::NONE, Range::within(1e-12, 1e-1);
        /// Most particles in a tree leaf.
        bucket_size: usize = 16, "", Dim::NONE, Range::within(1.0, 1024.0);
        /// Most particles in a query group (a group's neighbour candidates are found once for all of them).
        group_size: usize = 64, "", Dim::NONE, Range::within(1.0, 4096.0);
    }
}

config_section! {
    /// Artificial viscosity and conductivity.
    ViscosityConfig "viscosity" {
        /// Form: signal_velocity (Monaghan 1997) or monaghan_gingold (Pi_ab, original disc code).
        form: Viscosity = Viscosity::SignalVelocity, "", Dim::NONE, Range::ANY;
        /// Linear coefficient alpha.
        alpha: f64 = 1.0, "", Dim::NONE, Range::within(0.0, 10.0);
        /// Quadratic coefficient beta.
        beta: f64 = 2.0, "", Dim::NONE, Range::within(0.0, 20.0);
        /// Artificial conductivity coefficient alpha_u (adiabatic gas only; 0 = off).
        alpha_u: f64 = 1.0, "", Dim::NONE, Range::within(0.0, 10.0);
        /// Apply the linear viscosity to receding pairs too (Lodato & Price 2010 disc viscosity:
        /// a shear viscosity with alpha_SS ≈ alpha h/(10 H) for the cubic kernel).
        all_pairs: bool = false, "", Dim::NONE, Range::ANY;
    }
}

config_section! {
    /// Equation of state of the gas.
    EosConfig "eos" {
        /// isothermal, locally_isothermal or adiabatic.
        r#type: EosKind = EosKind::Adiabatic, "", Dim::NONE, Range::ANY;
        /// Adiabatic index gamma (adiabatic gas).
        gamma: f64 = 5.0 / 3.0, "", Dim::NONE, Range::above_upto(1.0, 10.0);
        /// Sound speed (isothermal) or sound speed at r0 (locally isothermal).
        cs0: f64 = 1.0, "code velocity", Dim::VELOCITY, Range::gt(0.0);
        /// Reference radius r0 of the locally isothermal profile.
        r0: f64 = 1.0, "code length", Dim::LENGTH, Range::gt(0.0);
        /// Power-law index q of c_s = cs0 (R/r0)^-q.
        q: f64 = 0.375, "", Dim::NONE, Range::within(-2.0, 2.0);
        /// Radius of the locally isothermal profile: cylindrical or spherical.
        radius: RadiusKind = RadiusKind::Cylindrical, "", Dim::NONE, Range::ANY;
    }
}

config_section! {
    /// Dust as particles, coupled to the gas by drag (two-fluid; Laibe & Price 2012a,b).
    DustConfig "dust" {
        /// Drag law: off, constant_k, constant_ts, epstein, stokes, epstein_stokes.
        drag: DragLaw = DragLaw::EpsteinStokes, "", Dim::NONE, Range::ANY;
        /// Time integration of the drag: explicit (dt <= 0.9 t_s), implicit or analytic (any dt).
        integration: DragIntegration = DragIntegration::Explicit, "", Dim::NONE, Range::ANY;
        /// Analytic drag: pair (Lorén-Aguilar & Bate, exact for one species), operator (the coupled
        /// system's exact exponential, any number of species) or auto (pair for one species).
        analytic_form: AnalyticForm = AnalyticForm::Auto, "", Dim::NONE, Range::ANY;
        /// Drag coefficient K (constant_k).
        K: f64 = 1.0, "code mass/length^3/time", Dim { l: -3, m: 1, t: -1 }, Range::gt(0.0);
        /// Stopping time t_s = rho_g rho_d / (K (rho_g + rho_d)) (constant_ts).
        t_s: f64 = 0.1, "code time", Dim::TIME, Range::gt(0.0);
        /// Intrinsic grain density of species that give none; unset: 3 g/cm^3 (Phantom's default).
        grain_density: Option<f64> = None, "code density", Dim::DENSITY, Range::gt(0.0);
        /// Epstein v_th / c_iso: sqrt(8/pi) = 1.5957691216057308 (physical) or 1 (the original code's form).
        epstein_prefactor: f64 = (8.0 / std::f64::consts::PI).sqrt(), "", Dim::NONE, Range::above_upto(0.0, 10.0);
        /// Relative speed in non-linear stopping times: projected |v_ab.r_ab| (Phantom) or full |v_a - v_b|.
        drag_speed: DragSpeed = DragSpeed::Projected, "", Dim::NONE, Range::ANY;
        /// Gas density in a pair's stopping time: pair (the gas particle's; Laibe & Price 2012a,
        /// Phantom) or dust_site (interpolated at the dust particle: no bias of the drag toward
        /// the denser side of the kernel where the gas has a density gradient and shears).
        gas_density: GasDensity = GasDensity::Pair, "", Dim::NONE, Range::ANY;
        /// Implicit drag with a non-linear law: newton (quadratic convergence; Picard where the
        /// Jacobian is not symmetric: drag_speed = full or reconstruct) or picard.
        nonlinear_solver: NonlinearSolver = NonlinearSolver::Newton, "", Dim::NONE, Range::ANY;
        /// Mid-point velocity reconstruction in the drag force (Price & Laibe 2020), which reduces
        /// the over-damping where h > c_s t_s.
        reconstruct: bool = false, "", Dim::NONE, Range::ANY;
        /// Dust species, e.g. [{ grain_size = "1 mm" }, { grain_size = "1 cm", grain_density = "2.4 g/cm^3" }].
        species: Vec<SpeciesConfig> = Vec::new(), "", Dim::NONE, Range::ANY;
    }
}

config_section! {
    /// Time stepping (global KDK leapfrog).
    TimestepConfig "timestep" {
        /// Courant number.
        C_cour: f64 = 0.3, "", Dim::NONE, Range::above_upto(0.0, 1.0);
        /// Force-criterion number.
        C_force: f64 = 0.25, "", Dim::NONE, Range::above_upto(0.0, 1.0);
        /// Tolerance on the relative velocity change of the corrector; above it the forces are
        /// re-evaluated with the corrected velocities (Phantom tolv).
        tolv: f64 = 1e-2, "", Dim::NONE, Range::above_upto(0.0, 1.0);
        /// Most force re-evaluations per step for tolv.
        max_iterations: usize = 10, "", Dim::NONE, Range::within(0.0, 100.0);
        /// Fixed time step instead of the criteria (tests); unset = adaptive.
        dt_fixed: Option<f64> = None, "code time", Dim::TIME, Range::gt(0.0);
        /// Longest step any particle may take; unset: up to the next output time.
        dt_max: Option<f64> = None, "code time", Dim::TIME, Range::gt(0.0);
        /// Individual block time steps: power-of-two bins below the block step, only active
        /// particles recomputed (false: one global step).
        individual: bool = false, "", Dim::NONE, Range::ANY;
        /// Most bins below the block step (the shortest step is dt_block / 2^max_bins).
        max_bins: usize = 20, "", Dim::NONE, Range::within(0.0, 40.0);
        /// Substep number of the operator-split sink/external gravity: dt_ext = C_ext / max_s
        /// sqrt(G M_s / r_s^3), i.e. 2 pi / C_ext substeps per local orbit.
        C_ext: f64 = 0.02, "", Dim::NONE, Range::above_upto(0.0, 1.0);
    }
}

config_section! {
    /// Self-gravity of gas and dust (octree), an external point-mass potential, sink gravity.
    GravityConfig "gravity" {
        /// Self-gravity of gas and dust by the octree with quadrupoles (open boundaries only).
        self_gravity: bool = false, "", Dim::NONE, Range::ANY;
        /// Barnes-Hut opening angle: a node is used whole when side < theta x distance.
        opening_angle: f64 = 0.5, "", Dim::NONE, Range::above_upto(0.0, 1.5);
        /// Pair softening: "adaptive" (kernel softening with each particle's h, with the
        /// energy-conserving correction terms), "fixed" (kernel softening with softening_length as
        /// the kernel's h), "plummer" (epsilon = softening_length), or a length (fixed).
        softening: SofteningChoice = SofteningChoice::Adaptive, "", Dim::NONE, Range::ANY;
        /// Length of fixed and Plummer softening.
        softening_length: f64 = 1.0, "code length", Dim::LENGTH, Range::gt(0.0);
        /// Mass of a fixed external point-mass potential at the origin (0: none); an alternative
        /// to a live sink, integrated by the same operator-split substeps.
        external_mass: f64 = 0.0, "code mass", Dim::MASS, Range::ge(0.0);
        /// Particles closer than this to the external point mass are removed (0: none).
        external_accretion_radius: f64 = 0.0, "code length", Dim::LENGTH, Range::ge(0.0);
        /// With a value > 0, the external mass pulls only along y, as on a column of gas at this
        /// distance from the star: a_y = -G M y / (R0² + y²)^{3/2} (the dust-settling test).
        external_column_radius: f64 = 0.0, "code length", Dim::LENGTH, Range::ge(0.0);
    }
}

config_section! {
    /// What is written: snapshot formats and checkpoints for restarts.
    OutputConfig "output" {
        /// Snapshot formats: "hdf5" (NAME_NNNNN.h5, SWIFT-flavoured) and "phantom" (NAME_NNNNN,
        /// Phantom's native full dump, read by sarracen, splash, plonk and Phantom itself).
        formats: Vec<OutputFormat> = vec![OutputFormat::Hdf5, OutputFormat::Phantom], "", Dim::NONE, Range::ANY;
        /// Checkpoint interval: wall-clock time ("30 min", "2 h") or steps ("500 steps"); "none"
        /// writes checkpoints only on a signal, a stop or the wall-clock limit.
        checkpoint_every: Interval = Interval::Wall(1800.0), "wall-clock time or steps", Dim::NONE, Range::ANY;
        /// Checkpoints kept (the oldest is deleted once a newer one is complete).
        checkpoints_kept: usize = 2, "", Dim::NONE, Range::within(1.0, 1000.0);
        /// Most particles per block of a Phantom dump (0: one block per MPI rank, each under
        /// Fortran's 2 GiB record limit); smaller values write multi-block dumps as MPI runs do.
        phantom_max_block: usize = 0, "particles", Dim::NONE, Range::ANY;
        /// Write /Header/Code = "SWIFT" so that yt's SWIFT frontend opens the HDF5 snapshots.
        swift_compat: bool = false, "", Dim::NONE, Range::ANY;
    }
}

/// A snapshot format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputFormat {
    /// SWIFT-flavoured HDF5 (`io::snapshot`).
    Hdf5,
    /// Phantom's native full dump (`io::phantom`).
    Phantom,
}

enum_config_value!(OutputFormat, [OutputFormat::Hdf5, OutputFormat::Phantom]);

impl ConfigValue for Vec<OutputFormat> {
    fn from_toml(v: &toml::Value, dim: Dim, units: &UnitSystem) -> Result<Self, String> {
        let arr = v.as_array().ok_or("expected an array such as [\"hdf5\", \"phantom\"]")?;
        let mut out: Vec<OutputFormat> = Vec::new();
        for x in arr {
            let f = OutputFormat::from_toml(x, dim, units)?;
            if !out.contains(&f) {
                out.push(f);
            }
        }
        Ok(out)
    }
    fn to_toml(&self) -> Option<String> {
        let items: Vec<String> = self.iter().filter_map(|f| f.to_toml()).collect();
        Some(format!("[{}]", items.join(", ")))
    }
    fn kind() -> String {
        format!("array of {}", OutputFormat::kind())
    }
}

/// Seconds in a wall-clock duration such as "30 min", "2 h", "3600 s", "1 d" (a bare number is
/// seconds).
pub fn parse_wall_seconds(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let (num, unit) = match t.find(|c: char| c.is_alphabetic()) {
        Some(i) => (t[..i].trim(), t[i..].trim()),
        None => (t, "s"),
    };
    let x: f64 = num.parse().map_err(|_| format!("`{t}` is not a duration such as \"30 min\" or \"2 h\""))?;
    let scale = match unit {
        "s" | "sec" | "second" | "seconds" => 1.0,
        "min" | "minute" | "minutes" => 60.0,
        "h" | "hr" | "hour" | "hours" => 3600.0,
        "d" | "day" | "days" => 86_400.0,
        other => return Err(format!("unknown wall-clock unit `{other}` (s, min, h, d)")),
    };
    positive_seconds(x * scale, t)
}

fn positive_seconds(x: f64, text: &str) -> Result<f64, String> {
    if x > 0.0 && x.is_finite() {
        Ok(x)
    } else {
        Err(format!("`{text}`: a duration must be > 0"))
    }
}

/// A wall-clock duration as a TOML value: "none" (None), a string with units, or a number of
/// seconds; `expected` describes the value in the error for other types.
fn wall_duration(v: &toml::Value, expected: &str) -> Result<Option<f64>, String> {
    match v {
        toml::Value::String(s) if matches!(s.trim(), "none" | "") => Ok(None),
        toml::Value::String(s) => parse_wall_seconds(s).map(Some),
        toml::Value::Integer(i) => positive_seconds(*i as f64, &i.to_string()).map(Some),
        toml::Value::Float(x) => positive_seconds(*x, &x.to_string()).map(Some),
        other => Err(format!("expected {expected}, got {}", other.type_str())),
    }
}

/// When checkpoints are written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Interval {
    /// Only on a signal, a stop or the wall-clock limit.
    Never,
    /// Every this many wall-clock seconds.
    Wall(f64),
    /// Every this many steps.
    Steps(u64),
}

impl ConfigValue for Interval {
    fn from_toml(v: &toml::Value, _: Dim, _: &UnitSystem) -> Result<Self, String> {
        match v {
            toml::Value::String(s) if s.trim() == "never" => Ok(Interval::Never),
            toml::Value::String(s) if s.trim().ends_with("steps") || s.trim().ends_with("step") => {
                let n = s.trim().trim_end_matches("steps").trim_end_matches("step").trim();
                match n.parse::<u64>() {
                    Ok(k) if k > 0 => Ok(Interval::Steps(k)),
                    _ => Err(format!("`{s}`: expected a positive whole number of steps, e.g. \"500 steps\"")),
                }
            }
            _ => Ok(wall_duration(v, "a duration or \"N steps\"")?.map_or(Interval::Never, Interval::Wall)),
        }
    }
    fn to_toml(&self) -> Option<String> {
        Some(match self {
            Interval::Never => "\"none\"".into(),
            Interval::Wall(s) => format!("\"{} s\"", float_text(*s)),
            Interval::Steps(k) => format!("\"{k} steps\""),
        })
    }
    fn kind() -> String {
        "wall-clock duration (\"30 min\", \"2 h\"), \"N steps\" or \"none\"".into()
    }
}

/// A wall-clock budget (None: unlimited).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallClock(pub Option<f64>);

impl ConfigValue for WallClock {
    fn from_toml(v: &toml::Value, _: Dim, _: &UnitSystem) -> Result<Self, String> {
        wall_duration(v, "a duration such as \"23.5 h\" or \"none\"").map(WallClock)
    }
    fn to_toml(&self) -> Option<String> {
        Some(match self.0 {
            None => "\"none\"".into(),
            Some(s) => format!("\"{} s\"", float_text(s)),
        })
    }
    fn kind() -> String {
        "wall-clock duration (\"23.5 h\", \"90 min\") or \"none\"".into()
    }
}

/// The whole configuration.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Config {
    /// `[units]`.
    pub units: UnitsConfig,
    /// `[run]`.
    pub run: RunConfig,
    /// `[setup]`.
    pub setup: SetupConfig,
    /// `[sph]`.
    pub sph: SphConfig,
    /// `[viscosity]`.
    pub viscosity: ViscosityConfig,
    /// `[eos]`.
    pub eos: EosConfig,
    /// `[timestep]`.
    pub timestep: TimestepConfig,
    /// `[dust]`.
    pub dust: DustConfig,
    /// `[gravity]`.
    pub gravity: GravityConfig,
    /// `[output]`.
    pub output: OutputConfig,
    /// `[[sinks]]`.
    pub sinks: Vec<SinkConfig>,
}

/// Apply `f` to every section as (key, doc, fields, getter) — the one list of sections.
macro_rules! for_each_section {
    ($cfg:expr, $f:ident) => {{
        $f(&$cfg.units);
        $f(&$cfg.run);
        $f(&$cfg.setup);
        $f(&$cfg.sph);
        $f(&$cfg.viscosity);
        $f(&$cfg.eos);
        $f(&$cfg.timestep);
        $f(&$cfg.dust);
        $f(&$cfg.gravity);
        $f(&$cfg.output);
    }};
}

/// Names of all sections.
pub const SECTIONS: [&str; 10] =
    ["units", "run", "setup", "sph", "viscosity", "eos", "timestep", "dust", "gravity", "output"];

/// The top-level array of tables holding the sinks.
pub const SINKS_KEY: &str = "sinks";

/// Levenshtein distance, for "did you mean" suggestions.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1];
        for (j, &cb) in b.iter().enumerate() {
            cur.push((prev[j] + usize::from(ca != cb)).min(prev[j + 1] + 1).min(cur[j] + 1));
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The closest of `options` to `key`, if reasonably close.
pub fn closest<'a>(key: &str, options: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let lower = key.to_lowercase();
    options
        .into_iter()
        .map(|o| (edit_distance(&lower, &o.to_lowercase()), o))
        .filter(|(d, o)| *d <= 3.max(o.len() / 3))
        .min_by_key(|(d, _)| *d)
        .map(|(_, o)| o)
}

impl Config {
    /// Every dotted key, in `params` order.
    pub fn all_keys() -> Vec<String> {
        let mut keys = Vec::new();
        let cfg = Config::default();
        let mut add = |fields: Vec<FieldInfo>, sec: &str| {
            keys.extend(fields.iter().map(|f| format!("{sec}.{}", f.name)));
        };
        fn fields_of<S: Section>(_: &S) -> (Vec<FieldInfo>, &'static str) {
            (S::fields(), S::KEY)
        }
        let mut collect = |s: (Vec<FieldInfo>, &'static str)| add(s.0, s.1);
        collect(fields_of(&cfg.units));
        collect(fields_of(&cfg.run));
        collect(fields_of(&cfg.setup));
        collect(fields_of(&cfg.sph));
        collect(fields_of(&cfg.viscosity));
        collect(fields_of(&cfg.eos));
        collect(fields_of(&cfg.timestep));
        collect(fields_of(&cfg.dust));
        collect(fields_of(&cfg.gravity));
        collect(fields_of(&cfg.output));
        keys
    }

    /// The unit system of `[units]`.
    pub fn unit_system(&self) -> Result<UnitSystem, ConfigError> {
        let constants = match self.units.constants {
            ConstantsKind::Phantom => Constants::PHANTOM,
            ConstantsKind::Codata => Constants::CODATA,
        };
        let parse = |key: &str, text: &str, want: Dim| -> Result<f64, ConfigError> {
            let err = |m: String| ConfigError { key: key.into(), value: format!("{text:?}"), message: m };
            let t = text.trim();
            let (num, unit) = match t.find(|c: char| c.is_whitespace()) {
                Some(i) if t[..i].parse::<f64>().is_ok() => (t[..i].parse::<f64>().unwrap(), t[i..].trim()),
                _ => (1.0, t),
            };
            let (f, d) = parse_unit_expr(unit, &constants).map_err(err)?;
            if d != want {
                return Err(err(format!("is a {d}, expected a {want}")));
            }
            if !(num * f > 0.0 && (num * f).is_finite()) {
                return Err(err("must be positive".into()));
            }
            Ok(num * f)
        };
        let udist = parse("units.length", &self.units.length, Dim::LENGTH)?;
        let umass = parse("units.mass", &self.units.mass, Dim::MASS)?;
        Ok(UnitSystem::new(udist, umass, constants))
    }

    /// Overlay a TOML table on `self`. Unknown sections or keys, wrong types and out-of-range
    /// values give an error naming the key; `[units]` is applied first so that unit strings in
    /// the other sections use it.
    pub fn apply_table(&mut self, table: &toml::Table) -> Result<(), ConfigError> {
        let all = Config::all_keys();
        for (sec, val) in table {
            if sec == SINKS_KEY {
                continue;
            }
            if !SECTIONS.contains(&sec.as_str()) {
                let hint = closest(sec, SECTIONS).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default();
                return Err(ConfigError {
                    key: sec.clone(),
                    value: String::new(),
                    message: format!("unknown section{hint}; sections are {} and [[{SINKS_KEY}]]", SECTIONS.join(", ")),
                });
            }
            if !val.is_table() {
                return Err(ConfigError {
                    key: sec.clone(),
                    value: val.to_string(),
                    message: "must be a table of keys".into(),
                });
            }
        }
        let empty = toml::Table::new();
        let sub = |s: &str| table.get(s).and_then(|v| v.as_table()).unwrap_or(&empty);
        let provisional = UnitSystem::default();
        apply_section(&mut self.units, sub("units"), &provisional, &all)?;
        let units = self.unit_system()?;
        apply_section(&mut self.run, sub("run"), &units, &all)?;
        apply_section(&mut self.setup, sub("setup"), &units, &all)?;
        apply_section(&mut self.sph, sub("sph"), &units, &all)?;
        if sub("sph").contains_key("kernel") && !sub("sph").contains_key("hfact") {
            self.sph.hfact = self.sph.kernel.default_hfact();
        }
        apply_section(&mut self.viscosity, sub("viscosity"), &units, &all)?;
        apply_section(&mut self.eos, sub("eos"), &units, &all)?;
        apply_section(&mut self.timestep, sub("timestep"), &units, &all)?;
        apply_section(&mut self.dust, sub("dust"), &units, &all)?;
        apply_section(&mut self.gravity, sub("gravity"), &units, &all)?;
        apply_section(&mut self.output, sub("output"), &units, &all)?;
        if let Some(v) = table.get(SINKS_KEY) {
            self.sinks = parse_sinks(v, &units)?;
        }
        self.validate()
    }

    /// Checks that involve several keys.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.run.name.is_empty() || self.run.name.contains(['/', '\\']) {
            return Err(ConfigError {
                key: "run.name".into(),
                value: format!("{:?}", self.run.name),
                message: "must be a non-empty file-name prefix without slashes".into(),
            });
        }
        if self.timestep.individual && self.dust.integration == DragIntegration::Analytic {
            return Err(ConfigError {
                key: "dust.integration".into(),
                value: "\"analytic\"".into(),
                message: "the analytic drag relaxes every pair over one common step; with timestep.individual = true \
                          use \"explicit\" or \"implicit\""
                    .into(),
            });
        }
        if self.eos.r#type == EosKind::Adiabatic && (self.eos.gamma <= 1.0 || self.eos.gamma.is_nan()) {
            return Err(ConfigError {
                key: "eos.gamma".into(),
                value: float_text(self.eos.gamma),
                message: "adiabatic gas needs gamma > 1".into(),
            });
        }
        Ok(())
    }

    /// The equation of state in code units.
    pub fn eos(&self) -> Eos {
        match self.eos.r#type {
            EosKind::Isothermal => Eos::Isothermal { c0: self.eos.cs0 },
            EosKind::LocallyIsothermal => {
                Eos::LocallyIsothermal { c0: self.eos.cs0, r0: self.eos.r0, q: self.eos.q, radius: self.eos.radius }
            }
            EosKind::Adiabatic => Eos::Adiabatic { gamma: self.eos.gamma },
        }
    }

    /// Drag parameters in code units.
    pub fn drag_params(&self) -> DragParams {
        let units = self.unit_system().expect("validated units");
        DragParams {
            law: self.dust.drag,
            k: self.dust.K,
            t_s: self.dust.t_s,
            epstein_prefactor: self.dust.epstein_prefactor,
            s_eff: S_EFF_CGS / (units.umass / (units.udist * units.udist)),
            reconstruct: self.dust.reconstruct,
            drag_speed: self.dust.drag_speed,
            gas_density: self.dust.gas_density,
            nonlinear_solver: self.dust.nonlinear_solver,
        }
    }

    /// The grains of each dust species, in code units.
    pub fn grains(&self) -> Vec<Grain> {
        let units = self.unit_system().expect("validated units");
        let default_density = 3.0 / units.cgs_per_code(Dim::DENSITY);
        self.dust
            .species
            .iter()
            .map(|sp| Grain {
                size: sp.grain_size,
                density: sp.grain_density.or(self.dust.grain_density).unwrap_or(default_density),
            })
            .collect()
    }

    /// Self-gravity parameters (None when `gravity.self_gravity` is off); G = 1 in code units.
    pub fn gravity_params(&self) -> Option<GravityParams> {
        if !self.gravity.self_gravity {
            return None;
        }
        let fixed_h = self.gravity.softening.fixed_length(self.gravity.softening_length);
        let softening = match self.gravity.softening {
            SofteningChoice::Plummer => Softening::Plummer(self.gravity.softening_length),
            _ => Softening::Kernel(self.softening_table()),
        };
        Some(GravityParams { g: 1.0, theta: self.gravity.opening_angle, softening, fixed_h })
    }

    /// The softening table of the SPH kernel (self-gravity and softened sinks).
    pub fn softening_table(&self) -> SofteningTable {
        crate::with_kernel!(self.sph.kernel, K => SofteningTable::new::<K>())
    }

    /// Parameters of the force loop.
    pub fn hydro_params(&self) -> HydroParams {
        HydroParams {
            viscosity: self.viscosity.form,
            alpha: self.viscosity.alpha,
            beta: self.viscosity.beta,
            alpha_u: self.viscosity.alpha_u,
            evolve_u: self.eos.r#type == EosKind::Adiabatic,
            all_pairs: self.viscosity.all_pairs,
        }
    }

    /// The annotated TOML listing of every key (what `dustysph params` prints). Parsing it back
    /// gives the same configuration.
    pub fn annotated_toml(&self) -> String {
        self.annotated_toml_with_defaults(&Config::default())
    }

    /// As [`Config::annotated_toml`], stating `defaults` (a setup's) as the defaults.
    pub fn annotated_toml_with_defaults(&self, defaults: &Config) -> String {
        let mut out = String::from(
            "# dustysph configuration: every key with its meaning, unit, default and valid range.\n\
             # Dimensional values may be bare numbers (code units, G = 1) or strings with units (\"1000 yr\").\n",
        );
        let mut write = |s: &dyn SectionDyn, d: &dyn SectionDyn| {
            out.push_str(&format!("\n# {}\n[{}]\n", s.doc().trim(), s.key()));
            for f in s.fields() {
                out.push_str(&format!("# {}\n", f.doc.trim()));
                let mut facts = vec![format!("type: {}", f.kind)];
                if !f.unit.is_empty() {
                    facts.push(format!("unit: {}", f.unit));
                }
                facts.push(format!("default: {}", d.get(f.name).unwrap_or_else(|| "unset".into())));
                if f.range != Range::ANY {
                    facts.push(format!("range: {}", f.range));
                }
                out.push_str(&format!("#   {}\n", facts.join("; ")));
                let key = if f.name == "r#type" { "type" } else { f.name };
                match s.get(f.name) {
                    Some(v) => out.push_str(&format!("{key} = {v}\n")),
                    None => out.push_str(&format!("# {key} = (unset)\n")),
                }
            }
        };
        write(&self.units, &defaults.units);
        write(&self.run, &defaults.run);
        write(&self.setup, &defaults.setup);
        write(&self.sph, &defaults.sph);
        write(&self.viscosity, &defaults.viscosity);
        write(&self.eos, &defaults.eos);
        write(&self.timestep, &defaults.timestep);
        write(&self.dust, &defaults.dust);
        write(&self.gravity, &defaults.gravity);
        write(&self.output, &defaults.output);
        out.push_str(&format!(
            "\n# Sink particles (Bate, Bonnell & Price 1995), one [[{SINKS_KEY}]] table each: mass [code mass], \
             position [code length], velocity [code velocity], accretion_radius [code length], \
             softening [code length, 0 = unsoftened], spin [code mass length^2/time]\n"
        ));
        for s in &self.sinks {
            out.push_str(&format!("[[{SINKS_KEY}]]\n{}", s.to_toml()));
        }
        out
    }

    /// Every key flattened as (`Section:key`, TOML text of the value) — SWIFT's `/Parameters`.
    pub fn flattened(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut add = |s: &dyn SectionDyn| {
            for f in s.fields() {
                let key = if f.name == "r#type" { "type" } else { f.name };
                out.push((format!("{}:{key}", s.key()), s.get(f.name).unwrap_or_else(|| "none".into())));
            }
        };
        for_each_section!(self, add);
        for (i, s) in self.sinks.iter().enumerate() {
            for line in s.to_toml().lines() {
                if let Some((k, v)) = line.split_once(" = ") {
                    out.push((format!("Sinks:{i}:{k}"), v.to_string()));
                }
            }
        }
        out
    }
}

/// Object-safe view of a [`Section`].
trait SectionDyn {
    fn key(&self) -> &'static str;
    fn doc(&self) -> &'static str;
    fn fields(&self) -> Vec<FieldInfo>;
    fn get(&self, name: &str) -> Option<String>;
}

impl<S: Section> SectionDyn for S {
    fn key(&self) -> &'static str {
        S::KEY
    }
    fn doc(&self) -> &'static str {
        S::DOC
    }
    fn fields(&self) -> Vec<FieldInfo> {
        S::fields()
    }
    fn get(&self, name: &str) -> Option<String> {
        Section::get(self, name)
    }
}

fn apply_section<S: Section>(
    s: &mut S,
    table: &toml::Table,
    units: &UnitSystem,
    all: &[String],
) -> Result<(), ConfigError> {
    let names: Vec<&'static str> = S::fields().iter().map(|f| f.name).collect();
    for (key, val) in table {
        let field = if key == "type" { "r#type" } else { key.as_str() };
        let path = format!("{}.{key}", S::KEY);
        if !names.contains(&field) {
            let shown: Vec<String> = all.iter().map(|k| k.replace("r#type", "type")).collect();
            let hint = closest(&path, shown.iter().map(String::as_str))
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            return Err(ConfigError {
                key: path,
                value: String::new(),
                message: format!("unknown key{hint}; run `dustysph params` for the list"),
            });
        }
        s.set(field, val, units).map_err(|m| ConfigError { key: path, value: val.to_string(), message: m })?;
    }
    Ok(())
}

/// Parse the `[[sinks]]` array of tables.
fn parse_sinks(v: &toml::Value, units: &UnitSystem) -> Result<Vec<SinkConfig>, ConfigError> {
    let not_array = || ConfigError {
        key: SINKS_KEY.into(),
        value: v.to_string(),
        message: "must be an array of tables: [[sinks]] mass = 1.0 ...".into(),
    };
    let arr = v.as_array().ok_or_else(not_array)?;
    arr.iter()
        .enumerate()
        .map(|(i, t)| {
            let t = t.as_table().ok_or_else(not_array)?;
            SinkConfig::from_table(t, units).map_err(|(k, value, message)| ConfigError {
                key: format!("{SINKS_KEY}[{i}].{k}"),
                value,
                message,
            })
        })
        .collect()
}

/// Parse `KEY=VALUE` (VALUE in TOML syntax; a bare word is taken as a string) into `table`.
pub fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<(), ConfigError> {
    let (key, value) = assignment.split_once('=').ok_or_else(|| ConfigError {
        key: assignment.into(),
        value: String::new(),
        message: "--set expects KEY=VALUE, e.g. --set run.t_end=0.2".into(),
    })?;
    let key = key.trim();
    let text = value.trim();
    let value: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {text}")) {
        Ok(mut t) => t.remove("v").expect("parsed"),
        Err(_) => toml::Value::String(text.to_owned()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    if key == SINKS_KEY {
        table.insert(key.to_string(), value);
        return Ok(());
    }
    if parts.len() < 2 || parts.iter().any(|p| p.is_empty()) {
        return Err(ConfigError {
            key: key.into(),
            value: text.into(),
            message: "key must be a dotted path such as run.t_end (or `sinks`, an array of tables)".into(),
        });
    }
    let mut t = table;
    for p in &parts[..parts.len() - 1] {
        let entry = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = entry.as_table_mut().ok_or_else(|| ConfigError {
            key: key.into(),
            value: text.into(),
            message: format!("`{p}` is not a table"),
        })?;
    }
    t.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(s: &str) -> toml::Table {
        toml::from_str(s).unwrap()
    }

    #[test]
    fn overrides_and_units() {
        let mut t = toml::Table::new();
        apply_override(&mut t, "run.t_end=0.3").unwrap();
        apply_override(&mut t, "setup.nx=32").unwrap();
        apply_override(&mut t, "eos.type=isothermal").unwrap();
        apply_override(&mut t, "run.dt_output=\"1 yr\"").unwrap();
        let mut c = Config::default();
        c.apply_table(&t).unwrap();
        assert_eq!(c.run.t_end, 0.3);
        assert_eq!(c.setup.nx, 32);
        assert_eq!(c.eos.r#type, EosKind::Isothermal);
        assert!((c.run.dt_output - 2.0 * std::f64::consts::PI).abs() < 0.02);
    }

    #[test]
    fn errors_name_the_key() {
        let mut c = Config::default();
        let e = c.apply_table(&table("[run]\nt_ned = 1.0")).unwrap_err();
        assert_eq!(e.key, "run.t_ned");
        assert!(e.message.contains("run.t_end"), "{e}");
        let e = c.apply_table(&table("[run]\nt_end = -1.0")).unwrap_err();
        assert_eq!(e.key, "run.t_end");
        assert!(e.message.contains("> 0"), "{e}");
        let e = c.apply_table(&table("[sph]\nkernel = \"cubik\"")).unwrap_err();
        assert!(e.message.contains("\"cubic\""), "{e}");
        let e = c.apply_table(&table("[timestpe]\nC_cour = 0.2")).unwrap_err();
        assert!(e.message.contains("timestep"), "{e}");
        let e = c.apply_table(&table("[run]\nt_end = \"3 au\"")).unwrap_err();
        assert!(e.message.contains("length"), "{e}");
    }

    #[test]
    fn kernel_sets_default_hfact() {
        let mut c = Config::default();
        c.apply_table(&table("[sph]\nkernel = \"wendland_c4\"")).unwrap();
        assert_eq!(c.sph.hfact, 1.5);
    }

    #[test]
    fn annotated_listing_round_trips() {
        let mut c = Config::default();
        c.apply_table(&table("[timestep]\ndt_fixed = 1e-3\n[eos]\ngamma = 1.4\n[run]\nname = \"x y\"")).unwrap();
        let text = c.annotated_toml();
        let mut back = Config::default();
        back.apply_table(&table(&text)).unwrap();
        assert_eq!(back, c);
        let d = Config::default();
        let mut back = Config::default();
        back.apply_table(&table(&d.annotated_toml())).unwrap();
        assert_eq!(back, d);
        assert!(text.contains("type = \"adiabatic\""));
    }
}
