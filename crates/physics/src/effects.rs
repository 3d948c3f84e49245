//! The hidden effects of a parameter file's `[effects]` table: physical extensions of the thesis
//! model (valve dead time, spring preload, quadratic drag, sensor lags, chamber leak, supply offset,
//! thermal chamber, output shaft load, countershaft ripple), each absent = off. The plant simulates
//! them, the diagnosis names and fits them; both read this one schema.

use serde::{Deserialize, Serialize};

/// A switched-on hidden effect with a parameter out of its range; `key` is the parameter's dotted
/// path (its unit the key's suffix).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EffectError {
    /// A parameter that must be finite and non-negative is not.
    #[error("{key} = {value} must be finite and >= 0")]
    Negative {
        /// The parameter's dotted path.
        key: String,
        /// The rejected value.
        value: f64,
    },
    /// The supply pressure offset is not finite or not below 4e5 Pa in magnitude.
    #[error("{key} = {value} must be finite with |dp| < 4e5")]
    SupplyOffset {
        /// The parameter's dotted path.
        key: String,
        /// The rejected value \[Pa\].
        value: f64,
    },
}

/// Valve dead times per direction.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ValveDeadTime {
    /// Delay of a switch to load \[s\].
    pub load_s: f64,
    /// Delay of a switch to exhaust \[s\].
    pub exhaust_s: f64,
}
/// A pressure offset.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DpPa {
    /// The offset \[Pa\].
    pub dp_pa: f64,
}
/// A quadratic drag on the countershaft.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct QuadraticDrag {
    /// Drag torque per squared speed [N m s²/rad²].
    pub c_nms2: f64,
}
/// A first-order time constant.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Tau {
    /// The time constant \[s\].
    pub tau_s: f64,
}
/// A chamber leak.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Leak {
    /// Leak cross-section \[m²\].
    pub area_m2: f64,
}
/// A constant load torque.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Torque {
    /// The torque [N m].
    pub torque_nm: f64,
}

/// A countershaft torque ripple.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Ripple {
    /// Ripple amplitude [N m].
    pub amplitude_nm: f64,
    /// Ripple periods per countershaft revolution.
    pub per_rev: f64,
}

/// The hidden effects (each absent = off).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HiddenEffects {
    /// The valve follows the command after a delay (per direction).
    pub valve_dead_time: Option<ValveDeadTime>,
    /// T_csb = c_csb · max(p − p_amb − dp, 0).
    pub spring_preload: Option<DpPa>,
    /// T_loss = a + b ω_cs + c ω_cs².
    pub quadratic_drag: Option<QuadraticDrag>,
    /// Measured pressure first-order behind the true one.
    pub pressure_sensor_lag: Option<Tau>,
    /// Measured speeds first-order behind the true ones.
    pub speed_sensor_lag: Option<Tau>,
    /// Orifice from chamber to ambient, exhaust flow law.
    pub chamber_leak: Option<Leak>,
    /// Supply pressure differs from p_sup.
    pub supply_pressure_offset: Option<DpPa>,
    /// Energy balance of the chamber gas with wall heat exchange time constant.
    pub thermal_chamber: Option<Tau>,
    /// Torque decelerating the turning output shaft.
    pub output_shaft_load: Option<Torque>,
    /// Countershaft torque varying with its angle, A·sin(n θ_cs) (eccentric gear, bearing damage). Not in
    /// the diagnosis library on purpose: recordings with it must come out `unexplained`.
    pub countershaft_ripple: Option<Ripple>,
}

impl HiddenEffects {
    /// Check every switched-on effect; `prefix` names the table in messages (e.g. "effects").
    pub fn validate(&self, prefix: &str) -> Result<(), EffectError> {
        let e = self;
        let mut nonneg: Vec<(String, f64)> = Vec::new();
        if let Some(x) = &e.valve_dead_time {
            nonneg.push((format!("{prefix}.valve_dead_time.load_s"), x.load_s));
            nonneg.push((format!("{prefix}.valve_dead_time.exhaust_s"), x.exhaust_s));
        }
        if let Some(x) = &e.spring_preload {
            nonneg.push((format!("{prefix}.spring_preload.dp_pa"), x.dp_pa));
        }
        if let Some(x) = &e.quadratic_drag {
            nonneg.push((format!("{prefix}.quadratic_drag.c_nms2"), x.c_nms2));
        }
        if let Some(x) = &e.pressure_sensor_lag {
            nonneg.push((format!("{prefix}.pressure_sensor_lag.tau_s"), x.tau_s));
        }
        if let Some(x) = &e.speed_sensor_lag {
            nonneg.push((format!("{prefix}.speed_sensor_lag.tau_s"), x.tau_s));
        }
        if let Some(x) = &e.chamber_leak {
            nonneg.push((format!("{prefix}.chamber_leak.area_m2"), x.area_m2));
        }
        if let Some(x) = &e.thermal_chamber {
            nonneg.push((format!("{prefix}.thermal_chamber.tau_s"), x.tau_s));
        }
        if let Some(x) = &e.output_shaft_load {
            nonneg.push((format!("{prefix}.output_shaft_load.torque_nm"), x.torque_nm));
        }
        if let Some(x) = &e.countershaft_ripple {
            nonneg.push((
                format!("{prefix}.countershaft_ripple.amplitude_nm"),
                x.amplitude_nm,
            ));
            nonneg.push((format!("{prefix}.countershaft_ripple.per_rev"), x.per_rev));
        }
        for (key, value) in nonneg {
            if !(value.is_finite() && value >= 0.0) {
                return Err(EffectError::Negative { key, value });
            }
        }
        if let Some(x) = &e.supply_pressure_offset {
            if !(x.dp_pa.is_finite() && x.dp_pa.abs() < 4e5) {
                return Err(EffectError::SupplyOffset {
                    key: format!("{prefix}.supply_pressure_offset.dp_pa"),
                    value: x.dp_pa,
                });
            }
        }
        Ok(())
    }

    /// Whether any effect is switched on.
    pub fn any(&self) -> bool {
        *self != HiddenEffects::default()
    }
}
