//! Typed daemon configuration (`config/gateway.toml`, `config/plant.toml`), units in the field names.
//!
//! Parsed from TOML (`toml`) and layered with environment overrides `DOGSYNC__SECTION__KEY` (e.g.
//! `DOGSYNC__TIMING__CYCLE_S=0.005`; values read as the `config` crate's `try_parsing` reads them,
//! but keys never as path expressions). The pure entry point is [`from_sources`] (text, variables
//! and a [`Files`] checker; no file I/O with [`MemoryFiles`]). Loading reports *every* problem
//! at once — unknown, missing and mistyped fields, out-of-range values, unreadable or invalid
//! referenced files — each naming the field and where its value came from (file or variable).
//! Relative paths inside a config file are resolved against that file's directory.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use super::DaemonError;

/// Environment variable prefix of the overrides (`DOGSYNC__SECTION__KEY`).
pub const ENV_PREFIX: &str = "DOGSYNC";
/// Separator between prefix, section and key in override variables.
pub const ENV_SEPARATOR: &str = "__";

/// The repository's gateway configuration, embedded as the reference layout.
pub(crate) const GATEWAY_TOML: &str = include_str!("../../config/gateway.toml");
/// The repository's plant configuration, embedded as the reference layout.
pub(crate) const PLANT_TOML: &str = include_str!("../../config/plant.toml");

/// CAN interface names. Vehicle and gearbox may be the same interface.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Interfaces {
    /// The vehicle's J1939 bus (SocketCAN interface name).
    pub vehicle: String,
    /// The private gearbox bus (SocketCAN interface name).
    pub gearbox: String,
}

/// Gateway timing.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GatewayTiming {
    /// Control cycle (GW_CSB_CMD, GW_SYNC_STATUS, ETC1 period).
    pub cycle_s: f64,
    /// Inputs are stale when no valid GBX_SENSORS arrived for this long.
    pub stale_input_s: f64,
    /// Cycle statistics are logged at this interval.
    pub stats_interval_s: f64,
}

/// Files the gateway reads. Relative paths are relative to the config file's directory.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GatewayFiles {
    /// DBC of the vehicle bus.
    pub vehicle_dbc: PathBuf,
    /// DBC of the gearbox bus.
    pub gearbox_dbc: PathBuf,
    /// Gearbox physics parameters (`Params::load`).
    pub gearbox_params: PathBuf,
    /// Synchronizer look-up tables; absent → generated from the parameters at start-up.
    #[serde(default)]
    pub lookup_table: Option<PathBuf>,
}

/// The gateway's J1939 identity and optional source-address pins.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GatewayJ1939 {
    /// Address the gateway claims at start-up (contract: 0x03).
    #[serde(deserialize_with = "de_u8")]
    pub address: u8,
    /// 64-bit J1939 NAME sent in the address claim (integer or "0x…" string).
    #[serde(deserialize_with = "de_u64")]
    pub name: u64,
    /// Pin: accept EEC1/CCVS1 only from this SA (default: any SA).
    #[serde(default, deserialize_with = "de_opt_u8")]
    pub engine_sa: Option<u8>,
    /// Pin: accept TC1 only from this SA.
    #[serde(default, deserialize_with = "de_opt_u8")]
    pub shift_console_sa: Option<u8>,
    /// Pin: accept GBX_SENSORS/GBX_STATUS only from this SA.
    #[serde(default, deserialize_with = "de_opt_u8")]
    pub io_unit_sa: Option<u8>,
}

/// Plausibility limits on the gearbox sensors; a violation forces the safe state.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Plausibility {
    /// Largest plausible input or output shaft speed.
    pub max_shaft_speed_rpm: f64,
    /// Largest plausible change of a shaft speed between two consecutive GBX_SENSORS frames.
    pub max_speed_step_rpm: f64,
}

/// The synchronizer the gateway runs every cycle.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GatewayController {
    /// "thesis" (the thesis' synchronizer) or a baseline: "window", "gradient", "leadtime".
    pub algorithm: String,
    /// "vehicle" or "bench": which output-side inertia the look-up curves assume (must match the
    /// gearbox the gateway is connected to).
    pub rig: dogsync_physics::params::Rig,
}

/// Optional candump recording (`-l` form) with rotation by size.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Record {
    /// Record file; absent → no recording (the `--record` option overrides).
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// Rotate to a new file when the current one reaches this size.
    pub rotate_bytes: u64,
}

/// `config/gateway.toml`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GatewayConfig {
    /// `[interfaces]`: the two CAN interfaces.
    pub interfaces: Interfaces,
    /// `[timing]`: cycle, input timeout and statistics interval.
    pub timing: GatewayTiming,
    /// `[files]`: DBC files, gearbox parameters, look-up table.
    pub files: GatewayFiles,
    /// `[j1939]`: address, NAME and source-address pins.
    pub j1939: GatewayJ1939,
    /// `[plausibility]`: sensor limits.
    pub plausibility: Plausibility,
    /// `[controller]`: the synchronizer and the rig its curves assume.
    pub controller: GatewayController,
    /// `[record]`: optional candump recording.
    pub record: Record,
}

/// Plant timing.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlantTiming {
    /// Plant integration and GBX_SENSORS/GBX_STATUS/EEC1 period.
    pub cycle_s: f64,
    /// No valid GW_CSB_CMD for this long → exhaust and dog enable off (contract: 50 ms).
    pub command_timeout_s: f64,
    /// CCVS1 period (contract: 100 ms).
    pub ccvs1_period_s: f64,
    /// TC1 period (contract: 50 ms).
    pub tc1_period_s: f64,
}

/// Files the plant reads.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlantFiles {
    /// DBC of the vehicle bus.
    pub vehicle_dbc: PathBuf,
    /// DBC of the gearbox bus.
    pub gearbox_dbc: PathBuf,
    /// Gearbox physics parameters of the simulated plant (`Params::load`).
    pub gearbox_params: PathBuf,
    /// Default scenario when `--scenario` is not given.
    #[serde(default)]
    pub scenario: Option<PathBuf>,
}

/// Source addresses the plant sends with (engine, shift console, I/O unit) and the gateway's.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlantJ1939 {
    /// Source address of the simulated engine (EEC1, CCVS1).
    #[serde(deserialize_with = "de_u8")]
    pub engine_sa: u8,
    /// Source address of the simulated shift console (TC1).
    #[serde(deserialize_with = "de_u8")]
    pub shift_console_sa: u8,
    /// Source address of the simulated gearbox I/O unit (GBX_SENSORS, GBX_STATUS).
    #[serde(deserialize_with = "de_u8")]
    pub io_unit_sa: u8,
    /// Pin: accept GW_CSB_CMD only from this SA (default: any SA).
    #[serde(default, deserialize_with = "de_opt_u8")]
    pub gateway_sa: Option<u8>,
}

/// Which output side the plant simulates.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlantModel {
    /// "vehicle" or "bench".
    pub rig: dogsync_physics::params::Rig,
    /// Seed of the plant's random tooth position at each engagement.
    pub seed: u64,
    /// Vehicle rig: acceleration while driving in gear with the clutch closed (launch, between shifts).
    pub drive_accel_m_s2: f64,
    /// The vehicle stops accelerating when the engine reaches this speed in the engaged gear.
    pub drive_max_engine_rpm: f64,
    /// Torque capacity of the closed clutch: closing in neutral, it drags the input shaft to
    /// low idle over the closing stroke (no speed jump).
    pub clutch_torque_nm: f64,
}

/// `config/plant.toml`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// `[interfaces]`: the two CAN interfaces.
    pub interfaces: Interfaces,
    /// `[timing]`: cycle, command timeout and the console's and engine's periods.
    pub timing: PlantTiming,
    /// `[files]`: DBC files, gearbox parameters, default scenario.
    pub files: PlantFiles,
    /// `[j1939]`: the simulated nodes' source addresses and the gateway pin.
    pub j1939: PlantJ1939,
    /// `[plant]`: rig, seed and drive of the simulated truck.
    pub plant: PlantModel,
    /// `[record]`: optional candump recording.
    pub record: Record,
}

/// Where a configuration value came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// The configuration file.
    File(PathBuf),
    /// An override variable (`DOGSYNC__SECTION__KEY`).
    Env(String),
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Source::File(p) => write!(f, "{}", p.display()),
            Source::Env(var) => write!(f, "environment {var}"),
        }
    }
}

/// Why a file a configuration references cannot be used.
#[derive(Debug, Clone, thiserror::Error)]
pub enum FileProblem {
    /// A DBC file does not parse.
    #[error(transparent)]
    Dbc(Arc<dogsync_can::dbc::DbcError>),
    /// The two DBC files do not load together.
    #[error(transparent)]
    Codec(Arc<dogsync_can::CanError>),
    /// The two DBC files load but lack a contract message or signal.
    #[error(transparent)]
    Contract(Arc<dogsync_can::wire::WireError>),
    /// The gearbox parameter file is invalid.
    #[error(transparent)]
    Params(Arc<dogsync_physics::params::ParamsError>),
    /// The scenario file is invalid.
    #[error(transparent)]
    Scenario(Arc<DaemonError>),
    /// The file cannot be read.
    #[error("cannot read: {0}")]
    Unreadable(Arc<std::io::Error>),
    /// An in-memory file set (`MemoryFiles`) has no file of that path.
    #[error("not in the in-memory file set (no such file)")]
    NotInMemory,
}

/// What is wrong with the value of one field (after it parsed as its type).
#[derive(Debug, Clone, thiserror::Error)]
pub enum Fault {
    /// A number outside its valid range.
    #[error("= {value} must be within [{lo}, {hi}]")]
    OutOfRange {
        /// The value given.
        value: f64,
        /// Lowest valid value.
        lo: f64,
        /// Highest valid value.
        hi: f64,
    },
    /// An integer below its minimum.
    #[error("= {value} must be at least {min}")]
    BelowMinimum {
        /// The value given.
        value: u64,
        /// Smallest valid value.
        min: u64,
    },
    /// A timeout shorter than two cycles (`why` says what that would break, or is empty).
    #[error("= {value} must be at least 2 × timing.cycle_s = {}{why}", 2.0 * cycle_s)]
    BelowTwoCycles {
        /// The value given (s).
        value: f64,
        /// The control cycle it is compared with (s).
        cycle_s: f64,
        /// What a shorter timeout would break (may be empty).
        why: &'static str,
    },
    /// A name that cannot be a network interface.
    #[error("= {name:?} is not a network interface name (1–15 characters, no spaces, '/' or ':')")]
    NotAnInterface {
        /// The name given.
        name: String,
    },
    /// A J1939 address that is not a unicast address.
    #[error("= 0x{address:02X} is not a unicast J1939 address (0x00–0xFD)")]
    NotUnicast {
        /// The address given.
        address: u8,
    },
    /// A pinned source address equal to the gateway's own.
    #[error("= 0x{address:02X} is the gateway's own address")]
    OwnAddress {
        /// The address given.
        address: u8,
    },
    /// A `controller.algorithm` that names no synchronizer.
    #[error("= {name:?} is not an algorithm; one of {}", known.join(", "))]
    UnknownAlgorithm {
        /// The name given.
        name: String,
        /// The synchronizers there are.
        known: &'static [&'static str],
    },
    /// A referenced file that cannot be used.
    #[error("= {}: {problem}", path.display())]
    File {
        /// The file, resolved against the configuration's directory.
        path: PathBuf,
        /// What is wrong with it.
        problem: FileProblem,
    },
    /// The field's file together with the file of field `with` (the two DBC files).
    #[error("+ {with}: {problem}")]
    Contract {
        /// The other field's key.
        with: &'static str,
        /// What is wrong with the pair.
        problem: FileProblem,
    },
    /// A file (the recording) whose directory does not exist.
    #[error("= {}: directory {} does not exist", file.display(), dir.display())]
    NoDirectory {
        /// The file.
        file: PathBuf,
        /// Its directory, which does not exist.
        dir: PathBuf,
    },
}

/// One problem of a configuration: the field's dotted key path (its unit is the key's suffix,
/// [`ConfigProblem::unit`]) and where its value came from. `validate` and a failed load report
/// every one of them.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ConfigProblem {
    /// An environment variable with the prefix that does not name a key.
    #[error("environment {name:?}: not a configuration override (`{ENV_PREFIX}{ENV_SEPARATOR}SECTION{ENV_SEPARATOR}KEY`, letters, digits and '_' only)")]
    NotAnOverride {
        /// The variable's name.
        name: String,
    },
    /// A key the table does not have.
    #[error("{from}: unknown field `{key}` (known in this table: {})", known.join(", "))]
    UnknownField {
        /// Where the key came from.
        from: Source,
        /// The dotted key path.
        key: String,
        /// The keys the table has.
        known: Vec<String>,
    },
    /// A key that must be a table holds a value.
    #[error("{from}: `{key}` must be a table [{key}], found {found}")]
    NotATable {
        /// Where the value came from.
        from: Source,
        /// The dotted key path.
        key: String,
        /// The kind of value found.
        found: String,
    },
    /// The value does not deserialize as the field's type (`reason`: serde's error).
    #[error("{from}: field `{key}` = {value}: {reason}")]
    Mistyped {
        /// Where the value came from.
        from: Source,
        /// The dotted key path.
        key: String,
        /// The value as written.
        value: String,
        /// Serde's error (shared: a problem is cloned into reports).
        reason: Arc<serde_json::Error>,
    },
    /// A required key is absent.
    #[error("{}: missing field `{key}`", file.display())]
    Missing {
        /// The configuration file.
        file: PathBuf,
        /// The dotted key path.
        key: String,
    },
    /// The repaired tree still does not deserialize (`reason`: serde's error).
    #[error("{}: {reason}", file.display())]
    Unparsable {
        /// The configuration file.
        file: PathBuf,
        /// Serde's error (shared: a problem is cloned into reports).
        reason: Arc<serde_json::Error>,
    },
    /// The value parsed but breaks a range, cross-field or referenced-file rule.
    #[error("{from}: `{key}` {fault}")]
    Invalid {
        /// Where the value came from.
        from: Source,
        /// The dotted key path.
        key: String,
        /// The rule it breaks.
        fault: Fault,
    },
}

impl ConfigProblem {
    /// The dotted key path of the field (`timing.cycle_s`), if the problem is about one field.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigProblem::NotAnOverride { .. } | ConfigProblem::Unparsable { .. } => None,
            ConfigProblem::UnknownField { key, .. }
            | ConfigProblem::NotATable { key, .. }
            | ConfigProblem::Mistyped { key, .. }
            | ConfigProblem::Missing { key, .. }
            | ConfigProblem::Invalid { key, .. } => Some(key),
        }
    }

    /// The unit of the field, from its key's suffix (`_s` → "s", `_rpm` → "rpm", …).
    pub fn unit(&self) -> Option<&'static str> {
        self.key().and_then(unit_of)
    }
}

/// The unit a key names by its suffix; `None` for unitless fields.
pub fn unit_of(key: &str) -> Option<&'static str> {
    const UNITS: [(&str, &str); 5] = [
        ("_m_s2", "m/s²"),
        ("_rpm", "rpm"),
        ("_nm", "N·m"),
        ("_bytes", "bytes"),
        ("_s", "s"),
    ];
    UNITS
        .iter()
        .find(|(suffix, _)| key.ends_with(suffix))
        .map(|&(_, unit)| unit)
}

/// Which daemon a config file belongs to: `Gateway` (`config/gateway.toml`) or `Plant`
/// (`config/plant.toml`).
// No doc comments on the variants: clap would print them as help of the possible values.
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ConfigKind {
    Gateway,
    Plant,
}

/// Where the configuration came from: the file and the override variables that were applied.
#[derive(Debug, Clone)]
pub struct Origin {
    /// The configuration file.
    pub file: PathBuf,
    /// Override variables (upper-case name → value) with the `DOGSYNC__` prefix.
    pub env: BTreeMap<String, String>,
    /// Keys already reported as missing or mistyped: their semantic checks are skipped.
    pub bad_keys: std::collections::BTreeSet<String>,
    /// How the referenced files are checked ([`Disk`], or [`MemoryFiles`] without file I/O).
    pub files: Arc<dyn Files>,
}

impl Origin {
    /// The source of a dotted key: the override variable if one set it, else the file.
    pub(crate) fn source_of(&self, key: &str) -> Source {
        let var = env_var_name(key);
        if self.env.contains_key(&var) {
            Source::Env(var)
        } else {
            Source::File(self.file.clone())
        }
    }

    fn dir(&self) -> PathBuf {
        self.file
            .parent()
            .map(Path::to_path_buf)
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or_else(|| PathBuf::from("."))
    }
}

/// `timing.cycle_s` → `DOGSYNC__TIMING__CYCLE_S`.
pub(crate) fn env_var_name(key: &str) -> String {
    let mut s = String::from(ENV_PREFIX);
    for part in key.split('.') {
        s.push_str(ENV_SEPARATOR);
        s.push_str(&part.to_uppercase());
    }
    s
}

/// The process environment's `DOGSYNC__…` variables.
pub fn process_env() -> BTreeMap<String, String> {
    let pre = format!("{ENV_PREFIX}{ENV_SEPARATOR}");
    std::env::vars()
        .filter(|(k, _)| k.to_uppercase().starts_with(&pre))
        .map(|(k, v)| (k.to_uppercase(), v))
        .collect()
}

/// A configuration together with its problems-free semantic check.
pub trait DaemonConfig: Serialize + DeserializeOwned + Sized + 'static {
    /// The embedded reference file (field layout, defaults of the repository).
    fn reference() -> Self;
    /// Resolve relative paths against the config file's directory.
    fn resolve_paths(&mut self, dir: &Path);
    /// Every semantic problem (ranges, cross-field rules, referenced files), each naming its field.
    fn problems(&self, origin: &Origin) -> Vec<ConfigProblem>;
}

/// Load a configuration file with the process's `DOGSYNC__…` overrides.
pub fn load<T: DaemonConfig>(path: &Path) -> Result<T, DaemonError> {
    load_with_env(path, process_env())
}

/// Load a configuration file with explicit override variables (tests; `load` passes the process's).
pub fn load_with_env<T: DaemonConfig>(
    path: &Path,
    env: BTreeMap<String, String>,
) -> Result<T, DaemonError> {
    let origin = Origin {
        file: path.to_path_buf(),
        env,
        bad_keys: Default::default(),
        files: Arc::new(Disk),
    };
    let (tree, bad_env) = merged_tree(&origin)?;
    from_tree(tree, bad_env, &origin)
}

/// Load from TOML text (tests), reporting problems as if it came from `origin_file`; the
/// referenced files are checked on disk.
pub fn load_str<T: DaemonConfig>(
    text: &str,
    origin_file: &Path,
    env: BTreeMap<String, String>,
) -> Result<T, DaemonError> {
    from_sources(text, origin_file, env, Arc::new(Disk))
}

/// The pure loader: TOML text + `DOGSYNC__…` override variables → typed configuration →
/// validation, every problem naming its field and source (`origin_file` or the variable). The
/// referenced files are checked through `files`: with a [`MemoryFiles`] there is no file I/O at
/// all (the fuzz target's entry point); relative paths resolve against `origin_file`'s directory.
pub fn from_sources<T: DaemonConfig>(
    text: &str,
    origin_file: &Path,
    env: BTreeMap<String, String>,
    files: Arc<dyn Files>,
) -> Result<T, DaemonError> {
    let origin = Origin {
        file: origin_file.to_path_buf(),
        env,
        bad_keys: Default::default(),
        files,
    };
    let (tree, bad_env) = layered_tree(text, &origin)?;
    from_tree(tree, bad_env, &origin)
}

/// Guess the daemon of a config file from its sections (`[plant]` only exists in plant configs).
pub fn detect_kind(path: &Path) -> Result<ConfigKind, DaemonError> {
    let origin = Origin {
        file: path.to_path_buf(),
        env: BTreeMap::new(),
        bad_keys: Default::default(),
        files: Arc::new(Disk),
    };
    let (tree, _) = merged_tree(&origin)?;
    Ok(match tree.get("plant") {
        Some(_) => ConfigKind::Plant,
        None => ConfigKind::Gateway,
    })
}

fn merged_tree(origin: &Origin) -> Result<(serde_json::Value, Vec<ConfigProblem>), DaemonError> {
    let text = std::fs::read_to_string(&origin.file).map_err(|source| DaemonError::ConfigRead {
        path: origin.file.display().to_string(),
        source,
    })?;
    layered_tree(&text, origin)
}

/// The TOML text as a JSON tree with the override variables layered over it, and a problem for
/// every variable whose name is not an override. Done here rather than with the `config` crate:
/// it reads every key as a path expression, so a key such as `x[183183632]` (a quoted top-level
/// TOML key, or an override variable's name) made it allocate an array of that length (found by
/// the `daemon_config` fuzz target: 2 GB, 19 s for one input).
fn layered_tree(
    text: &str,
    origin: &Origin,
) -> Result<(serde_json::Value, Vec<ConfigProblem>), DaemonError> {
    let table: toml::Table = toml::from_str(text).map_err(|source| DaemonError::ConfigParse {
        path: origin.file.display().to_string(),
        source,
    })?;
    let mut tree = toml_to_json(toml::Value::Table(table));
    let mut bad = Vec::new();
    for (name, value) in &origin.env {
        match override_path(name) {
            Some(path) => set_path(&mut tree, &path, env_value(value)),
            None => bad.push(ConfigProblem::NotAnOverride { name: name.clone() }),
        }
    }
    Ok((tree, bad))
}

fn toml_to_json(v: toml::Value) -> serde_json::Value {
    use serde_json::Value as J;
    match v {
        toml::Value::String(s) => J::String(s),
        toml::Value::Integer(i) => J::from(i),
        toml::Value::Float(f) => serde_json::Number::from_f64(f)
            .map(J::Number)
            .unwrap_or_else(|| J::String(f.to_string())),
        toml::Value::Boolean(b) => J::Bool(b),
        toml::Value::Datetime(d) => J::String(d.to_string()),
        toml::Value::Array(a) => J::Array(a.into_iter().map(toml_to_json).collect()),
        toml::Value::Table(t) => {
            J::Object(t.into_iter().map(|(k, v)| (k, toml_to_json(v))).collect())
        }
    }
}

/// `DOGSYNC__TIMING__CYCLE_S` → `["timing", "cycle_s"]`; `None` unless every section is a
/// non-empty run of ASCII letters, digits and '_'.
fn override_path(name: &str) -> Option<Vec<String>> {
    let pre = format!("{ENV_PREFIX}{ENV_SEPARATOR}");
    let rest = name
        .get(..pre.len())
        .filter(|p| p.eq_ignore_ascii_case(&pre))
        .map(|_| &name[pre.len()..])?;
    let parts: Vec<String> = rest
        .split(ENV_SEPARATOR)
        .map(|p| p.to_ascii_lowercase())
        .collect();
    let ok = parts
        .iter()
        .all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'));
    ok.then_some(parts)
}

/// An override's value: a boolean, an integer, a finite float, else the text (as the `config`
/// crate's `try_parsing` read it; `coerce_env_strings` gives string fields their text back).
fn env_value(v: &str) -> serde_json::Value {
    use serde_json::Value as J;
    if let Ok(b) = v.to_lowercase().parse::<bool>() {
        J::Bool(b)
    } else if let Ok(i) = v.parse::<i64>() {
        J::from(i)
    } else if let Some(n) = v.parse::<f64>().ok().and_then(serde_json::Number::from_f64) {
        J::Number(n)
    } else {
        J::String(v.to_string())
    }
}

/// Set `tree[path…] = value`, creating (or replacing non-table values by) tables on the way.
fn set_path(tree: &mut serde_json::Value, path: &[String], value: serde_json::Value) {
    let mut cur = tree;
    for (i, part) in path.iter().enumerate() {
        if !cur.is_object() {
            *cur = serde_json::Value::Object(Default::default());
        }
        let obj = cur.as_object_mut().expect("made an object");
        if i + 1 == path.len() {
            obj.insert(part.clone(), value);
            return;
        }
        cur = obj
            .entry(part.clone())
            .or_insert_with(|| serde_json::Value::Object(Default::default()));
    }
}

fn from_tree<T: DaemonConfig>(
    mut tree: serde_json::Value,
    bad_env: Vec<ConfigProblem>,
    origin: &Origin,
) -> Result<T, DaemonError> {
    let reference = reference_tree::<T>();
    let reference = &*reference;
    coerce_env_strings(reference, &mut tree, "", origin);
    let mut problems = bad_env;
    // The repaired tree has every unknown field dropped and every missing or mistyped field replaced
    // by the reference value, so the semantic checks still run on all the other fields.
    let mut repaired = tree.clone();
    let mut bad = std::collections::BTreeSet::new();
    structural_problems::<T>(
        reference,
        reference,
        &tree,
        &mut repaired,
        "",
        origin,
        &mut problems,
        &mut bad,
    );
    let origin = &Origin {
        bad_keys: bad,
        ..origin.clone()
    };
    match serde_json::from_value::<T>(repaired) {
        Ok(mut cfg) => {
            cfg.resolve_paths(&origin.dir());
            problems.extend(cfg.problems(origin));
            if problems.is_empty() {
                return Ok(cfg);
            }
        }
        Err(e) => problems.push(ConfigProblem::Unparsable {
            file: origin.file.clone(),
            reason: Arc::new(e),
        }),
    }
    Err(DaemonError::ConfigInvalid {
        path: origin.file.display().to_string(),
        problems,
    })
}

/// The reference configuration as a JSON tree, built once per configuration type (parsing the
/// embedded TOML for every load cost more than the rest of a small load).
fn reference_tree<T: DaemonConfig>() -> Arc<serde_json::Value> {
    type Trees = std::sync::Mutex<HashMap<std::any::TypeId, Arc<serde_json::Value>>>;
    static TREES: OnceLock<Trees> = OnceLock::new();
    let trees = TREES.get_or_init(Default::default);
    let mut trees = trees.lock().unwrap_or_else(|e| e.into_inner());
    trees
        .entry(std::any::TypeId::of::<T>())
        .or_insert_with(|| {
            Arc::new(serde_json::to_value(T::reference()).expect("reference config serializes"))
        })
        .clone()
}

// ---------------------------------------------------------------------------------------------
// Referenced files: on disk, or an in-memory snapshot (no file I/O per load).

/// How the validator reaches the files a configuration references. Each check returns why the
/// file cannot be used.
pub trait Files: Send + Sync + std::fmt::Debug {
    /// A valid DBC file.
    fn dbc(&self, path: &Path) -> Result<(), FileProblem>;
    /// Two DBC files that together define every contract message and signal.
    fn contract(&self, vehicle_dbc: &Path, gearbox_dbc: &Path) -> Result<(), FileProblem>;
    /// A valid gearbox parameter file (`Params::load`).
    fn params(&self, path: &Path) -> Result<(), FileProblem>;
    /// A valid plant scenario.
    fn scenario(&self, path: &Path) -> Result<(), FileProblem>;
    /// A file that exists and can be read.
    fn readable(&self, path: &Path) -> Result<(), FileProblem>;
    /// An existing directory.
    fn is_dir(&self, path: &Path) -> bool;
}

/// The real file system: every check loads the file.
#[derive(Debug, Clone, Copy, Default)]
pub struct Disk;

impl Files for Disk {
    fn dbc(&self, path: &Path) -> Result<(), FileProblem> {
        dogsync_can::dbc::load_file(path)
            .map(|_| ())
            .map_err(|e| FileProblem::Dbc(Arc::new(e)))
    }
    fn contract(&self, vehicle_dbc: &Path, gearbox_dbc: &Path) -> Result<(), FileProblem> {
        let codec = dogsync_can::Codec::from_files(&[vehicle_dbc, gearbox_dbc])
            .map_err(|e| FileProblem::Codec(Arc::new(e)))?;
        dogsync_can::wire::Wire::new(codec)
            .map(|_| ())
            .map_err(|e| FileProblem::Contract(Arc::new(e)))
    }
    fn params(&self, path: &Path) -> Result<(), FileProblem> {
        dogsync_physics::params::Params::load(path)
            .map(|_| ())
            .map_err(|e| FileProblem::Params(Arc::new(e)))
    }
    fn scenario(&self, path: &Path) -> Result<(), FileProblem> {
        super::scenario::Scenario::load(path)
            .map(|_| ())
            .map_err(|e| FileProblem::Scenario(Arc::new(e)))
    }
    fn readable(&self, path: &Path) -> Result<(), FileProblem> {
        std::fs::metadata(path)
            .map(|_| ())
            .map_err(|e| FileProblem::Unreadable(Arc::new(e)))
    }
    fn is_dir(&self, path: &Path) -> bool {
        path.is_dir()
    }
}

/// An in-memory snapshot of some files and directories: each file was checked on disk once, as
/// every kind (DBC, parameters, scenario, readable; every ordered pair as the contract), when the
/// snapshot was taken. Any other path does not exist. Paths compare exactly as written (after
/// the config's own resolution against its directory), without normalisation.
#[derive(Debug, Default, Clone)]
pub struct MemoryFiles {
    dbc: HashMap<PathBuf, Result<(), FileProblem>>,
    params: HashMap<PathBuf, Result<(), FileProblem>>,
    scenario: HashMap<PathBuf, Result<(), FileProblem>>,
    readable: HashMap<PathBuf, Result<(), FileProblem>>,
    contract: HashMap<(PathBuf, PathBuf), Result<(), FileProblem>>,
    dirs: HashSet<PathBuf>,
}

impl MemoryFiles {
    /// Check `files` and `dirs` on disk now; later checks answer from memory.
    pub fn snapshot(files: &[PathBuf], dirs: &[PathBuf]) -> MemoryFiles {
        let mut m = MemoryFiles::default();
        for f in files {
            m.dbc.insert(f.clone(), Disk.dbc(f));
            m.params.insert(f.clone(), Disk.params(f));
            m.scenario.insert(f.clone(), Disk.scenario(f));
            m.readable.insert(f.clone(), Disk.readable(f));
            for g in files {
                m.contract
                    .insert((f.clone(), g.clone()), Disk.contract(f, g));
            }
        }
        m.dirs = dirs.iter().filter(|d| d.is_dir()).cloned().collect();
        m
    }

    fn answer(
        map: &HashMap<PathBuf, Result<(), FileProblem>>,
        path: &Path,
    ) -> Result<(), FileProblem> {
        map.get(path)
            .cloned()
            .unwrap_or(Err(FileProblem::NotInMemory))
    }
}

impl Files for MemoryFiles {
    fn dbc(&self, path: &Path) -> Result<(), FileProblem> {
        Self::answer(&self.dbc, path)
    }
    fn contract(&self, vehicle_dbc: &Path, gearbox_dbc: &Path) -> Result<(), FileProblem> {
        let key = (vehicle_dbc.to_path_buf(), gearbox_dbc.to_path_buf());
        self.contract
            .get(&key)
            .cloned()
            .unwrap_or(Err(FileProblem::NotInMemory))
    }
    fn params(&self, path: &Path) -> Result<(), FileProblem> {
        Self::answer(&self.params, path)
    }
    fn scenario(&self, path: &Path) -> Result<(), FileProblem> {
        Self::answer(&self.scenario, path)
    }
    fn readable(&self, path: &Path) -> Result<(), FileProblem> {
        Self::answer(&self.readable, path)
    }
    fn is_dir(&self, path: &Path) -> bool {
        self.dirs.contains(path)
    }
}

/// Override variables are parsed as numbers when they look like one; a string field set from the
/// environment gets its text back (e.g. an interface named `7`). Values from the file are not touched.
fn coerce_env_strings(
    reference: &serde_json::Value,
    user: &mut serde_json::Value,
    prefix: &str,
    origin: &Origin,
) {
    use serde_json::Value as J;
    match (reference, user) {
        (J::Object(r), J::Object(u)) => {
            for (k, uv) in u.iter_mut() {
                if let Some(rv) = r.get(k) {
                    coerce_env_strings(rv, uv, &join(prefix, k), origin);
                }
            }
        }
        (J::String(_), u @ (J::Number(_) | J::Bool(_)))
            if origin.env.contains_key(&env_var_name(prefix)) =>
        {
            *u = J::String(u.to_string());
        }
        _ => {}
    }
}

/// Collect unknown, missing and mistyped fields. A leaf is type-checked by deserializing the reference
/// with only that leaf replaced by the user's value, so each field reports its own serde message.
/// `repaired` (a copy of `user`) gets unknown fields removed and bad fields set to the reference.
fn structural_problems<T: DaemonConfig>(
    root_ref: &serde_json::Value,
    reference: &serde_json::Value,
    user: &serde_json::Value,
    repaired: &mut serde_json::Value,
    prefix: &str,
    origin: &Origin,
    out: &mut Vec<ConfigProblem>,
    bad: &mut std::collections::BTreeSet<String>,
) {
    use serde_json::Value as J;
    let (J::Object(r), J::Object(u)) = (reference, user) else {
        return;
    };
    let J::Object(fix) = repaired else {
        return;
    };
    for (k, uv) in u {
        let key = join(prefix, k);
        match r.get(k) {
            None => {
                out.push(ConfigProblem::UnknownField {
                    from: origin.source_of(&key),
                    known: r.keys().cloned().collect(),
                    key,
                });
                fix.remove(k);
            }
            Some(rv @ J::Object(_)) => {
                if uv.is_object() {
                    if let Some(slot) = fix.get_mut(k) {
                        structural_problems::<T>(root_ref, rv, uv, slot, &key, origin, out, bad);
                    }
                } else {
                    out.push(ConfigProblem::NotATable {
                        from: origin.source_of(&key),
                        key: key.clone(),
                        found: uv.to_string(),
                    });
                    fix.insert(k.clone(), rv.clone());
                    bad.insert(key);
                }
            }
            Some(rv) => {
                let mut candidate = root_ref.clone();
                if let Some(slot) = pointer_mut(&mut candidate, &key) {
                    *slot = uv.clone();
                }
                if let Err(e) = serde_json::from_value::<T>(candidate) {
                    out.push(ConfigProblem::Mistyped {
                        from: origin.source_of(&key),
                        key: key.clone(),
                        value: uv.to_string(),
                        reason: Arc::new(e),
                    });
                    fix.insert(k.clone(), rv.clone());
                    bad.insert(key);
                }
            }
        }
    }
    for (k, rv) in r {
        if !u.contains_key(k) && !rv.is_null() {
            let key = join(prefix, k);
            out.push(ConfigProblem::Missing {
                file: origin.file.clone(),
                key: key.clone(),
            });
            fix.insert(k.clone(), rv.clone());
            bad.insert(key);
        }
    }
}

fn join(prefix: &str, k: &str) -> String {
    if prefix.is_empty() {
        k.to_string()
    } else {
        format!("{prefix}.{k}")
    }
}

fn pointer_mut<'a>(v: &'a mut serde_json::Value, key: &str) -> Option<&'a mut serde_json::Value> {
    let mut cur = v;
    for part in key.split('.') {
        cur = cur.as_object_mut()?.get_mut(part)?;
    }
    Some(cur)
}

// ---------------------------------------------------------------------------------------------
// Numbers that may be written as integers or "0x…" strings (hex is natural for J1939 addresses).

#[derive(Deserialize)]
#[serde(untagged)]
enum IntOrText {
    Int(u64),
    Text(String),
}

/// A J1939 number written as text that is neither decimal nor `0x`-hex.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{text}` is not an integer (decimal or 0x-hex)")]
pub(crate) struct NotAnInteger {
    pub text: String,
}

fn parse_int(v: IntOrText) -> Result<u64, NotAnInteger> {
    match v {
        IntOrText::Int(i) => Ok(i),
        IntOrText::Text(s) => {
            let t = s.trim();
            let r = if let Some(h) = t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
                u64::from_str_radix(&h.replace('_', ""), 16)
            } else {
                t.replace('_', "").parse::<u64>()
            };
            r.map_err(|_| NotAnInteger { text: s })
        }
    }
}

fn de_u64<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    parse_int(IntOrText::deserialize(d)?).map_err(serde::de::Error::custom)
}

fn de_u8<'de, D: Deserializer<'de>>(d: D) -> Result<u8, D::Error> {
    let v = de_u64(d)?;
    u8::try_from(v).map_err(|_| serde::de::Error::custom(format!("{v} does not fit in 8 bits")))
}

fn de_opt_u8<'de, D: Deserializer<'de>>(d: D) -> Result<Option<u8>, D::Error> {
    match Option::<IntOrText>::deserialize(d)? {
        None => Ok(None),
        Some(v) => {
            let v = parse_int(v).map_err(serde::de::Error::custom)?;
            u8::try_from(v)
                .map(Some)
                .map_err(|_| serde::de::Error::custom(format!("{v} does not fit in 8 bits")))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Semantic checks shared by both daemons.

struct Checker<'a> {
    origin: &'a Origin,
    out: Vec<ConfigProblem>,
}

impl<'a> Checker<'a> {
    fn new(origin: &'a Origin) -> Self {
        Self {
            origin,
            out: Vec::new(),
        }
    }

    fn push(&mut self, key: &str, fault: Fault) {
        let reported = self.origin.bad_keys.iter().any(|b| {
            key == b
                || key
                    .strip_prefix(b.as_str())
                    .is_some_and(|r| r.starts_with('.'))
        });
        if reported {
            return;
        }
        self.out.push(ConfigProblem::Invalid {
            from: self.origin.source_of(key),
            key: key.to_string(),
            fault,
        });
    }

    fn range(&mut self, key: &str, x: f64, lo: f64, hi: f64) {
        if !(x.is_finite() && x >= lo && x <= hi) {
            self.push(key, Fault::OutOfRange { value: x, lo, hi });
        }
    }

    fn iface(&mut self, key: &str, name: &str) {
        // Linux IFNAMSIZ is 16 including the terminating NUL.
        let ok = !name.is_empty()
            && name.len() <= 15
            && !name
                .chars()
                .any(|c| c.is_whitespace() || c == '/' || c == ':' || c.is_control());
        if !ok {
            self.push(
                key,
                Fault::NotAnInterface {
                    name: name.to_string(),
                },
            );
        }
    }

    fn address(&mut self, key: &str, sa: u8) {
        if sa > 253 {
            self.push(key, Fault::NotUnicast { address: sa });
        }
    }

    fn dbc(&mut self, key: &str, path: &Path) -> bool {
        match self.origin.files.dbc(path) {
            Ok(_) => true,
            Err(problem) => {
                self.push(
                    key,
                    Fault::File {
                        path: path.to_path_buf(),
                        problem,
                    },
                );
                false
            }
        }
    }

    /// Both DBC files together must define every contract message and signal.
    fn contract(&mut self, vehicle: &Path, gearbox: &Path) {
        if let Err(problem) = self.origin.files.contract(vehicle, gearbox) {
            self.push(
                "files.vehicle_dbc",
                Fault::Contract {
                    with: "files.gearbox_dbc",
                    problem,
                },
            );
        }
    }

    fn params(&mut self, key: &str, path: &Path) {
        if let Err(problem) = self.origin.files.params(path) {
            self.file_fault(key, path, problem);
        }
    }

    fn readable(&mut self, key: &str, path: &Path) {
        if let Err(problem) = self.origin.files.readable(path) {
            self.file_fault(key, path, problem);
        }
    }

    fn file_fault(&mut self, key: &str, path: &Path, problem: FileProblem) {
        self.push(
            key,
            Fault::File {
                path: path.to_path_buf(),
                problem,
            },
        );
    }

    /// Both interface names (shared by both daemons).
    fn interfaces(&mut self, i: &Interfaces) {
        self.iface("interfaces.vehicle", &i.vehicle);
        self.iface("interfaces.gearbox", &i.gearbox);
    }

    /// `timing.cycle_s` within `[lo, 0.1]` s.
    fn cycle(&mut self, cycle_s: f64, lo: f64) {
        self.range("timing.cycle_s", cycle_s, lo, 0.1);
    }

    /// A timeout `key` of at least two cycles, so one late frame does not trip it.
    fn two_cycles(&mut self, key: &str, timeout_s: f64, cycle_s: f64, why: &'static str) {
        // A non-finite timeout is already reported by its range check.
        if cycle_s.is_finite() && timeout_s.is_finite() && timeout_s < 2.0 * cycle_s {
            self.push(
                key,
                Fault::BelowTwoCycles {
                    value: timeout_s,
                    cycle_s,
                    why,
                },
            );
        }
    }

    /// The files both daemons read: the two DBC files (each valid, together the contract) and the
    /// gearbox parameters.
    fn common_files(&mut self, vehicle_dbc: &Path, gearbox_dbc: &Path, gearbox_params: &Path) {
        if self.dbc("files.vehicle_dbc", vehicle_dbc) & self.dbc("files.gearbox_dbc", gearbox_dbc) {
            self.contract(vehicle_dbc, gearbox_dbc);
        }
        self.params("files.gearbox_params", gearbox_params);
    }

    fn record(&mut self, r: &Record) {
        const MIN_ROTATE_BYTES: u64 = 4096;
        if r.rotate_bytes < MIN_ROTATE_BYTES {
            self.push(
                "record.rotate_bytes",
                Fault::BelowMinimum {
                    value: r.rotate_bytes,
                    min: MIN_ROTATE_BYTES,
                },
            );
        }
        if let Some(f) = &r.file {
            let dir = f
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            if !self.origin.files.is_dir(dir) {
                self.push(
                    "record.file",
                    Fault::NoDirectory {
                        file: f.clone(),
                        dir: dir.to_path_buf(),
                    },
                );
            }
        }
    }
}

fn resolve(dir: &Path, p: &mut PathBuf) {
    if p.is_relative() {
        *p = dir.join(&*p);
    }
}

/// Resolve the paths both daemons have (DBC files, gearbox parameters, record file) plus `extra`.
fn resolve_common(
    dir: &Path,
    [vehicle_dbc, gearbox_dbc, gearbox_params]: [&mut PathBuf; 3],
    extra: Option<&mut PathBuf>,
    record: &mut Record,
) {
    resolve(dir, vehicle_dbc);
    resolve(dir, gearbox_dbc);
    resolve(dir, gearbox_params);
    if let Some(x) = extra {
        resolve(dir, x);
    }
    if let Some(r) = &mut record.file {
        resolve(dir, r);
    }
}

impl DaemonConfig for GatewayConfig {
    fn reference() -> Self {
        toml::from_str(GATEWAY_TOML).expect("embedded config/gateway.toml parses")
    }

    fn resolve_paths(&mut self, dir: &Path) {
        let f = &mut self.files;
        resolve_common(
            dir,
            [
                &mut f.vehicle_dbc,
                &mut f.gearbox_dbc,
                &mut f.gearbox_params,
            ],
            f.lookup_table.as_mut(),
            &mut self.record,
        );
    }

    fn problems(&self, origin: &Origin) -> Vec<ConfigProblem> {
        let mut c = Checker::new(origin);
        c.interfaces(&self.interfaces);
        let t = &self.timing;
        c.cycle(t.cycle_s, 0.001);
        // the contract: the gateway sends the safe state when no valid GBX_SENSORS came for 30 ms;
        // a longer timeout (at start or by a reload) would break it
        c.range("timing.stale_input_s", t.stale_input_s, 0.002, 0.030);
        c.two_cycles(
            "timing.stale_input_s",
            t.stale_input_s,
            t.cycle_s,
            " (one late frame must not trip it)",
        );
        c.range("timing.stats_interval_s", t.stats_interval_s, 0.1, 3600.0);
        let f = &self.files;
        c.common_files(&f.vehicle_dbc, &f.gearbox_dbc, &f.gearbox_params);
        if let Some(l) = &f.lookup_table {
            c.readable("files.lookup_table", l);
        }
        let j = &self.j1939;
        c.address("j1939.address", j.address);
        for (k, v) in [
            ("j1939.engine_sa", j.engine_sa),
            ("j1939.shift_console_sa", j.shift_console_sa),
            ("j1939.io_unit_sa", j.io_unit_sa),
        ] {
            if let Some(sa) = v {
                c.address(k, sa);
                if sa == j.address {
                    c.push(k, Fault::OwnAddress { address: sa });
                }
            }
        }
        let p = &self.plausibility;
        // 16-bit speed at 0.125 rpm: the largest valid (non-"n/a") value is 0xFAFF · 0.125.
        c.range(
            "plausibility.max_shaft_speed_rpm",
            p.max_shaft_speed_rpm,
            1.0,
            8031.875,
        );
        c.range(
            "plausibility.max_speed_step_rpm",
            p.max_speed_step_rpm,
            1.0,
            8031.875,
        );
        let a = &self.controller.algorithm;
        if !dogsync_sync::baselines::ALGORITHMS.contains(&a.as_str()) {
            c.push(
                "controller.algorithm",
                Fault::UnknownAlgorithm {
                    name: a.clone(),
                    known: &dogsync_sync::baselines::ALGORITHMS,
                },
            );
        }
        c.record(&self.record);
        c.out
    }
}

impl DaemonConfig for PlantConfig {
    fn reference() -> Self {
        toml::from_str(PLANT_TOML).expect("embedded config/plant.toml parses")
    }

    fn resolve_paths(&mut self, dir: &Path) {
        let f = &mut self.files;
        resolve_common(
            dir,
            [
                &mut f.vehicle_dbc,
                &mut f.gearbox_dbc,
                &mut f.gearbox_params,
            ],
            f.scenario.as_mut(),
            &mut self.record,
        );
    }

    fn problems(&self, origin: &Origin) -> Vec<ConfigProblem> {
        let mut c = Checker::new(origin);
        c.interfaces(&self.interfaces);
        let t = &self.timing;
        c.cycle(t.cycle_s, 0.0005);
        c.range("timing.command_timeout_s", t.command_timeout_s, 0.002, 1.0);
        c.two_cycles(
            "timing.command_timeout_s",
            t.command_timeout_s,
            t.cycle_s,
            "",
        );
        c.range("timing.ccvs1_period_s", t.ccvs1_period_s, 0.001, 10.0);
        c.range("timing.tc1_period_s", t.tc1_period_s, 0.001, 10.0);
        let f = &self.files;
        c.common_files(&f.vehicle_dbc, &f.gearbox_dbc, &f.gearbox_params);
        if let Some(s) = &f.scenario {
            if let Err(problem) = origin.files.scenario(s) {
                c.file_fault("files.scenario", s, problem);
            }
        }
        let j = &self.j1939;
        c.address("j1939.engine_sa", j.engine_sa);
        c.address("j1939.shift_console_sa", j.shift_console_sa);
        c.address("j1939.io_unit_sa", j.io_unit_sa);
        if let Some(g) = j.gateway_sa {
            c.address("j1939.gateway_sa", g);
        }
        c.range(
            "plant.drive_accel_m_s2",
            self.plant.drive_accel_m_s2,
            0.0,
            5.0,
        );
        c.range(
            "plant.drive_max_engine_rpm",
            self.plant.drive_max_engine_rpm,
            700.0,
            4000.0,
        );
        c.range(
            "plant.clutch_torque_nm",
            self.plant.clutch_torque_nm,
            50.0,
            20000.0,
        );
        c.record(&self.record);
        c.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo(p: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
    }

    fn env(pairs: &[(&str, &str)]) -> BTreeMap<String, String> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn an_unreadable_or_malformed_file_carries_its_typed_cause() {
        let e = load::<GatewayConfig>(Path::new("no-such-config.toml")).unwrap_err();
        assert!(matches!(e, DaemonError::ConfigRead { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            "cannot read configuration no-such-config.toml"
        );
        let io = std::error::Error::source(&e)
            .and_then(|c| c.downcast_ref::<std::io::Error>())
            .expect("the OS error is the source");
        assert_eq!(io.kind(), std::io::ErrorKind::NotFound);
        assert!(e.causes_on_its_line());

        let path =
            std::env::temp_dir().join(format!("dogsync-unclosed-{}.toml", std::process::id()));
        std::fs::write(&path, "garbage = [\n").unwrap();
        let e = load::<PlantConfig>(&path).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        assert!(matches!(e, DaemonError::ConfigParse { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            format!("cannot read configuration {}", path.display())
        );
        let toml = std::error::Error::source(&e)
            .and_then(|c| c.downcast_ref::<toml::de::Error>())
            .expect("the TOML error is the source");
        assert!(toml.to_string().contains("unclosed array"), "{toml}");
        assert_eq!(
            dogsync_base::error::Chain(&e).to_string(),
            format!("cannot read configuration {}: {toml}", path.display())
        );
    }

    #[test]
    fn repository_configs_load() {
        let g: GatewayConfig =
            load_with_env(&repo("config/gateway.toml"), BTreeMap::new()).unwrap();
        assert_eq!(g.timing.cycle_s, 0.010);
        assert_eq!(g.timing.stale_input_s, 0.030);
        assert_eq!(g.j1939.address, 0x03);
        assert_eq!(
            (g.controller.algorithm.as_str(), g.controller.rig),
            ("thesis", dogsync_physics::params::Rig::Vehicle)
        );
        assert!(g.files.gearbox_params.is_absolute());
        let p: PlantConfig = load_with_env(&repo("config/plant.toml"), BTreeMap::new()).unwrap();
        assert_eq!(p.timing.command_timeout_s, 0.050);
        assert_eq!(p.j1939.io_unit_sa, 0x80);
    }

    #[test]
    fn environment_overrides_layer_over_the_file() {
        let g: GatewayConfig = load_with_env(
            &repo("config/gateway.toml"),
            env(&[
                ("DOGSYNC__TIMING__CYCLE_S", "0.005"),
                ("DOGSYNC__INTERFACES__GEARBOX", "can7"),
                ("DOGSYNC__J1939__IO_UNIT_SA", "0x81"),
            ]),
        )
        .unwrap();
        assert_eq!(g.timing.cycle_s, 0.005);
        assert_eq!(g.interfaces.gearbox, "can7");
        assert_eq!(g.interfaces.vehicle, "vcan0");
        assert_eq!(g.j1939.io_unit_sa, Some(0x81));
    }

    #[test]
    fn numeric_interface_name_from_environment_stays_a_string() {
        let g: GatewayConfig = load_with_env(
            &repo("config/gateway.toml"),
            env(&[("DOGSYNC__INTERFACES__VEHICLE", "7")]),
        )
        .unwrap();
        assert_eq!(g.interfaces.vehicle, "7");
    }

    #[test]
    fn every_problem_is_reported_with_field_and_source() {
        let text = GATEWAY_TOML
            .replace("cycle_s = 0.010", "cycle_s = \"fast\"")
            .replace(
                "stats_interval_s = 10.0",
                "stats_interval_s = 10.0\nstats_every = 3",
            )
            .replace("max_speed_step_rpm", "#max_speed_step_rpm")
            .replace("rotate_bytes = 67108864", "rotate_bytes = 10")
            .replace("gearbox = \"vcan1\"", "gearbox = 1");
        let err = load_str::<GatewayConfig>(
            &text,
            &repo("config/x.toml"),
            env(&[("DOGSYNC__J1939__ADDRESS", "300")]),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("timing.cycle_s"), "{err}");
        assert!(err.contains("timing.stats_every"), "{err}");
        assert!(err.contains("plausibility.max_speed_step_rpm"), "{err}");
        assert!(err.contains("environment DOGSYNC__J1939__ADDRESS"), "{err}");
        assert!(err.contains("x.toml"), "{err}");
        // A number is not an interface name when it comes from the file.
        assert!(err.contains("interfaces.gearbox"), "{err}");
        // Semantic checks still run on the fields that parsed.
        assert!(err.contains("record.rotate_bytes"), "{err}");
        assert_eq!(err.matches("\n  - ").count(), 6, "{err}");
    }

    #[test]
    fn semantic_problems_are_all_reported() {
        let text = GATEWAY_TOML
            .replace("stale_input_s = 0.030", "stale_input_s = 0.012")
            .replace("vehicle = \"vcan0\"", "vehicle = \"has space\"")
            .replace("max_shaft_speed_rpm = 4000.0", "max_shaft_speed_rpm = -1.0")
            .replace("rotate_bytes = 67108864", "rotate_bytes = 10")
            .replace("algorithm = \"thesis\"", "algorithm = \"magic\"");
        let err = load_str::<GatewayConfig>(&text, &repo("config/x.toml"), BTreeMap::new())
            .unwrap_err()
            .to_string();
        for k in [
            "timing.stale_input_s",
            "interfaces.vehicle",
            "plausibility.max_shaft_speed_rpm",
            "record.rotate_bytes",
            "`controller.algorithm` = \"magic\" is not an algorithm; one of thesis, window, gradient, leadtime",
        ] {
            assert!(err.contains(k), "{k} missing from: {err}");
        }
        assert_eq!(err.matches("\n  - ").count(), 5, "{err}");
    }

    #[test]
    fn plant_shares_the_common_checks() {
        let text = PLANT_TOML
            .replace("gearbox = \"vcan1\"", "gearbox = \"a/b\"")
            .replace("command_timeout_s = 0.050", "command_timeout_s = 0.003")
            .replace("../dbc/gearbox.dbc", "../dbc/nonexistent.dbc");
        let err = load_str::<PlantConfig>(&text, &repo("config/x.toml"), BTreeMap::new())
            .unwrap_err()
            .to_string();
        for k in [
            "interfaces.gearbox",
            "timing.command_timeout_s` = 0.003 must be at least 2 × timing.cycle_s",
            "files.gearbox_dbc",
        ] {
            assert!(err.contains(k), "{k} missing from: {err}");
        }
        assert_eq!(err.matches("\n  - ").count(), 3, "{err}");
    }

    #[test]
    fn referenced_files_are_checked() {
        let text = GATEWAY_TOML
            .replace("../dbc/vehicle.dbc", "../dbc/nonexistent.dbc")
            .replace(
                "gearbox_params = \"gearbox.toml\"",
                "gearbox_params = \"gateway.toml\"",
            );
        let err = load_str::<GatewayConfig>(&text, &repo("config/x.toml"), BTreeMap::new())
            .unwrap_err()
            .to_string();
        assert!(err.contains("files.vehicle_dbc"), "{err}");
        assert!(err.contains("nonexistent.dbc"), "{err}");
        assert!(err.contains("files.gearbox_params"), "{err}");
    }

    /// The in-memory file set answers for the files it holds and refuses every other path even
    /// when it exists on disk: `from_sources` with a `MemoryFiles` does no file I/O of its own
    /// (a loader that bypassed `Files` would load the second text).
    #[test]
    fn from_sources_checks_referenced_files_only_through_the_given_file_set() {
        let origin = repo("config/gateway.toml");
        let disk: GatewayConfig = load_str(GATEWAY_TOML, &origin, BTreeMap::new()).unwrap();
        let f = &disk.files;
        let snap = MemoryFiles::snapshot(
            &[
                f.vehicle_dbc.clone(),
                f.gearbox_dbc.clone(),
                f.gearbox_params.clone(),
            ],
            &[repo("config")],
        );
        let mem: GatewayConfig = from_sources(
            GATEWAY_TOML,
            &origin,
            BTreeMap::new(),
            Arc::new(snap.clone()),
        )
        .unwrap();
        assert_eq!(mem, disk);
        // the plant's parameters, a real file, are not in the set
        let text = GATEWAY_TOML.replace(
            "gearbox_params = \"gearbox.toml\"",
            "gearbox_params = \"plant.toml\"",
        );
        assert!(repo("config/plant.toml").is_file());
        let err = from_sources::<GatewayConfig>(&text, &origin, BTreeMap::new(), Arc::new(snap))
            .unwrap_err()
            .to_string();
        assert!(err.contains("files.gearbox_params"), "{err}");
        assert!(err.contains("not in the in-memory file set"), "{err}");
        assert_eq!(err.matches("\n  - ").count(), 1, "{err}");
        // a snapshot of an invalid file keeps its error: the gateway config is no DBC file
        let bad = MemoryFiles::snapshot(&[repo("config/gateway.toml")], &[]);
        assert!(bad.dbc(&repo("config/gateway.toml")).is_err());
        assert!(bad.readable(&repo("config/gateway.toml")).is_ok());
        assert!(!bad.is_dir(&repo("config")));
    }

    /// Found by the `daemon_config` fuzz target: a key with a subscript, `x[183183632]`, as an
    /// override variable's name (or a quoted top-level TOML key) made the `config` crate allocate
    /// an array of that length (2 GB, 19 s). Now the name is a problem naming the variable, the
    /// key an unknown field, and both load at once.
    #[test]
    fn keys_with_subscripts_are_refused_without_allocating() {
        let origin = repo("config/gateway.toml");
        let text = format!("\"x[183183632]\" = 1\n{GATEWAY_TOML}");
        // what the load allocates is bounded in tests/fuzz_regressions.rs (a counting allocator)
        let err = load_str::<GatewayConfig>(
            &text,
            &origin,
            env(&[
                ("DOGSYNC__VE3166[183183632]", "1"),
                ("DOGSYNC__TIMING__CYCLE_S", "0.015"),
                ("DOGSYNC__TIMING__STALE_INPUT_S", "0.03"),
            ]),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("DOGSYNC__VE3166[183183632]"), "{err}");
        assert!(err.contains("unknown field `x[183183632]`"), "{err}");
        assert_eq!(err.matches("\n  - ").count(), 2, "{err}");
        // valid overrides still apply (and are checked) next to the refused one
        let g: GatewayConfig = load_str(
            GATEWAY_TOML,
            &origin,
            env(&[
                ("DOGSYNC__TIMING__CYCLE_S", "0.015"),
                ("DOGSYNC__TIMING__STALE_INPUT_S", "0.03"),
            ]),
        )
        .unwrap();
        assert_eq!((g.timing.cycle_s, g.timing.stale_input_s), (0.015, 0.03));
        for bad in [
            "DOGSYNC__",
            "DOGSYNC__TIMING____CYCLE_S",
            "DOGSYNC__A.B",
            "DOGSYNC__É",
        ] {
            assert_eq!(override_path(bad), None, "{bad}");
        }
        assert_eq!(
            override_path("dogsync__timing__cycle_s"),
            Some(vec!["timing".to_string(), "cycle_s".to_string()])
        );
    }

    #[test]
    fn hex_and_decimal_addresses() {
        assert_eq!(parse_int(IntOrText::Text("0x1F".into())), Ok(31));
        assert_eq!(parse_int(IntOrText::Text("31".into())), Ok(31));
        assert_eq!(parse_int(IntOrText::Int(31)), Ok(31));
        assert_eq!(
            parse_int(IntOrText::Text("0xZZ".into())),
            Err(NotAnInteger {
                text: "0xZZ".into()
            })
        );
    }

    fn problems_of(err: DaemonError) -> Vec<ConfigProblem> {
        match err {
            DaemonError::ConfigInvalid { problems, .. } => problems,
            e => panic!("not an invalid configuration: {e}"),
        }
    }

    /// Each problem names its key, the unit of the key and the offending value, as the caller
    /// (a reloading daemon, `validate`) sees them, not only in the printed text.
    #[test]
    fn problems_carry_key_unit_source_and_value() {
        let text = GATEWAY_TOML
            .replace("stale_input_s = 0.030", "stale_input_s = 0.045")
            .replace("rotate_bytes = 67108864", "rotate_bytes = 10")
            .replace("algorithm = \"thesis\"", "algorithm = \"magic\"");
        let file = repo("config/x.toml");
        let problems = problems_of(
            load_str::<GatewayConfig>(&text, &file, env(&[("DOGSYNC__J1939__ENGINE_SA", "0x03")]))
                .unwrap_err(),
        );
        assert_eq!(problems.len(), 4, "{problems:?}");
        let by_key = |k: &str| {
            problems
                .iter()
                .find(|p| p.key() == Some(k))
                .unwrap_or_else(|| panic!("no problem for {k}: {problems:?}"))
        };
        match by_key("timing.stale_input_s") {
            p @ ConfigProblem::Invalid {
                from: Source::File(f),
                fault: Fault::OutOfRange { value, lo, hi },
                ..
            } => {
                assert_eq!((*value, *lo, *hi), (0.045, 0.002, 0.030));
                assert_eq!(f, &file);
                assert_eq!(p.unit(), Some("s"));
                assert!(p
                    .to_string()
                    .ends_with("`timing.stale_input_s` = 0.045 must be within [0.002, 0.03]"));
            }
            p => panic!("{p:?}"),
        }
        match by_key("record.rotate_bytes") {
            p @ ConfigProblem::Invalid {
                fault:
                    Fault::BelowMinimum {
                        value: 10,
                        min: 4096,
                    },
                ..
            } => assert_eq!(p.unit(), Some("bytes")),
            p => panic!("{p:?}"),
        }
        match by_key("controller.algorithm") {
            p @ ConfigProblem::Invalid {
                fault: Fault::UnknownAlgorithm { name, .. },
                ..
            } => {
                assert_eq!(name, "magic");
                assert_eq!(p.unit(), None);
            }
            p => panic!("{p:?}"),
        }
        match by_key("j1939.engine_sa") {
            ConfigProblem::Invalid {
                from: Source::Env(var),
                fault: Fault::OwnAddress { address: 0x03 },
                ..
            } => assert_eq!(var, "DOGSYNC__J1939__ENGINE_SA"),
            p => panic!("{p:?}"),
        }
    }

    #[test]
    fn structural_problems_carry_key_and_value() {
        let text = GATEWAY_TOML
            .replace("cycle_s = 0.010", "cycle_s = \"fast\"")
            .replace("max_speed_step_rpm", "#max_speed_step_rpm");
        let problems = problems_of(
            load_str::<GatewayConfig>(
                &text,
                &repo("config/x.toml"),
                env(&[("DOGSYNC__NOPE[1]", "1")]),
            )
            .unwrap_err(),
        );
        assert_eq!(problems.len(), 3, "{problems:?}");
        assert!(problems.iter().any(|p| matches!(p,
            ConfigProblem::Mistyped { key, value, .. } if key == "timing.cycle_s" && value == "\"fast\"")));
        assert!(problems.iter().any(|p| matches!(p,
            ConfigProblem::Missing { key, .. } if key == "plausibility.max_speed_step_rpm")));
        assert!(problems.iter().any(|p| matches!(p,
            ConfigProblem::NotAnOverride { name } if name == "DOGSYNC__NOPE[1]")));
    }

    #[test]
    fn units_come_from_the_key_suffix() {
        for (key, unit) in [
            ("timing.cycle_s", Some("s")),
            ("plant.drive_accel_m_s2", Some("m/s²")),
            ("plausibility.max_shaft_speed_rpm", Some("rpm")),
            ("plant.clutch_torque_nm", Some("N·m")),
            ("record.rotate_bytes", Some("bytes")),
            ("j1939.engine_sa", None),
            ("interfaces.vehicle", None),
        ] {
            assert_eq!(unit_of(key), unit, "{key}");
        }
    }

    #[test]
    fn env_var_names() {
        assert_eq!(env_var_name("timing.cycle_s"), "DOGSYNC__TIMING__CYCLE_S");
    }
}
