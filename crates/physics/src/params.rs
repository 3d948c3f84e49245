//! Physics parameters (thesis Tables 6–8 and the 12-gear table) as typed config with units in names.
//!
//! Loaded with the `config` crate from TOML (`config/gearbox.toml`). Every field is required; a missing,
//! unknown or non-physical value is rejected with a message naming the field.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Errors of parameter loading and validation.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// The file could not be read or does not match the schema (missing or unknown field).
    #[error("cannot read parameter file {path}")]
    Load {
        /// The parameter file.
        path: String,
        /// The `config` crate's error, naming the field.
        source: config::ConfigError,
    },
    /// Values are read but non-physical; each problem names its field.
    #[error(
        "invalid parameters in {path}:\n  - {}",
        join_problems(problems, "\n  - ")
    )]
    Invalid {
        /// The parameter file.
        path: String,
        /// One problem per non-physical field.
        problems: Vec<ParamProblem>,
    },
    /// A gear number outside 1..=12.
    #[error("gear {0} is not in the gear table (valid: 1..=12)")]
    UnknownGear(u8),
}

/// One non-physical parameter value: the parameter, its value and the rule it breaks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamProblem {
    /// A value breaks its rule.
    #[error("{name} = {value} {rule}")]
    Value {
        /// The parameter's key path, e.g. `dog.m2_kg` or `gears[2].i_sp`.
        name: String,
        /// Its value (in the parameter's unit).
        value: f64,
        /// The rule it breaks.
        rule: ParamRule,
    },
    /// The gear table has no gears.
    #[error("gears: the gear table is empty")]
    NoGears,
}

/// The rule a parameter value breaks (the second half of a [`ParamProblem::Value`] message).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamRule {
    /// It must be finite and > 0.
    #[error("must be a finite positive number")]
    FinitePositive,
    /// It must be finite and ≥ 0.
    #[error("must be finite and >= 0")]
    FiniteNonNegative,
    /// It must be > 1 (the heat capacity ratio κ).
    #[error("must be > 1")]
    AboveOne,
    /// It must exceed another parameter's value.
    #[error("must exceed {other} = {other_value}")]
    Exceeds {
        /// The other parameter's key path.
        other: &'static str,
        /// The other parameter's value.
        other_value: f64,
    },
    /// It must lie in the open interval (0, 1).
    #[error("must be in (0, 1)")]
    InOpenUnit,
    /// It must be below π/2 (an angle, rad).
    #[error("must be below pi/2")]
    BelowHalfPi,
    /// It must be below the tooth pitch 2π/z_teeth (rad).
    #[error("must be below the tooth pitch 2*pi/z_teeth")]
    BelowToothPitch,
    /// A gear row's number must be its position in the table (1-based).
    #[error("must be {want} (gears numbered 1.. in order)")]
    GearNumber {
        /// The number the row must have.
        want: usize,
    },
}

/// The problems' messages joined by `sep`.
pub fn join_problems(problems: &[ParamProblem], sep: &str) -> String {
    problems
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(sep)
}

/// Sliding dog and tooth geometry (Table 6).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Dog {
    /// Tooth face chamfer angle α_f (rad).
    pub alpha_f_rad: f64,
    /// Shift actuator force F_act (N).
    pub f_act_n: f64,
    /// Backlash angle Φ (rad).
    pub phi_backlash_rad: f64,
    /// Reduced sliding dog mass m2 (kg).
    pub m2_kg: f64,
    /// Face friction coefficient μ_f.
    pub mu_f: f64,
    /// Face friction radius r_f (m).
    pub r_f_m: f64,
    /// Axial dog speed at face contact v1 (m/s).
    pub v1_m_s: f64,
    /// Number of dog teeth z.
    pub z_teeth: u32,
    /// Face contact damping d_f [N s/m] (eq 35).
    pub d_f_ns_m: f64,
    /// Face contact stiffness k_f [N/m] (eq 35).
    pub k_f_n_m: f64,
    /// Dog free-fly time to face contact, t1 − t0 (s) (eq 32–33).
    pub t_fly_s: f64,
}

/// Inertias of the driveline (Table 7).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Inertia {
    /// Clutch disc J_cl (kg m²).
    pub j_cl_kgm2: f64,
    /// Countershaft J_cs (kg m²).
    pub j_cs_kgm2: f64,
    /// Drive shaft J_ds (kg m²), one of two.
    pub j_ds_kgm2: f64,
    /// Input shaft J_is (kg m²).
    pub j_is_kgm2: f64,
    /// Main shaft J_ms (kg m²).
    pub j_ms_kgm2: f64,
    /// Output shaft J_os (kg m²).
    pub j_os_kgm2: f64,
    /// Propeller shaft J_ps (kg m²).
    pub j_ps_kgm2: f64,
    /// Wheel J_wh (kg m²), one of two.
    pub j_wh_kgm2: f64,
    /// Output side inertia on the test bench, J2 (kg m²).
    pub j2_bench_kgm2: f64,
    /// Vehicle mass m_veh (kg).
    pub m_veh_kg: f64,
    /// Wheel radius r_wh (m).
    pub r_wh_m: f64,
    /// Final drive ratio i_fd.
    pub i_fd: f64,
}

/// Brake chamber pneumatics (Table 8).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Pneumatics {
    /// Adiabatic exponent κ of air.
    pub kappa: f64,
    /// Ambient pressure p_amb [Pa, absolute].
    pub p_amb_pa: f64,
    /// Supply pressure p_sup [Pa, absolute].
    pub p_sup_pa: f64,
    /// Specific gas constant R [J/(kg K)].
    pub r_gas_j_kgk: f64,
    /// Supply temperature T_sup (K).
    pub t_sup_k: f64,
    /// Brake chamber volume V_csb (m³).
    pub v_csb_m3: f64,
    /// Equivalent load orifice cross-section A_load (m²) (eq 41).
    pub a_load_m2: f64,
    /// Equivalent exhaust orifice cross-section A_exh (m²) (eq 42).
    pub a_exh_m2: f64,
}

/// Countershaft friction loss and brake (eq 37, 38).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Losses {
    /// Friction loss constant a (N m) (eq 37).
    pub a_nm: f64,
    /// Friction loss linear coefficient b [N m s/rad] (eq 37).
    pub b_nms_rad: f64,
    /// Brake torque per gauge pressure c_csb [N m/Pa] (eq 38).
    pub c_csb_nm_pa: f64,
}

/// Smoothing of the sign function (eq 58).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Numerics {
    /// Sigmoid flatness σ of sgn(x) ≈ 2/(1+e^(−σx)) − 1.
    pub sigma: f64,
}

/// Settings of the engagement statistics.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Stats {
    /// Confidence level δ of the class intervals, half-width 1/√(4N(1 − δ)).
    pub delta_conf: f64,
}

/// The engine while declutched.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Engine {
    /// Engine low idle speed (rpm).
    pub idle_rpm: f64,
}

/// One forward gear: split × main × range stage ratios.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Gear {
    /// Gear number, 1..=12.
    pub gear: u8,
    /// Split stage ratio i_sp.
    pub i_sp: f64,
    /// Main stage ratio i_ma.
    pub i_ma: f64,
    /// Range stage ratio i_ra.
    pub i_ra: f64,
}

impl Gear {
    /// Total ratio i_sp · i_ma · i_ra.
    pub fn total(&self) -> f64 {
        self.i_sp * self.i_ma * self.i_ra
    }
}

/// Output side of the engagement: the test bench or the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Rig {
    /// The test bench: a fixed output inertia J2 (`inertia.j2_bench_kgm2`).
    Bench,
    /// The vehicle: J2 reduced from the driveline and the vehicle mass.
    Vehicle,
}

/// All physics parameters.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Sliding dog and teeth (Table 6).
    pub dog: Dog,
    /// Driveline inertias (Table 7).
    pub inertia: Inertia,
    /// Brake chamber pneumatics (Table 8).
    pub pneumatics: Pneumatics,
    /// Countershaft losses and brake (eq 37, 38).
    pub losses: Losses,
    /// Sign function smoothing.
    pub numerics: Numerics,
    /// Statistics settings.
    pub stats: Stats,
    /// Engine idle.
    pub engine: Engine,
    /// The 12 forward gears.
    pub gears: Vec<Gear>,
}

/// The repository's default parameter file, embedded so tests and tools work from any directory.
pub const DEFAULT_TOML: &str = include_str!("../../../config/gearbox.toml");

/// The `config` crate reads every top-level key as a path expression: a quoted key such as
/// `"x[183183632]"` made it allocate an array of that length (17.5 GB, abort; found next to the
/// same finding of the `daemon_config` fuzz target). Such a key is refused before, naming it;
/// text that does not parse is left to the `config` crate's own error.
fn plain_top_level_keys(text: &str, origin: &str) -> Result<(), ParamsError> {
    let Ok(table) = toml::from_str::<toml::Table>(text) else {
        return Ok(());
    };
    match table
        .keys()
        .find(|k| k.is_empty() || !k.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'))
    {
        Some(k) => Err(ParamsError::Load {
            path: origin.to_string(),
            source: config::ConfigError::Message(format!(
                "unknown field `{k}`: not a parameter section (letters, digits and '_' only)"
            )),
        }),
        None => Ok(()),
    }
}

impl Params {
    /// Load from a TOML file with the `config` crate and validate.
    pub fn load(path: &Path) -> Result<Self, ParamsError> {
        let name = path.display().to_string();
        if let Ok(text) = std::fs::read_to_string(path) {
            plain_top_level_keys(&text, &name)?;
        }
        let cfg = config::Config::builder()
            .add_source(config::File::from(path).format(config::FileFormat::Toml))
            .build()
            .map_err(|e| ParamsError::Load {
                path: name.clone(),
                source: e,
            })?;
        Self::from_config(cfg, &name)
    }

    /// Parse from TOML text (used for the embedded defaults and tests) and validate.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ParamsError> {
        plain_top_level_keys(text, origin)?;
        let cfg = config::Config::builder()
            .add_source(config::File::from_str(text, config::FileFormat::Toml))
            .build()
            .map_err(|e| ParamsError::Load {
                path: origin.to_string(),
                source: e,
            })?;
        Self::from_config(cfg, origin)
    }

    fn from_config(cfg: config::Config, origin: &str) -> Result<Self, ParamsError> {
        let p: Params = cfg.try_deserialize().map_err(|e| ParamsError::Load {
            path: origin.to_string(),
            source: e,
        })?;
        let problems = p.problems();
        if problems.is_empty() {
            Ok(p)
        } else {
            Err(ParamsError::Invalid {
                path: origin.to_string(),
                problems,
            })
        }
    }

    /// The thesis parameters (the embedded `config/gearbox.toml`).
    pub fn thesis() -> Self {
        Self::from_toml_str(DEFAULT_TOML, "config/gearbox.toml (embedded)")
            .expect("embedded default parameters are valid")
    }

    /// Every problem with the values, each naming its field. Empty when the parameters are physical.
    pub fn problems(&self) -> Vec<ParamProblem> {
        let mut v = Vec::new();
        let bad = |name: &str, value: f64, rule: ParamRule| ParamProblem::Value {
            name: name.to_string(),
            value,
            rule,
        };
        let mut pos = |name: &str, x: f64| {
            if !(x.is_finite() && x > 0.0) {
                v.push(bad(name, x, ParamRule::FinitePositive));
            }
        };
        let d = &self.dog;
        pos("dog.alpha_f_rad", d.alpha_f_rad);
        pos("dog.f_act_n", d.f_act_n);
        pos("dog.phi_backlash_rad", d.phi_backlash_rad);
        pos("dog.m2_kg", d.m2_kg);
        pos("dog.mu_f", d.mu_f);
        pos("dog.r_f_m", d.r_f_m);
        pos("dog.v1_m_s", d.v1_m_s);
        pos("dog.z_teeth", d.z_teeth as f64);
        pos("dog.d_f_ns_m", d.d_f_ns_m);
        pos("dog.k_f_n_m", d.k_f_n_m);
        pos("dog.t_fly_s", d.t_fly_s);
        let i = &self.inertia;
        pos("inertia.j_cl_kgm2", i.j_cl_kgm2);
        pos("inertia.j_cs_kgm2", i.j_cs_kgm2);
        pos("inertia.j_ds_kgm2", i.j_ds_kgm2);
        pos("inertia.j_is_kgm2", i.j_is_kgm2);
        pos("inertia.j_ms_kgm2", i.j_ms_kgm2);
        pos("inertia.j_os_kgm2", i.j_os_kgm2);
        pos("inertia.j_ps_kgm2", i.j_ps_kgm2);
        pos("inertia.j_wh_kgm2", i.j_wh_kgm2);
        pos("inertia.j2_bench_kgm2", i.j2_bench_kgm2);
        pos("inertia.m_veh_kg", i.m_veh_kg);
        pos("inertia.r_wh_m", i.r_wh_m);
        pos("inertia.i_fd", i.i_fd);
        let p = &self.pneumatics;
        pos("pneumatics.kappa", p.kappa);
        pos("pneumatics.p_amb_pa", p.p_amb_pa);
        pos("pneumatics.p_sup_pa", p.p_sup_pa);
        pos("pneumatics.r_gas_j_kgk", p.r_gas_j_kgk);
        pos("pneumatics.t_sup_k", p.t_sup_k);
        pos("pneumatics.v_csb_m3", p.v_csb_m3);
        pos("pneumatics.a_load_m2", p.a_load_m2);
        pos("pneumatics.a_exh_m2", p.a_exh_m2);
        let l = &self.losses;
        pos("losses.c_csb_nm_pa", l.c_csb_nm_pa);
        pos("numerics.sigma", self.numerics.sigma);
        pos("engine.idle_rpm", self.engine.idle_rpm);
        if !(l.a_nm.is_finite() && l.a_nm >= 0.0) {
            v.push(bad("losses.a_nm", l.a_nm, ParamRule::FiniteNonNegative));
        }
        if !(l.b_nms_rad.is_finite() && l.b_nms_rad >= 0.0) {
            v.push(bad(
                "losses.b_nms_rad",
                l.b_nms_rad,
                ParamRule::FiniteNonNegative,
            ));
        }
        if p.kappa.is_finite() && p.kappa <= 1.0 {
            v.push(bad("pneumatics.kappa", p.kappa, ParamRule::AboveOne));
        }
        if p.p_sup_pa <= p.p_amb_pa {
            v.push(bad(
                "pneumatics.p_sup_pa",
                p.p_sup_pa,
                ParamRule::Exceeds {
                    other: "pneumatics.p_amb_pa",
                    other_value: p.p_amb_pa,
                },
            ));
        }
        if !(self.stats.delta_conf > 0.0 && self.stats.delta_conf < 1.0) {
            v.push(bad(
                "stats.delta_conf",
                self.stats.delta_conf,
                ParamRule::InOpenUnit,
            ));
        }
        if d.alpha_f_rad >= std::f64::consts::FRAC_PI_2 {
            v.push(bad(
                "dog.alpha_f_rad",
                d.alpha_f_rad,
                ParamRule::BelowHalfPi,
            ));
        }
        if d.z_teeth > 0 && d.phi_backlash_rad >= 2.0 * std::f64::consts::PI / d.z_teeth as f64 {
            v.push(bad(
                "dog.phi_backlash_rad",
                d.phi_backlash_rad,
                ParamRule::BelowToothPitch,
            ));
        }
        if self.gears.is_empty() {
            v.push(ParamProblem::NoGears);
        }
        for (k, g) in self.gears.iter().enumerate() {
            if g.gear as usize != k + 1 {
                v.push(bad(
                    &format!("gears[{k}].gear"),
                    g.gear as f64,
                    ParamRule::GearNumber { want: k + 1 },
                ));
            }
            for (n, x) in [("i_sp", g.i_sp), ("i_ma", g.i_ma), ("i_ra", g.i_ra)] {
                if !(x.is_finite() && x > 0.0) {
                    v.push(bad(
                        &format!("gears[{k}].{n}"),
                        x,
                        ParamRule::FinitePositive,
                    ));
                }
            }
        }
        v
    }

    /// Stage ratios of a gear (1-based).
    pub fn gear(&self, gear: u8) -> Result<Gear, ParamsError> {
        self.gears
            .iter()
            .copied()
            .find(|g| g.gear == gear)
            .ok_or(ParamsError::UnknownGear(gear))
    }

    /// Input-side inertia reduced to the gear wheel, main clutch open:
    /// J1 = (J_cl + J_is)(i_sp i_ma)² + J_cs i_ma².
    pub fn j1(&self, g: &Gear) -> f64 {
        let i = &self.inertia;
        (i.j_cl_kgm2 + i.j_is_kgm2) * (g.i_sp * g.i_ma).powi(2) + i.j_cs_kgm2 * g.i_ma.powi(2)
    }

    /// Output-side inertia: bench J2, or the vehicle
    /// J2 = J_ms + (J_os + J_ps)/i_ra² + (2J_ds + 2J_wh + m_veh r_wh²)/(i_ra i_fd)².
    /// (The thesis' published script writes `m_veh*r_wh`, not squared: dimensionally wrong.)
    pub fn j2(&self, g: &Gear, rig: Rig) -> f64 {
        let i = &self.inertia;
        match rig {
            Rig::Bench => i.j2_bench_kgm2,
            Rig::Vehicle => {
                i.j_ms_kgm2
                    + (i.j_os_kgm2 + i.j_ps_kgm2) / g.i_ra.powi(2)
                    + (2.0 * i.j_ds_kgm2 + 2.0 * i.j_wh_kgm2 + i.m_veh_kg * i.r_wh_m.powi(2))
                        / (g.i_ra * i.i_fd).powi(2)
            }
        }
    }

    /// Countershaft-reduced input inertia for identification: J_cs,red = J_cs + (J_cl + J_is) i_sp².
    pub fn j_cs_red(&self, g: &Gear) -> f64 {
        let i = &self.inertia;
        i.j_cs_kgm2 + (i.j_cl_kgm2 + i.j_is_kgm2) * g.i_sp.powi(2)
    }

    /// Face friction factor per unit axial force (36): μ_f r_f / sin α_f  [N m / N].
    pub fn face_friction_arm(&self) -> f64 {
        self.dog.mu_f * self.dog.r_f_m / self.dog.alpha_f_rad.sin()
    }

    /// K = μ_f r_f / sin α_f · (J1 + J2)/(J1 J2): mismatch deceleration per unit axial force (12, 17).
    pub fn k_factor(&self, g: &Gear, rig: Rig) -> f64 {
        let (j1, j2) = (self.j1(g), self.j2(g, rig));
        self.face_friction_arm() * (j1 + j2) / (j1 * j2)
    }

    /// Tooth pitch 2π/z.
    pub fn pitch_rad(&self) -> f64 {
        2.0 * std::f64::consts::PI / self.dog.z_teeth as f64
    }

    /// Engine low idle in rad/s.
    pub fn idle_rad_s(&self) -> f64 {
        self.engine.idle_rpm * std::f64::consts::PI / 30.0
    }

    /// Stable 64-bit FNV-1a hash of the canonical JSON form, for stamping generated look-up tables.
    pub fn hash_hex(&self) -> String {
        let s = serde_json::to_string(self).expect("params serialize");
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in s.as_bytes() {
            h ^= *b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{h:016x}")
    }
}

/// rpm → rad/s.
pub fn rpm_to_rad_s(rpm: f64) -> f64 {
    rpm * std::f64::consts::PI / 30.0
}

/// rad/s → rpm.
pub fn rad_s_to_rpm(w: f64) -> f64 {
    w * 30.0 / std::f64::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_inertias() {
        let p = Params::thesis();
        let j1: Vec<f64> = [1u8, 3, 5]
            .iter()
            .map(|&g| p.j1(&p.gear(g).unwrap()))
            .collect();
        assert!((j1[0] - 2.4253).abs() < 1e-3, "{j1:?}");
        assert!((j1[1] - 0.8826).abs() < 1e-3, "{j1:?}");
        assert!((j1[2] - 0.3327).abs() < 1e-3, "{j1:?}");
        let j2v = p.j2(&p.gear(1).unwrap(), Rig::Vehicle);
        assert!((j2v - 8.68).abs() < 0.01, "{j2v}");
        assert_eq!(p.j2(&p.gear(1).unwrap(), Rig::Bench), 0.4);
        assert!((p.gear(12).unwrap().total() - 0.78).abs() < 0.005);
    }

    #[test]
    fn rejects_nonphysical_values_naming_the_field() {
        let bad = DEFAULT_TOML
            .replace("j_cs_kgm2 = 0.1936", "j_cs_kgm2 = -0.1936")
            .replace("p_sup_pa = 9.0e5", "p_sup_pa = 1.0e5");
        let err = Params::from_toml_str(&bad, "test").unwrap_err().to_string();
        assert!(err.contains("inertia.j_cs_kgm2"), "{err}");
        assert!(err.contains("pneumatics.p_sup_pa"), "{err}");
    }

    #[test]
    fn each_problem_names_the_parameter_its_value_and_the_rule() {
        let mut p = Params::thesis();
        p.inertia.j_cs_kgm2 = -0.5;
        p.losses.a_nm = -1.0;
        p.pneumatics.kappa = 0.9;
        p.pneumatics.p_sup_pa = 5.0e4;
        p.stats.delta_conf = 1.5;
        p.dog.alpha_f_rad = 2.0;
        p.gears[1].gear = 7;
        p.gears[2].i_ra = 0.0;
        let got = p.problems();
        let amb = p.pneumatics.p_amb_pa;
        let value = |name: &str, value: f64, rule: ParamRule| ParamProblem::Value {
            name: name.into(),
            value,
            rule,
        };
        assert_eq!(
            got,
            vec![
                value("inertia.j_cs_kgm2", -0.5, ParamRule::FinitePositive),
                value("losses.a_nm", -1.0, ParamRule::FiniteNonNegative),
                value("pneumatics.kappa", 0.9, ParamRule::AboveOne),
                value(
                    "pneumatics.p_sup_pa",
                    5.0e4,
                    ParamRule::Exceeds {
                        other: "pneumatics.p_amb_pa",
                        other_value: amb,
                    },
                ),
                value("stats.delta_conf", 1.5, ParamRule::InOpenUnit),
                value("dog.alpha_f_rad", 2.0, ParamRule::BelowHalfPi),
                value("gears[1].gear", 7.0, ParamRule::GearNumber { want: 2 }),
                value("gears[2].i_ra", 0.0, ParamRule::FinitePositive),
            ]
        );
        let text: Vec<String> = got.iter().map(ToString::to_string).collect();
        assert_eq!(
            text,
            [
                "inertia.j_cs_kgm2 = -0.5 must be a finite positive number".to_string(),
                "losses.a_nm = -1 must be finite and >= 0".into(),
                "pneumatics.kappa = 0.9 must be > 1".into(),
                format!("pneumatics.p_sup_pa = 50000 must exceed pneumatics.p_amb_pa = {amb}"),
                "stats.delta_conf = 1.5 must be in (0, 1)".into(),
                "dog.alpha_f_rad = 2 must be below pi/2".into(),
                "gears[1].gear = 7 must be 2 (gears numbered 1.. in order)".into(),
                "gears[2].i_ra = 0 must be a finite positive number".into(),
            ]
        );
        let err = Params::from_toml_str(&toml::to_string(&p).unwrap(), "p.toml").unwrap_err();
        assert_eq!(
            err.to_string(),
            format!("invalid parameters in p.toml:\n  - {}", text.join("\n  - "))
        );
        p.gears.clear();
        assert!(p.problems().contains(&ParamProblem::NoGears));
        assert!(p
            .problems()
            .iter()
            .any(|q| q.to_string() == "gears: the gear table is empty"));
    }

    #[test]
    fn rejects_missing_and_unknown_fields() {
        let missing = DEFAULT_TOML.replace("v_csb_m3 = 0.012", "");
        let err = dogsync_base::error::Chain(&Params::from_toml_str(&missing, "test").unwrap_err())
            .to_string();
        assert!(err.contains("v_csb_m3"), "{err}");
        let unknown = DEFAULT_TOML.replace("v_csb_m3 = 0.012", "v_csb_m3 = 0.012\nv_csb_l = 12");
        let err = dogsync_base::error::Chain(&Params::from_toml_str(&unknown, "test").unwrap_err())
            .to_string();
        assert!(err.contains("v_csb_l"), "{err}");
    }

    #[test]
    fn unknown_gear_is_an_error() {
        assert!(Params::thesis().gear(13).is_err());
    }
}
