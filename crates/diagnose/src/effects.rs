//! The candidate library: each effect is a physical extension of the thesis model with named parameters,
//! mapped onto fields of [`ModelParams`]. The nominal parameters it trades off against are refitted with it.

use super::simulate::ModelParams;
use dogsync_physics::effects::{
    DpPa, HiddenEffects, Leak, QuadraticDrag, Tau, Torque, ValveDeadTime,
};
use serde::Serialize;

/// A fitted quantity of the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Field {
    /// Friction loss constant a (N m).
    A,
    /// Friction loss linear coefficient b [N m s/rad].
    B,
    /// Brake torque constant c_csb [N m/Pa].
    CCsb,
    /// Equivalent load cross-section A_load (m²).
    ALoad,
    /// Equivalent exhaust cross-section A_exh (m²).
    AExh,
    /// Valve dead time on switching to load (s).
    DeadLoad,
    /// Valve dead time on switching to exhaust (s).
    DeadExh,
    /// Brake preload: gauge pressure below which the brake gives no torque (Pa).
    PreloadDp,
    /// Quadratic drag coefficient on the countershaft [N m s²/rad²].
    QuadC,
    /// Pressure sensor lag time constant (s).
    TauP,
    /// Speed sensor lag time constant (s).
    TauW,
    /// Chamber leak cross-section (m²).
    LeakArea,
    /// Supply pressure offset (Pa).
    SupDp,
    /// Chamber wall heat-exchange time constant (s).
    ThermalTau,
    /// Load torque on the output shaft (N m).
    OutTorque,
    /// Relative drift of a over the recording.
    DriftA,
    /// Relative drift of c_csb over the recording.
    DriftC,
}

impl Field {
    /// This field's value in `m`.
    pub fn get(&self, m: &ModelParams) -> f64 {
        match self {
            Field::A => m.a,
            Field::B => m.b,
            Field::CCsb => m.c_csb,
            Field::ALoad => m.a_load,
            Field::AExh => m.a_exh,
            Field::DeadLoad => m.dead_load_s,
            Field::DeadExh => m.dead_exh_s,
            Field::PreloadDp => m.preload_dp_pa,
            Field::QuadC => m.quad_c_nms2,
            Field::TauP => m.tau_p_s,
            Field::TauW => m.tau_w_s,
            Field::LeakArea => m.leak_area_m2,
            Field::SupDp => m.sup_dp_pa,
            Field::ThermalTau => m.thermal_tau_s,
            Field::OutTorque => m.out_torque_nm,
            Field::DriftA => m.drift_a,
            Field::DriftC => m.drift_c,
        }
    }
    /// Set this field of `m` to `v`.
    pub fn set(&self, m: &mut ModelParams, v: f64) {
        let r = match self {
            Field::A => &mut m.a,
            Field::B => &mut m.b,
            Field::CCsb => &mut m.c_csb,
            Field::ALoad => &mut m.a_load,
            Field::AExh => &mut m.a_exh,
            Field::DeadLoad => &mut m.dead_load_s,
            Field::DeadExh => &mut m.dead_exh_s,
            Field::PreloadDp => &mut m.preload_dp_pa,
            Field::QuadC => &mut m.quad_c_nms2,
            Field::TauP => &mut m.tau_p_s,
            Field::TauW => &mut m.tau_w_s,
            Field::LeakArea => &mut m.leak_area_m2,
            Field::SupDp => &mut m.sup_dp_pa,
            Field::ThermalTau => &mut m.thermal_tau_s,
            Field::OutTorque => &mut m.out_torque_nm,
            Field::DriftA => &mut m.drift_a,
            Field::DriftC => &mut m.drift_c,
        };
        *r = v;
    }
    /// Typical magnitude (optimiser scaling), and bounds.
    pub fn scale_bounds(&self) -> (f64, f64, f64) {
        match self {
            Field::A => (1.0, 0.0, 100.0),
            Field::B => (0.01, 0.0, 5.0),
            Field::CCsb => (1e-5, 1e-7, 1e-2),
            Field::ALoad => (1e-5, 1e-7, 1e-2),
            Field::AExh => (1e-5, 1e-7, 1e-2),
            Field::DeadLoad | Field::DeadExh => (0.01, 0.0, 0.3),
            Field::PreloadDp => (1e4, 0.0, 4e5),
            Field::QuadC => (1e-4, 0.0, 0.1),
            Field::TauP | Field::TauW => (0.01, 0.0, 1.0),
            Field::LeakArea => (1e-5, 0.0, 3e-4),
            Field::SupDp => (1e4, -4e5, 4e5),
            Field::ThermalTau => (0.1, 1e-5, 30.0),
            Field::OutTorque => (1.0, 0.0, 1000.0),
            Field::DriftA | Field::DriftC => (0.01, -1.0, 1.0),
        }
    }
    /// Name in the JSON output.
    pub fn json_name(&self) -> &'static str {
        match self {
            Field::A => "a",
            Field::B => "b",
            Field::CCsb => "c_csb",
            Field::ALoad => "A_load",
            Field::AExh => "A_exh",
            Field::DeadLoad => "load_s",
            Field::DeadExh => "exhaust_s",
            Field::PreloadDp => "dp_pa",
            Field::QuadC => "c_nms2",
            Field::TauP => "tau_s",
            Field::TauW => "tau_s",
            Field::LeakArea => "area_m2",
            Field::SupDp => "dp_pa",
            Field::ThermalTau => "tau_s",
            Field::OutTorque => "torque_nm",
            Field::DriftA | Field::DriftC => "relative_change",
        }
    }
}

/// What a recording must contain for an effect to be identifiable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Needs {
    /// Any recording.
    Nothing,
    /// A recording with the chamber pressure sensor.
    PressureSensor,
    /// A recording in which the output shaft turns.
    TurningOutputShaft,
    /// Applies to engagement statistics (`--stats`), not to time series.
    Statistics,
}

/// One candidate effect.
#[derive(Debug, Clone)]
pub struct Effect {
    /// Identifier, as in the `diagnose --json` output.
    pub id: &'static str,
    /// (JSON parameter name, model field, start value of the fit).
    pub params: &'static [(&'static str, Field, f64)],
    /// What the recording must contain.
    pub needs: Needs,
    /// What the effect is, in a sentence.
    pub physics: &'static str,
    /// What an engineer does about it.
    pub action: &'static str,
}

/// The library, in the order tried.
pub const LIBRARY: &[Effect] = &[
    Effect {
        id: "valve_dead_time",
        params: &[
            ("load_s", Field::DeadLoad, 0.005),
            ("exhaust_s", Field::DeadExh, 0.005),
        ],
        needs: Needs::Nothing,
        physics: "the solenoid valve follows the command only after a dead time (load and exhaust separately)",
        action: "compensate the dead time in the synchronizer's timing or check the valve driver and the valve",
    },
    Effect {
        id: "spring_preload",
        params: &[("dp_pa", Field::PreloadDp, 1e4)],
        needs: Needs::Nothing,
        physics: "a return spring holds the brake off until the chamber exceeds ambient by dp: T_csb = c_csb·max(p − p_amb − dp, 0)",
        action: "add the preload to the brake model (the exhaust curve ends earlier than the nominal model says)",
    },
    Effect {
        id: "quadratic_drag",
        params: &[("c_nms2", Field::QuadC, 1e-4)],
        needs: Needs::Nothing,
        physics: "a speed-squared loss (oil churning, windage): T_loss = a + b·ω_cs + c·ω_cs²",
        action: "extend the loss law; check oil level and temperature",
    },
    Effect {
        id: "pressure_sensor_lag",
        params: &[("tau_s", Field::TauP, 0.005)],
        needs: Needs::PressureSensor,
        physics: "the measured chamber pressure follows the true one with a first-order lag (sensor, hose or filtering)",
        action: "account for the lag when comparing with the sensor; it does not affect the brake itself",
    },
    Effect {
        id: "speed_sensor_lag",
        params: &[("tau_s", Field::TauW, 0.005)],
        needs: Needs::Nothing,
        physics: "the measured shaft speeds follow the true ones with a first-order lag (filtering in the I/O unit)",
        action: "compensate the speed filter lag in the synchronizer's mismatch-speed estimate",
    },
    Effect {
        id: "chamber_leak",
        params: &[("area_m2", Field::LeakArea, 5e-6)],
        needs: Needs::Nothing,
        physics: "an orifice from the chamber to ambient with the exhaust flow law (leaking seal or fitting)",
        action: "look for a leak at the brake chamber, its seal or its fittings",
    },
    Effect {
        id: "supply_pressure_offset",
        params: &[("dp_pa", Field::SupDp, 0.0)],
        needs: Needs::Nothing,
        physics: "the supply pressure differs from the configured p_sup",
        action: "measure the supply pressure and correct pneumatics.p_sup_pa",
    },
    Effect {
        id: "thermal_chamber",
        params: &[("tau_s", Field::ThermalTau, 0.002)],
        // seen through the speed as well: the gas's heating on loading and cooling on exhaust shape the
        // brake torque's rise and decay (the cross-sections are identified without a sensor too)
        needs: Needs::Nothing,
        physics: "the chamber gas heats on loading and cools on exhaust (energy balance with wall heat exchange time constant tau) instead of staying isothermal",
        action: "use the thermal chamber model, or accept effective cross-sections that absorb it",
    },
    Effect {
        id: "output_shaft_load",
        params: &[("torque_nm", Field::OutTorque, 0.5)],
        needs: Needs::TurningOutputShaft,
        physics: "a torque decelerates the turning output shaft (drag on the output side)",
        action: "include the output-side load in the moving synchronization",
    },
    Effect {
        id: "friction_loss",
        params: &[],
        needs: Needs::Statistics,
        physics: "the analytical engagement model lacks the gearbox friction losses T_loss = a + b·ω_cs",
        action: "use the numerical model with the identified losses",
    },
];

/// Structure probes: physics outside the library, tried on top of the final model. A probe that passes the
/// same likelihood-ratio test as an effect means the recording holds structure the library does not
/// explain (verdict `unexplained`); a probe is never named as an effect.
pub const PROBES: &[Effect] = &[
    Effect {
        id: "drift_loss_constant",
        params: &[("relative_change", Field::DriftA, 0.0)],
        needs: Needs::Nothing,
        physics: "the loss constant a changes over the recording (linear in time)",
        action: "look for warming oil, a bearing or a seal whose drag changes while running",
    },
    Effect {
        id: "drift_brake_constant",
        params: &[("relative_change", Field::DriftC, 0.0)],
        needs: Needs::Nothing,
        physics: "the brake torque constant c_csb changes over the recording (linear in time)",
        action: "look for a brake lining whose friction changes with temperature or wear",
    },
];

/// The five nominal parameters, identified from every recording and refitted together with every effect.
/// Without a pressure sensor the cross-sections are identified from the speed response to the brake
/// pulses (the chamber's rise and fall shape the brake torque); when the recording cannot determine one, its
/// interval says so (see `identify::nominal_intervals`).
pub const NOMINAL: [Field; 5] = [Field::A, Field::B, Field::CCsb, Field::ALoad, Field::AExh];

/// The nominal parameters as a list (see [`NOMINAL`]).
pub fn nominal_fields() -> Vec<Field> {
    NOMINAL.to_vec()
}

/// Look up an effect by id.
pub fn by_id(id: &str) -> Option<&'static Effect> {
    LIBRARY.iter().find(|e| e.id == id)
}

/// Put the effect `id` with its values in `m` into the plant's schema (`[effects]` of a parameter file,
/// `PlantConfig::effects`): the same physics under the same parameter names and units. Returns false for
/// an id the plant has no switch for (`friction_loss`, a statistics-mode effect). `supply_pressure_offset`
/// is set like every other; a caller that folds it into `pneumatics.p_sup_pa` must leave it out.
pub fn to_plant(id: &str, m: &ModelParams, e: &mut HiddenEffects) -> bool {
    match id {
        "valve_dead_time" => {
            e.valve_dead_time = Some(ValveDeadTime {
                load_s: m.dead_load_s,
                exhaust_s: m.dead_exh_s,
            })
        }
        "spring_preload" => {
            e.spring_preload = Some(DpPa {
                dp_pa: m.preload_dp_pa,
            })
        }
        "quadratic_drag" => {
            e.quadratic_drag = Some(QuadraticDrag {
                c_nms2: m.quad_c_nms2,
            })
        }
        "pressure_sensor_lag" => e.pressure_sensor_lag = Some(Tau { tau_s: m.tau_p_s }),
        "speed_sensor_lag" => e.speed_sensor_lag = Some(Tau { tau_s: m.tau_w_s }),
        "chamber_leak" => {
            e.chamber_leak = Some(Leak {
                area_m2: m.leak_area_m2,
            })
        }
        "supply_pressure_offset" => e.supply_pressure_offset = Some(DpPa { dp_pa: m.sup_dp_pa }),
        "thermal_chamber" => {
            e.thermal_chamber = Some(Tau {
                tau_s: m.thermal_tau_s,
            })
        }
        "output_shaft_load" => {
            e.output_shaft_load = Some(Torque {
                torque_nm: m.out_torque_nm,
            })
        }
        _ => return false,
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_physics::params::Params;

    #[test]
    fn library_has_the_documented_effect_ids_and_parameter_names() {
        let want: &[(&str, &[&str])] = &[
            ("valve_dead_time", &["load_s", "exhaust_s"]),
            ("spring_preload", &["dp_pa"]),
            ("quadratic_drag", &["c_nms2"]),
            ("pressure_sensor_lag", &["tau_s"]),
            ("speed_sensor_lag", &["tau_s"]),
            ("chamber_leak", &["area_m2"]),
            ("supply_pressure_offset", &["dp_pa"]),
            ("thermal_chamber", &["tau_s"]),
            ("output_shaft_load", &["torque_nm"]),
        ];
        for (id, names) in want {
            let e = by_id(id).unwrap_or_else(|| panic!("{id} missing"));
            let got: Vec<&str> = e.params.iter().map(|p| p.0).collect();
            assert_eq!(&got, names, "{id}");
        }
        assert!(by_id("friction_loss").is_some());
    }

    #[test]
    fn fields_round_trip_and_start_inside_bounds() {
        let mut m = ModelParams::nominal(&Params::thesis());
        for e in LIBRARY {
            for (_, f, start) in e.params {
                let (_, lo, hi) = f.scale_bounds();
                assert!(*start >= lo && *start <= hi, "{}", e.id);
                f.set(&mut m, 0.125);
                assert_eq!(f.get(&m), 0.125);
            }
        }
    }

    #[test]
    fn every_library_effect_maps_onto_the_plant_switch_of_the_same_name_and_parameters() {
        // distinct values per field, so that a parameter mapped to the wrong field shows
        let mut m = ModelParams::nominal(&Params::thesis());
        for (k, e) in LIBRARY.iter().enumerate() {
            for (j, (_, f, _)) in e.params.iter().enumerate() {
                f.set(&mut m, 1e-4 * (1 + k * 3 + j) as f64);
            }
        }
        for e in LIBRARY {
            let mut fx = HiddenEffects::default();
            if !to_plant(e.id, &m, &mut fx) {
                assert_eq!(e.needs, Needs::Statistics, "{} has no plant switch", e.id);
                assert_eq!(fx, HiddenEffects::default());
                continue;
            }
            // the plant's own serialisation: one table named like the effect, keys like its parameters
            let v = toml::Value::try_from(&fx).unwrap();
            let t = v.as_table().unwrap();
            assert_eq!(t.keys().collect::<Vec<_>>(), vec![e.id], "{}", e.id);
            let inner = t[e.id].as_table().unwrap();
            assert_eq!(inner.len(), e.params.len(), "{}", e.id);
            for (name, f, _) in e.params {
                assert_eq!(inner[*name].as_float(), Some(f.get(&m)), "{}.{name}", e.id);
            }
        }
    }
}
