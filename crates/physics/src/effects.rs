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
        /// The rejected value (Pa).
        value: f64,
    },
}

/// Valve dead times per direction.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ValveDeadTime {
    /// Delay of a switch to load (s).
    pub load_s: f64,
    /// Delay of a switch to exhaust (s).
    pub exhaust_s: f64,
}
/// A pressure offset.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DpPa {
    /// The offset (Pa).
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
    /// The time constant (s).
    pub tau_s: f64,
}
/// A chamber leak.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Leak {
    /// Leak cross-section (m²).
    pub area_m2: f64,
}
/// A constant load torque.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Torque {
    /// The torque (N m).
    pub torque_nm: f64,
}

/// A countershaft torque ripple.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Ripple {
    /// Ripple amplitude (N m).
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

/// The range a hidden effect's parameter must be in.
#[derive(Debug, Clone, Copy)]
enum Range {
    /// Finite and non-negative.
    NonNegative,
    /// Finite with a magnitude below 4e5 Pa.
    SupplyOffset,
}

/// One switched-on effect's parameters to check: the effect's key, (parameter key, value) pairs,
/// and their range.
type Checked = (&'static str, Option<Vec<(&'static str, f64)>>, Range);

impl HiddenEffects {
    /// Every effect's parameters with their ranges, in the order they are checked (the supply
    /// offset last); `None` for an effect that is off.
    #[rustfmt::skip]
    fn checked(&self) -> [Checked; 10] {
        use Range::{NonNegative as Nn, SupplyOffset};
        let e = self;
        let one = |name: &'static str, value: f64| vec![(name, value)];
        let tau = |x: &Tau| one("tau_s", x.tau_s);
        [
            ("valve_dead_time", e.valve_dead_time.as_ref().map(|x| vec![("load_s", x.load_s), ("exhaust_s", x.exhaust_s)]), Nn),
            ("spring_preload", e.spring_preload.as_ref().map(|x| one("dp_pa", x.dp_pa)), Nn),
            ("quadratic_drag", e.quadratic_drag.as_ref().map(|x| one("c_nms2", x.c_nms2)), Nn),
            ("pressure_sensor_lag", e.pressure_sensor_lag.as_ref().map(tau), Nn),
            ("speed_sensor_lag", e.speed_sensor_lag.as_ref().map(tau), Nn),
            ("chamber_leak", e.chamber_leak.as_ref().map(|x| one("area_m2", x.area_m2)), Nn),
            ("thermal_chamber", e.thermal_chamber.as_ref().map(tau), Nn),
            ("output_shaft_load", e.output_shaft_load.as_ref().map(|x| one("torque_nm", x.torque_nm)), Nn),
            ("countershaft_ripple", e.countershaft_ripple.as_ref().map(|x| vec![("amplitude_nm", x.amplitude_nm), ("per_rev", x.per_rev)]), Nn),
            ("supply_pressure_offset", e.supply_pressure_offset.as_ref().map(|x| one("dp_pa", x.dp_pa)), SupplyOffset),
        ]
    }

    /// Check every switched-on effect; `prefix` names the table in messages (e.g. "effects").
    pub fn validate(&self, prefix: &str) -> Result<(), EffectError> {
        for (effect, params, range) in self.checked() {
            for (name, value) in params.into_iter().flatten() {
                let key = || format!("{prefix}.{effect}.{name}");
                match range {
                    Range::NonNegative if !(value.is_finite() && value >= 0.0) => {
                        return Err(EffectError::Negative { key: key(), value });
                    }
                    Range::SupplyOffset if !(value.is_finite() && value.abs() < 4e5) => {
                        return Err(EffectError::SupplyOffset { key: key(), value });
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }

    /// Whether any effect is switched on.
    pub fn any(&self) -> bool {
        *self != HiddenEffects::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_on() -> HiddenEffects {
        HiddenEffects {
            valve_dead_time: Some(ValveDeadTime {
                load_s: 0.01,
                exhaust_s: 0.02,
            }),
            spring_preload: Some(DpPa { dp_pa: 1e4 }),
            quadratic_drag: Some(QuadraticDrag { c_nms2: 1e-4 }),
            pressure_sensor_lag: Some(Tau { tau_s: 0.005 }),
            speed_sensor_lag: Some(Tau { tau_s: 0.004 }),
            chamber_leak: Some(Leak { area_m2: 1e-7 }),
            supply_pressure_offset: Some(DpPa { dp_pa: -2e4 }),
            thermal_chamber: Some(Tau { tau_s: 0.3 }),
            output_shaft_load: Some(Torque { torque_nm: 5.0 }),
            countershaft_ripple: Some(Ripple {
                amplitude_nm: 0.5,
                per_rev: 2.0,
            }),
        }
    }

    #[test]
    fn every_parameter_out_of_range_is_named() {
        assert_eq!(all_on().validate("effects"), Ok(()));
        assert_eq!(HiddenEffects::default().validate("effects"), Ok(()));
        let cases: [(fn(&mut HiddenEffects, f64), &str); 11] = [
            (
                |e, v| e.valve_dead_time.as_mut().unwrap().load_s = v,
                "valve_dead_time.load_s",
            ),
            (
                |e, v| e.valve_dead_time.as_mut().unwrap().exhaust_s = v,
                "valve_dead_time.exhaust_s",
            ),
            (
                |e, v| e.spring_preload.as_mut().unwrap().dp_pa = v,
                "spring_preload.dp_pa",
            ),
            (
                |e, v| e.quadratic_drag.as_mut().unwrap().c_nms2 = v,
                "quadratic_drag.c_nms2",
            ),
            (
                |e, v| e.pressure_sensor_lag.as_mut().unwrap().tau_s = v,
                "pressure_sensor_lag.tau_s",
            ),
            (
                |e, v| e.speed_sensor_lag.as_mut().unwrap().tau_s = v,
                "speed_sensor_lag.tau_s",
            ),
            (
                |e, v| e.chamber_leak.as_mut().unwrap().area_m2 = v,
                "chamber_leak.area_m2",
            ),
            (
                |e, v| e.thermal_chamber.as_mut().unwrap().tau_s = v,
                "thermal_chamber.tau_s",
            ),
            (
                |e, v| e.output_shaft_load.as_mut().unwrap().torque_nm = v,
                "output_shaft_load.torque_nm",
            ),
            (
                |e, v| e.countershaft_ripple.as_mut().unwrap().amplitude_nm = v,
                "countershaft_ripple.amplitude_nm",
            ),
            (
                |e, v| e.countershaft_ripple.as_mut().unwrap().per_rev = v,
                "countershaft_ripple.per_rev",
            ),
        ];
        for (set, key) in cases {
            let mut e = all_on();
            set(&mut e, -1.0);
            assert_eq!(
                e.validate("plant.effects").unwrap_err().to_string(),
                format!("plant.effects.{key} = -1 must be finite and >= 0")
            );
            set(&mut e, f64::NAN);
            assert!(
                matches!(e.validate("x"), Err(EffectError::Negative { .. })),
                "{key}"
            );
        }
        let mut e = all_on();
        e.supply_pressure_offset.as_mut().unwrap().dp_pa = 5e5;
        assert_eq!(
            e.validate("effects").unwrap_err().to_string(),
            "effects.supply_pressure_offset.dp_pa = 500000 must be finite with |dp| < 4e5"
        );
        // the non-negative parameters are checked before the supply offset
        e.thermal_chamber.as_mut().unwrap().tau_s = -2.0;
        assert_eq!(
            e.validate("effects").unwrap_err().to_string(),
            "effects.thermal_chamber.tau_s = -2 must be finite and >= 0"
        );
    }
}
