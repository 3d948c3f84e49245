//! Gearbox parameter files: the physics parameters (config/gearbox.toml) with an optional `[effects]`
//! table in the plant's schema (`dogsync_plant::bench::HiddenEffects`), as `dogsync diagnose
//! --write-params` writes them. The table is split off here, so `dogsync_physics::params::Params` knows
//! nothing of the plant: the rest is parsed and validated by `Params` itself (unknown keys refused).
//!
//! What each consumer takes: the plant everything (`PlantConfig::effects`); the curve generation and the
//! synchronizer only the parameters, with an `[effects]` supply pressure offset folded into
//! `pneumatics.p_sup_pa` ([`GearboxFile::curve_params`]) — every other effect is physics the numerical
//! model does not have yet ([`GearboxFile::not_taken_in`]).

use dogsync_physics::params::{join_problems, ParamProblem, Params, ParamsError};
use dogsync_plant::bench::HiddenEffects;
use std::path::Path;

/// Errors of reading a gearbox parameter file.
#[derive(Debug, thiserror::Error)]
pub enum GearboxFileError {
    /// The file cannot be read.
    #[error("cannot read parameter file {path}")]
    Read {
        /// The file, as given.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not TOML.
    #[error("parameter file {path} is not TOML")]
    Toml {
        /// The file, as given.
        path: String,
        /// The TOML parser's message.
        source: toml::de::Error,
    },
    /// The `[effects]` table is not in the plant's schema.
    #[error("parameter file {path}: [effects]")]
    Effects {
        /// The file, as given.
        path: String,
        /// The schema error.
        source: toml::de::Error,
    },
    /// An effect is out of its range.
    #[error("parameter file {path}: {why}")]
    InvalidEffect {
        /// The file, as given.
        path: String,
        /// Which effect, and why.
        why: dogsync_plant::bench::EffectError,
    },
    /// The parameters without `[effects]` cannot be written back to TOML for `Params` to parse.
    #[error("parameter file {path}: cannot re-read the parameters: {reason}")]
    Reread {
        /// The file, as given.
        path: String,
        /// The TOML writer's message.
        reason: toml::ser::Error,
    },
    /// The effects make the parameters leave their valid ranges (`problems` of the curve parameters).
    #[error(
        "parameter file {path}: with effects.supply_pressure_offset the supply is not physical: {}",
        join_problems(problems, "; ")
    )]
    Unphysical {
        /// The file, as given.
        path: String,
        /// The parameters out of range, one problem each.
        problems: Vec<ParamProblem>,
    },
    /// The parameters themselves are invalid.
    #[error(transparent)]
    Params(#[from] ParamsError),
}

/// The ids of the plant's effects, in the order of [`HiddenEffects`].
pub fn effect_ids(e: &HiddenEffects) -> Vec<&'static str> {
    let on = [
        ("valve_dead_time", e.valve_dead_time.is_some()),
        ("spring_preload", e.spring_preload.is_some()),
        ("quadratic_drag", e.quadratic_drag.is_some()),
        ("pressure_sensor_lag", e.pressure_sensor_lag.is_some()),
        ("speed_sensor_lag", e.speed_sensor_lag.is_some()),
        ("chamber_leak", e.chamber_leak.is_some()),
        ("supply_pressure_offset", e.supply_pressure_offset.is_some()),
        ("thermal_chamber", e.thermal_chamber.is_some()),
        ("output_shaft_load", e.output_shaft_load.is_some()),
        ("countershaft_ripple", e.countershaft_ripple.is_some()),
    ];
    on.iter().filter(|x| x.1).map(|x| x.0).collect()
}

/// A parameter file: its physics parameters as written and its effects.
#[derive(Debug, Clone, PartialEq)]
pub struct GearboxFile {
    /// The parameters as written (a diagnosed supply offset is already in `p_sup_pa`).
    pub params: Params,
    /// The `[effects]` table (all off when the file has none).
    pub effects: HiddenEffects,
    /// Where it was read from (for messages).
    pub origin: String,
}

impl GearboxFile {
    /// Read and check a file.
    pub fn load(path: &Path) -> Result<Self, GearboxFileError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| GearboxFileError::Read {
            path: origin.clone(),
            source: e,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parse and check file text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, GearboxFileError> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| GearboxFileError::Toml {
            path: origin.into(),
            source: e,
        })?;
        let effects = match table.remove("effects") {
            None => HiddenEffects::default(),
            Some(v) => {
                let e: HiddenEffects = v.try_into().map_err(|e| GearboxFileError::Effects {
                    path: origin.into(),
                    source: e,
                })?;
                e.validate("effects")
                    .map_err(|why| GearboxFileError::InvalidEffect {
                        path: origin.into(),
                        why,
                    })?;
                e
            }
        };
        // the rest is a plain parameter file: parsed (and every key checked) by Params itself
        let rest = toml::to_string(&table).map_err(|reason| GearboxFileError::Reread {
            path: origin.into(),
            reason,
        })?;
        let params = Params::from_toml_str(&rest, origin)?;
        let f = GearboxFile {
            params,
            effects,
            origin: origin.into(),
        };
        let problems = f.curve_params().problems();
        if !problems.is_empty() {
            return Err(GearboxFileError::Unphysical {
                path: origin.into(),
                problems,
            });
        }
        Ok(f)
    }

    /// The embedded thesis parameters, no effects.
    pub fn thesis() -> Self {
        GearboxFile {
            params: Params::thesis(),
            effects: HiddenEffects::default(),
            origin: "config/gearbox.toml (embedded)".into(),
        }
    }

    /// The parameters the curve generation and the synchronizer use: as written, with an `[effects]`
    /// supply pressure offset folded into `pneumatics.p_sup_pa` (the plant's supply is p_sup + dp).
    pub fn curve_params(&self) -> Params {
        let mut p = self.params.clone();
        if let Some(s) = &self.effects.supply_pressure_offset {
            p.pneumatics.p_sup_pa += s.dp_pa;
        }
        p
    }

    /// The file's effects the curve generation cannot take in (every one but the supply offset).
    pub fn not_taken_in(&self) -> Vec<&'static str> {
        effect_ids(&self.effects)
            .into_iter()
            .filter(|id| *id != "supply_pressure_offset")
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_physics::params::DEFAULT_TOML;

    #[test]
    fn a_plain_parameter_file_reads_as_the_thesis_parameters_without_effects() {
        let f = GearboxFile::from_toml_str(DEFAULT_TOML, "gearbox.toml").unwrap();
        assert_eq!(f.params, Params::thesis());
        assert!(!f.effects.any());
        assert_eq!(f.curve_params(), Params::thesis());
        assert!(f.not_taken_in().is_empty());
    }

    #[test]
    fn the_effects_table_is_split_off_and_the_supply_offset_folds_into_p_sup() {
        let text = format!(
            "{DEFAULT_TOML}\n[effects.valve_dead_time]\nload_s = 0.02\nexhaust_s = 0.01\n\n\
             [effects.supply_pressure_offset]\ndp_pa = -50000.0\n\n[effects.chamber_leak]\narea_m2 = 2e-5\n"
        );
        let f = GearboxFile::from_toml_str(&text, "fitted.toml").unwrap();
        assert_eq!(f.params, Params::thesis());
        let d = f.effects.valve_dead_time.as_ref().unwrap();
        assert_eq!((d.load_s, d.exhaust_s), (0.02, 0.01));
        assert_eq!(f.effects.chamber_leak.as_ref().unwrap().area_m2, 2e-5);
        assert_eq!(
            f.curve_params().pneumatics.p_sup_pa,
            Params::thesis().pneumatics.p_sup_pa - 50000.0
        );
        assert_eq!(f.not_taken_in(), vec!["valve_dead_time", "chamber_leak"]);
    }

    #[test]
    fn unknown_keys_are_refused_naming_the_key_and_the_file() {
        let bad_effect = format!("{DEFAULT_TOML}\n[effects.valve_dead_time]\nload_s = 0.02\nexhaust_s = 0.0\nlaod_ms = 3.0\n");
        let e = dogsync_base::error::Chain(
            &GearboxFile::from_toml_str(&bad_effect, "fitted.toml").unwrap_err(),
        )
        .to_string();
        assert!(e.contains("fitted.toml") && e.contains("laod_ms"), "{e}");
        let bad_switch = format!("{DEFAULT_TOML}\n[effects.valve_deadtime]\nload_s = 0.02\n");
        let e = dogsync_base::error::Chain(
            &GearboxFile::from_toml_str(&bad_switch, "fitted.toml").unwrap_err(),
        )
        .to_string();
        assert!(
            e.contains("fitted.toml") && e.contains("valve_deadtime"),
            "{e}"
        );
        let bad_param = DEFAULT_TOML.replace("[losses]", "[losses]\nd_nm = 1.0");
        assert_ne!(bad_param, DEFAULT_TOML);
        let e = dogsync_base::error::Chain(
            &GearboxFile::from_toml_str(&bad_param, "fitted.toml").unwrap_err(),
        )
        .to_string();
        assert!(e.contains("fitted.toml") && e.contains("d_nm"), "{e}");
        let negative = format!("{DEFAULT_TOML}\n[effects.chamber_leak]\narea_m2 = -1e-5\n");
        let e = dogsync_base::error::Chain(
            &GearboxFile::from_toml_str(&negative, "fitted.toml").unwrap_err(),
        )
        .to_string();
        assert!(
            e.contains("fitted.toml") && e.contains("effects.chamber_leak.area_m2"),
            "{e}"
        );
        let e = dogsync_base::error::Chain(
            &GearboxFile::from_toml_str("[dog\n", "broken.toml").unwrap_err(),
        )
        .to_string();
        assert!(e.contains("broken.toml"), "{e}");
    }
}
