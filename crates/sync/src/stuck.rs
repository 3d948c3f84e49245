//! Stuck input-shaft speed sensor detector (pure: `step(now, inputs)`, time is an argument).
//!
//! A frozen sensor value with a live counter and a valid checksum passes every frame check. The
//! physics says when a constant value is impossible: with the main clutch open, the main shaft
//! in neutral (ShiftPhase 3 in neutral, 4 waiting for dog enable, 5 dog moving) and the split
//! group not shifting (while it shifts its synchromesh, not the countershaft, sets the input
//! shaft's speed; in its neutral the input shaft coasts freely) the input shaft turns with the
//! countershaft alone, and above standstill the countershaft decelerates by the
//! loss torque and the brake torque, eq 37–38 reduced to the countershaft (model.md, brake pulse
//! in neutral): `J_cs,red ω̇_cs = −(a + b ω_cs) − c_csb (p − p_amb)`, with ω_is = i_sp ω_cs.
//! A lower bound of the input shaft's deceleration is therefore
//! `i_sp (a + c_csb · margin · max(p̂ − p_amb, 0)) / J_cs,red` (b ω ≥ 0 dropped, the largest
//! `J_cs,red / i_sp` of the gear table, the observer's pressure estimate p̂ discounted by `margin`).
//! When the speed that this bound says must have changed by at least `min_change_rpm` (and at least
//! over `window_s`) has not moved by more than one quantum, the sensor is stuck.
//!
//! Legitimate steady states are never judged: standstill (speed ≤ `min_speed_rpm`: a stopped shaft
//! reads a constant 0), clutch closed or in gear (the engine or the output holds the shaft: low idle
//! is a constant speed), split shifting, unknown phase, clutch or split state, "not available"
//! values.

use std::time::Duration;

use dogsync_physics::params::Params;

/// Errors of the detector's configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StuckError {
    /// A setting is out of range.
    #[error("stuck-sensor detector: {field} = {value} must be {rule}")]
    Invalid {
        /// The setting's name.
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// What it must be.
        rule: &'static str,
    },
    /// No gear to bound the input shaft's deceleration with.
    #[error("stuck-sensor detector: the gear table is empty or has non-positive inertias")]
    NoGears,
}

/// Settings (units in the names).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StuckConfig {
    /// The shortest time a value must stay constant before it can be judged.
    pub window_s: f64,
    /// The speed change the physics must guarantee over the constant stretch before it is stuck.
    pub min_change_rpm: f64,
    /// At or below this speed the shaft may be standing still: never judged.
    pub min_speed_rpm: f64,
    /// Clutch position (0 engaged … 100 open) from which the input shaft is free.
    pub clutch_open_pct: f64,
    /// Fraction of the estimated brake gauge pressure trusted in the bound (observer error).
    pub margin: f64,
    /// Sensor resolution: changes up to this are "not moved".
    pub quantum_rpm: f64,
}

impl Default for StuckConfig {
    fn default() -> Self {
        Self {
            window_s: 0.05,
            min_change_rpm: 4.0,
            min_speed_rpm: 30.0,
            clutch_open_pct: 90.0,
            margin: 0.5,
            quantum_rpm: 0.125,
        }
    }
}

/// One cycle's inputs (the latest accepted GBX_SENSORS / GBX_STATUS, the observer's estimate).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StuckInputs {
    /// Input shaft speed (rpm), if received.
    pub input_rpm: Option<f64>,
    /// Clutch position (%) (0 engaged … 100 open), if received.
    pub clutch_pct: Option<f64>,
    /// GBX_STATUS ShiftPhase code.
    pub shift_phase: Option<u8>,
    /// GBX_STATUS SplitShifting.
    pub split_shifting: Option<bool>,
    /// The observer's absolute chamber pressure estimate.
    pub p_est_pa: f64,
}

/// The detector's judgement of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StuckVerdict {
    /// Not judged (steady state that may be legitimate) or the value moves.
    Ok,
    /// The input shaft speed has read `rpm` for `for_s` while the physics requires a change of at
    /// least `required_rpm`.
    Stuck {
        /// The reading that does not move (rpm).
        rpm: f64,
        /// How long it has not moved (s).
        for_s: f64,
        /// The change the physics requires over that time (rpm).
        required_rpm: f64,
    },
}

impl StuckVerdict {
    /// Whether the verdict is [`StuckVerdict::Stuck`].
    pub fn is_stuck(&self) -> bool {
        matches!(self, StuckVerdict::Stuck { .. })
    }
}

#[derive(Debug, Clone, Copy)]
struct Anchor {
    t: Duration,
    rpm: f64,
    /// Lower bound of the speed change accumulated since `t` (rpm).
    required_rpm: f64,
    last_t: Duration,
}

/// The detector (one per gateway).
#[derive(Debug, Clone)]
pub struct StuckSensorDetector {
    cfg: StuckConfig,
    /// Loss-torque deceleration bound of the input shaft [rpm/s].
    decel_loss_rpm_s: f64,
    /// Brake deceleration bound per Pa of gauge pressure [rpm/s/Pa].
    decel_per_pa_rpm_s: f64,
    p_amb_pa: f64,
    anchor: Option<Anchor>,
    stuck: bool,
    detections: u64,
}

const RAD_S_TO_RPM: f64 = 60.0 / (2.0 * std::f64::consts::PI);

impl StuckSensorDetector {
    /// Whether the detector is judging a free, spinning stretch (it has an anchor to compare with).
    pub fn is_judging(&self) -> bool {
        self.anchor.is_some()
    }

    /// Build from the gearbox parameters (the least decelerating gear of the table).
    pub fn new(p: &Params, cfg: StuckConfig) -> Result<Self, StuckError> {
        let checks: [(&'static str, f64, bool, &'static str); 6] = [
            (
                "window_s",
                cfg.window_s,
                cfg.window_s > 0.0 && cfg.window_s <= 10.0,
                "in (0, 10] s",
            ),
            (
                "min_change_rpm",
                cfg.min_change_rpm,
                cfg.min_change_rpm > 0.0,
                "> 0",
            ),
            (
                "min_speed_rpm",
                cfg.min_speed_rpm,
                cfg.min_speed_rpm >= 0.0,
                "≥ 0",
            ),
            (
                "clutch_open_pct",
                cfg.clutch_open_pct,
                (0.0..=100.0).contains(&cfg.clutch_open_pct),
                "in [0, 100]",
            ),
            (
                "margin",
                cfg.margin,
                cfg.margin >= 0.0 && cfg.margin <= 1.0,
                "in [0, 1]",
            ),
            (
                "quantum_rpm",
                cfg.quantum_rpm,
                cfg.quantum_rpm >= 0.0,
                "≥ 0",
            ),
        ];
        for (field, value, ok, rule) in checks {
            if !(ok && value.is_finite()) {
                return Err(StuckError::Invalid { field, value, rule });
            }
        }
        // Largest J_cs,red / i_sp over the gear table: the smallest deceleration per torque.
        let worst = p
            .gears
            .iter()
            .map(|g| p.j_cs_red(g) / g.i_sp)
            .fold(f64::NAN, f64::max);
        if !(worst.is_finite() && worst > 0.0) {
            return Err(StuckError::NoGears);
        }
        Ok(Self {
            cfg,
            decel_loss_rpm_s: p.losses.a_nm.max(0.0) / worst * RAD_S_TO_RPM,
            decel_per_pa_rpm_s: p.losses.c_csb_nm_pa.max(0.0) / worst * RAD_S_TO_RPM,
            p_amb_pa: p.pneumatics.p_amb_pa,
            anchor: None,
            stuck: false,
            detections: 0,
        })
    }

    /// Lower bound of the free input shaft's deceleration at estimated pressure `p_est_pa` [rpm/s].
    pub fn min_decel_rpm_s(&self, p_est_pa: f64) -> f64 {
        let gauge = (p_est_pa - self.p_amb_pa).max(0.0);
        self.decel_loss_rpm_s + self.decel_per_pa_rpm_s * self.cfg.margin * gauge
    }

    /// How many times a stuck sensor was detected (rising edges).
    pub fn detections(&self) -> u64 {
        self.detections
    }

    /// Forget the history (e.g. after a gateway restart or a stale input).
    pub fn reset(&mut self) {
        self.anchor = None;
        self.stuck = false;
    }

    /// Judge one cycle at `now`.
    pub fn step(&mut self, now: Duration, inp: &StuckInputs) -> StuckVerdict {
        let c = self.cfg;
        let free = matches!(inp.shift_phase, Some(3..=5))
            && inp.split_shifting == Some(false)
            && inp.clutch_pct.is_some_and(|x| x >= c.clutch_open_pct);
        let rpm = match inp.input_rpm {
            Some(r) if free && r.is_finite() && r > c.min_speed_rpm => r,
            _ => {
                self.reset();
                return StuckVerdict::Ok;
            }
        };
        let decel = self.min_decel_rpm_s(inp.p_est_pa);
        let a = match &mut self.anchor {
            Some(a) if (rpm - a.rpm).abs() <= c.quantum_rpm => a,
            _ => {
                // First judged cycle, or the value moved: a new constant stretch starts here.
                self.anchor = Some(Anchor {
                    t: now,
                    rpm,
                    required_rpm: 0.0,
                    last_t: now,
                });
                self.stuck = false;
                return StuckVerdict::Ok;
            }
        };
        let dt = now.saturating_sub(a.last_t).as_secs_f64();
        a.required_rpm += decel * dt;
        a.last_t = now;
        let for_s = now.saturating_sub(a.t).as_secs_f64();
        if for_s >= c.window_s && a.required_rpm >= c.min_change_rpm.max(2.0 * c.quantum_rpm) {
            if !self.stuck {
                self.detections += 1;
            }
            self.stuck = true;
            return StuckVerdict::Stuck {
                rpm: a.rpm,
                for_s,
                required_rpm: a.required_rpm,
            };
        }
        StuckVerdict::Ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(x: u64) -> Duration {
        Duration::from_millis(x)
    }

    fn det() -> StuckSensorDetector {
        StuckSensorDetector::new(&Params::thesis(), StuckConfig::default()).unwrap()
    }

    fn free(rpm: f64, p_est_pa: f64) -> StuckInputs {
        StuckInputs {
            input_rpm: Some(rpm),
            clutch_pct: Some(100.0),
            shift_phase: Some(3),
            split_shifting: Some(false),
            p_est_pa,
        }
    }

    #[test]
    fn the_deceleration_bound_follows_the_brake_pulse_equation() {
        let p = Params::thesis();
        let d = det();
        // Independent: the least decelerating gear's J_cs,red / i_sp, eq (37)–(38) in rpm/s.
        let worst = p
            .gears
            .iter()
            .map(|g| p.j_cs_red(g) / g.i_sp)
            .fold(0.0, f64::max);
        let loss = p.losses.a_nm / worst * 60.0 / (2.0 * std::f64::consts::PI);
        assert!((d.min_decel_rpm_s(p.pneumatics.p_amb_pa) - loss).abs() < 1e-9);
        // At 3 bar gauge, half of the brake torque counts.
        let brake = p.losses.c_csb_nm_pa * 0.5 * 3e5 / worst * 60.0 / (2.0 * std::f64::consts::PI);
        let got = d.min_decel_rpm_s(p.pneumatics.p_amb_pa + 3e5);
        assert!(
            (got - loss - brake).abs() < 1e-6,
            "{got} vs {}",
            loss + brake
        );
        // The brake dominates: several times the loss deceleration.
        assert!(brake > 3.0 * loss, "brake {brake} loss {loss}");
    }

    #[test]
    fn a_frozen_speed_with_the_brake_loaded_is_detected_within_the_window() {
        let mut d = det();
        let p_amb = Params::thesis().pneumatics.p_amb_pa;
        let p = p_amb + 3e5;
        let mut first = None;
        for k in 0..30u64 {
            let v = d.step(ms(10 * k), &free(1200.0, p));
            if v.is_stuck() && first.is_none() {
                first = Some(k);
            }
        }
        // Bound ≫ 4 rpm in 50 ms at 3 bar, so the window decides: stuck at 50 ms.
        assert_eq!(first, Some(5));
        assert_eq!(d.detections(), 1);
        // The value moves again: no longer stuck, a later freeze is a second detection.
        assert_eq!(d.step(ms(300), &free(1150.0, p)), StuckVerdict::Ok);
        for k in 31..40u64 {
            d.step(ms(10 * k), &free(1150.0, p));
        }
        assert_eq!(d.detections(), 2);
    }

    #[test]
    fn brake_exhausted_needs_the_loss_bound_to_reach_the_required_change() {
        let mut d = det();
        let p_amb = Params::thesis().pneumatics.p_amb_pa;
        let rate = d.min_decel_rpm_s(p_amb);
        // Time for the loss torque alone to guarantee 4 rpm.
        let t_need = 4.0 / rate;
        let mut first = None;
        for k in 0..400u64 {
            if d.step(ms(10 * k), &free(900.0, p_amb)).is_stuck() {
                first = Some(k as f64 * 0.01);
                break;
            }
        }
        let t = first.expect("a free, spinning shaft cannot hold its speed");
        assert!(
            t >= t_need.max(0.05) - 1e-9 && t <= t_need.max(0.05) + 0.01 + 1e-9,
            "{t} vs {t_need}"
        );
    }

    #[test]
    fn legitimate_steady_states_are_never_judged() {
        let p_amb = Params::thesis().pneumatics.p_amb_pa;
        let loaded = p_amb + 4e5;
        let cases = [
            ("standstill, brake loaded", free(0.0, loaded)),
            (
                "creeping below the standstill threshold",
                free(25.0, loaded),
            ),
            (
                "clutch closed at low idle",
                StuckInputs {
                    clutch_pct: Some(0.0),
                    ..free(600.0, loaded)
                },
            ),
            (
                "in gear, clutch open",
                StuckInputs {
                    shift_phase: Some(0),
                    ..free(1500.0, loaded)
                },
            ),
            (
                "engaged",
                StuckInputs {
                    shift_phase: Some(6),
                    ..free(1500.0, loaded)
                },
            ),
            (
                "split shifting",
                StuckInputs {
                    split_shifting: Some(true),
                    ..free(1500.0, loaded)
                },
            ),
            (
                "split state unknown",
                StuckInputs {
                    split_shifting: None,
                    ..free(1500.0, loaded)
                },
            ),
            (
                "phase unknown",
                StuckInputs {
                    shift_phase: None,
                    ..free(1500.0, loaded)
                },
            ),
            (
                "speed not available",
                StuckInputs {
                    input_rpm: None,
                    ..free(0.0, loaded)
                },
            ),
        ];
        for (what, inp) in cases {
            let mut d = det();
            for k in 0..500u64 {
                assert_eq!(
                    d.step(ms(10 * k), &inp),
                    StuckVerdict::Ok,
                    "{what} at cycle {k}"
                );
            }
            assert_eq!(d.detections(), 0, "{what}");
        }
    }

    #[test]
    fn bad_settings_are_refused_naming_the_field() {
        let p = Params::thesis();
        let e = StuckSensorDetector::new(
            &p,
            StuckConfig {
                margin: 1.5,
                ..StuckConfig::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("margin = 1.5"), "{e}");
        let e = StuckSensorDetector::new(
            &p,
            StuckConfig {
                window_s: f64::NAN,
                ..StuckConfig::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("window_s"), "{e}");
    }
}
