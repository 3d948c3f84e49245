//! Sans-IO gearbox plant: the physical side the synchronizer controls, stepped as
//! `step(now, inputs) -> outputs` (time is an argument). The CAN plant daemon wraps it; the sim
//! closes the loop in-process.
//!
//! May use `dogsync-base`, `dogsync-physics`, `dogsync-sync` (shift phases, positions) and
//! `dogsync-can` (encoding a bench recording); no tokio, no sockets.
//!
//! Read first: [`PlantConfig`] and [`Initial`] → [`Plant::new`], then [`PlantInputs`] →
//! [`Plant::step`] → [`PlantOutputs`].
//!
//! - here: [`Plant`] with its sequencer, shafts, clutch and actuators.
//! - [`dog`]: the sliding dog's free fly and face contact ([`Contact`], one per attempt).
//! - [`bench`](mod@bench): the bench-session generator (`dogsync bench-session`): a scenario file
//!   ([`bench::BenchConfig`]) with true parameters and hidden effects → [`bench::BenchFrame`]s
//!   (the frame type is `dogsync_can::wire::BenchFrame`, the `[effects]` schema
//!   `dogsync_physics::effects`; both re-exported here).
//! - `effects` (private): the hidden effects integrated on 0.1 ms sub-steps when any is switched on
//!   in [`PlantConfig::effects`].
//!
//! What it models:
//! - Input side (clutch disc, input shaft, countershaft, gear wheels): brake torque, friction loss
//!   and the brake chamber pneumatics with `physics::numerical::FreeFly::step` (eq 30, 37–44, exact
//!   between control cycles).
//! - Sliding dog: free fly t1 − t0, then face impact and face friction with
//!   `physics::numerical::engage_trace` and a random ξ per attempt ([`dog`]).
//! - Output side: the vehicle (coasting at constant speed, optional road deceleration) or the bench
//!   drive (held speed).
//! - Engine at low idle while declutched; clutch; split 0.2 s / range 0.4 s actuators; main shift.
//! - Shift sequencer with the GBX_STATUS phases 0…8 (can-interface.md).
//! - Post-engagement torsional peak (eq 1) with a configurable torsional stiffness.
//!
//! Simplifications, documented: the duty during a face-contact phase is the one commanded at contact;
//! the split synchromesh closes its slip linearly over the second half of the split stroke,
//! conserving the input side's angular momentum; the brake torque in gear is not fed to the vehicle.
#![deny(missing_docs)]
pub(crate) mod actuators;
pub mod bench;
pub mod dog;
pub(crate) mod effects;

use actuators::Actuator;
pub use dog::Contact;
use dogsync_base::rng::Rng;
use dogsync_physics::chamber;
use dogsync_physics::numerical::{FreeFly, Options, Trace};
use dogsync_physics::params::{Gear, Params, Rig};
use dogsync_sync::{range_pos_of, split_pos_of, ShiftPhase};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Errors of plant configuration.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// A setting is out of range.
    #[error("plant config: {field} = {value} {why}")]
    Config {
        /// The setting's name.
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// A gear number not in the gear table.
    #[error("plant: gear {0} is not in the gear table")]
    UnknownGear(u8),
    /// The hidden effects are misconfigured.
    #[error("plant config")]
    Effects(#[from] bench::EffectError),
}

/// White noise on the plant's sensors (before the wire quantisation of 0.125 rpm / 0.05 kPa).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// Standard deviation on the input and output shaft speed sensors (rpm).
    pub speed_noise_rpm: f64,
    /// Standard deviation on the chamber pressure sensor (kPa).
    pub pressure_noise_kpa: f64,
}

/// Plant timing and rig settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Output side: bench (held speed) or vehicle (coasting).
    pub rig: Rig,
    /// Torsional stiffness of the driveline at the dog for eq 1 [N m/rad] (assumed, not in the thesis).
    pub torsional_stiffness_nm_rad: f64,
    /// Main clutch opening time (s).
    pub clutch_open_s: f64,
    /// Main clutch closing time (s).
    pub clutch_close_s: f64,
    /// Main shift stroke from a gear to neutral (s).
    pub main_to_neutral_s: f64,
    /// Full split / range stroke (thesis: 0.2 s / 0.4 s).
    pub split_s: f64,
    /// Full range stroke (s).
    pub range_s: f64,
    /// Dog stroke after engagement until the gear counts as engaged.
    pub stroke_after_engage_s: f64,
    /// Time after contact until a permanent tooth-on-tooth is reported, and the retract time.
    pub tot_detect_s: f64,
    /// Dog retract time after a tooth-on-tooth (s).
    pub dog_retract_s: f64,
    /// Attempts per shift before the sequencer gives up (stays in tooth-on-tooth).
    pub max_attempts: u32,
    /// Whether a chamber pressure sensor is fitted (bench).
    pub pressure_sensor: bool,
    /// Vehicle deceleration while coasting in neutral [m/s²] (0: constant speed).
    pub road_decel_m_s2: f64,
    /// Vehicle rig: acceleration while driving in gear with the clutch (closing or) closed [m/s²]
    /// (0: the vehicle keeps its speed, as in `sim`). The engine then runs at the input shaft speed,
    /// at least low idle (the clutch slips below it).
    pub drive_accel_m_s2: f64,
    /// Driving stops accelerating when the engine reaches this speed in the engaged gear (rpm).
    pub drive_max_engine_rpm: f64,
    /// Torque capacity of the fully closed clutch (N m). While it closes in neutral, the slipping
    /// clutch drags the input side towards the engine's low idle with a torque growing linearly
    /// over the closing stroke (plant model, not in the thesis), instead of a jump to idle.
    pub clutch_torque_nm: f64,
    /// Seed of the random ξ draws.
    pub seed: u64,
    /// Hidden physical effects (all off by default): the same `[effects]` the bench scenarios have.
    /// Nothing in the diagnosis reads them.
    pub effects: bench::HiddenEffects,
    /// Sensor noise (off by default; drawn from its own generator, seeded from `seed`).
    pub sensor_noise: SensorNoise,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            rig: Rig::Vehicle,
            torsional_stiffness_nm_rad: 1.0e4,
            clutch_open_s: 0.15,
            clutch_close_s: 0.3,
            main_to_neutral_s: 0.1,
            split_s: 0.2,
            range_s: 0.4,
            stroke_after_engage_s: 0.02,
            tot_detect_s: 0.3,
            dog_retract_s: 0.1,
            max_attempts: 4,
            pressure_sensor: false,
            road_decel_m_s2: 0.0,
            drive_accel_m_s2: 0.0,
            clutch_torque_nm: 2000.0,
            drive_max_engine_rpm: 1900.0,
            seed: 1,
            effects: bench::HiddenEffects::default(),
            sensor_noise: SensorNoise::default(),
        }
    }
}

impl PlantConfig {
    /// Check every setting (bad value → [`PlantError::Config`] naming it).
    pub fn validate(&self) -> Result<(), PlantError> {
        let pos = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(PlantError::Config {
                    field,
                    value,
                    why: "must be a finite positive number",
                })
            }
        };
        pos(
            "torsional_stiffness_nm_rad",
            self.torsional_stiffness_nm_rad,
        )?;
        pos("clutch_open_s", self.clutch_open_s)?;
        pos("clutch_close_s", self.clutch_close_s)?;
        pos("main_to_neutral_s", self.main_to_neutral_s)?;
        pos("split_s", self.split_s)?;
        pos("range_s", self.range_s)?;
        pos("stroke_after_engage_s", self.stroke_after_engage_s)?;
        pos("tot_detect_s", self.tot_detect_s)?;
        pos("dog_retract_s", self.dog_retract_s)?;
        if !(self.road_decel_m_s2.is_finite() && self.road_decel_m_s2 >= 0.0) {
            return Err(PlantError::Config {
                field: "road_decel_m_s2",
                value: self.road_decel_m_s2,
                why: "must be finite and >= 0",
            });
        }
        if !(self.drive_accel_m_s2.is_finite() && self.drive_accel_m_s2 >= 0.0) {
            return Err(PlantError::Config {
                field: "drive_accel_m_s2",
                value: self.drive_accel_m_s2,
                why: "must be finite and >= 0",
            });
        }
        pos("drive_max_engine_rpm", self.drive_max_engine_rpm)?;
        pos("clutch_torque_nm", self.clutch_torque_nm)?;
        self.effects.validate("effects")?;
        for (field, value) in [
            (
                "sensor_noise.speed_noise_rpm",
                self.sensor_noise.speed_noise_rpm,
            ),
            (
                "sensor_noise.pressure_noise_kpa",
                self.sensor_noise.pressure_noise_kpa,
            ),
        ] {
            if !(value.is_finite() && (0.0..=100.0).contains(&value)) {
                return Err(PlantError::Config {
                    field,
                    value,
                    why: "must be in [0, 100]",
                });
            }
        }
        if self.max_attempts == 0 {
            return Err(PlantError::Config {
                field: "max_attempts",
                value: 0.0,
                why: "must be at least 1",
            });
        }
        Ok(())
    }
}

/// Inputs of one plant step (what the gateway and the shift console send).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantInputs {
    /// Countershaft brake solenoid duty 0 … 1.
    pub duty: f64,
    /// Dog enable: the sliding dog may move.
    pub dog_enable: bool,
    /// Gear requested by the shift console (0 = neutral).
    pub requested_gear: u8,
}

/// Sensor and status outputs (the GBX_SENSORS / GBX_STATUS signals, in SI units).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlantOutputs {
    /// Plant time (s).
    pub t_s: f64,
    /// Input shaft speed (rad/s).
    pub w_is_rad_s: f64,
    /// Output shaft speed (rad/s).
    pub w_os_rad_s: f64,
    /// Chamber pressure (absolute) if a sensor is fitted.
    pub p_sensor_pa: Option<f64>,
    /// 0 = engaged, 100 = fully open.
    pub clutch_pos_pct: f64,
    /// Gear the sequencer is shifting to (0 = neutral).
    pub requested_gear: u8,
    /// Gear engaged (0 = neutral).
    pub current_gear: u8,
    /// The sequencer's shift phase.
    pub phase: ShiftPhase,
    /// The split actuator is moving.
    pub split_shifting: bool,
    /// The range actuator is moving.
    pub range_shifting: bool,
    /// −1 … 1, 0 = neutral.
    pub main_pos: f64,
    /// −1 (low split) … 1 (high split).
    pub split_pos: f64,
    /// −1 (low range) … 1 (high range).
    pub range_pos: f64,
    /// Set in the step in which the dog reached the faces.
    pub contact: Option<Contact>,
    /// True chamber pressure (for evaluation; the controller must not use it).
    pub p_true_pa: f64,
    /// Engine speed.
    pub w_engine_rad_s: f64,
}

/// Initial condition of the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Initial {
    /// Standing still in neutral, clutch engaged, engine at low idle; split/range in the positions of `gear`.
    Neutral {
        /// The gear whose split/range positions are set.
        gear_positions: u8,
        /// Output shaft speed (rad/s).
        w_os_rad_s: f64,
    },
    /// Driving in `gear` with the clutch engaged at output shaft speed `w_os_rad_s`.
    InGear {
        /// The gear engaged.
        gear: u8,
        /// Output shaft speed (rad/s).
        w_os_rad_s: f64,
    },
}

#[derive(Debug, Clone)]
enum DogState {
    /// In neutral (or engaged, when `current_gear` ≠ 0).
    Idle,
    Flying {
        t_start: f64,
    },
    Contact {
        t1: f64,
        c: Contact,
        trace: Box<Trace>,
    },
    Retracting {
        t_start: f64,
    },
}

/// The gearbox plant.
pub struct Plant {
    p: Params,
    cfg: PlantConfig,
    rng: Rng,
    opts: Options,
    /// Time of the last step (s).
    t: Option<f64>,
    // driveline state
    w_cs: f64,
    w_is: f64,
    w_os: f64,
    w_engine: f64,
    p_csb: f64,
    // actuators (clutch 0 engaged … 1 open)
    clutch: Actuator,
    main: Actuator,
    split: Actuator,
    range: Actuator,
    split_from_ratio: f64,
    // sequencer
    phase: ShiftPhase,
    phase_t: f64,
    target: u8,
    current: u8,
    attempts: u32,
    dog: DogState,
    duty: f64,
    /// Hidden effects with their state (None: all off, the exact `FreeFly::step` path).
    fx: Option<(effects::Fx, effects::FxState)>,
    /// Where the sensor lags were last brought up to date: (t, w_cs, p, w_os).
    lag_ref: (f64, f64, f64, f64),
    /// Generator of the sensor noise (separate from the ξ draws).
    noise_rng: Rng,
}

/// Main shift position of a gear: its main stage alternates −1 / +1 over the stages by ratio.
fn main_pos_of(p: &Params, g: &Gear) -> f64 {
    let mut stages: Vec<f64> = Vec::new();
    for x in &p.gears {
        if !stages.iter().any(|s| (s - x.i_ma).abs() < 1e-9) {
            stages.push(x.i_ma);
        }
    }
    stages.sort_by(|a, b| b.total_cmp(a));
    let k = stages
        .iter()
        .position(|s| (s - g.i_ma).abs() < 1e-9)
        .unwrap_or(0);
    if k % 2 == 0 {
        -1.0
    } else {
        1.0
    }
}

impl Plant {
    /// A plant with the physics `p` and settings `cfg` in the initial condition `init` (checks `cfg`).
    pub fn new(p: &Params, cfg: PlantConfig, init: Initial) -> Result<Self, PlantError> {
        cfg.validate()?;
        let idle = p.idle_rad_s();
        let (gpos, w_os, current) = match init {
            Initial::Neutral {
                gear_positions,
                w_os_rad_s,
            } => (gear_positions, w_os_rad_s, 0),
            Initial::InGear { gear, w_os_rad_s } => (gear, w_os_rad_s, gear),
        };
        let g = p.gear(gpos).map_err(|_| PlantError::UnknownGear(gpos))?;
        let (w_cs, w_is) = if current == 0 {
            (idle / g.i_sp, idle)
        } else {
            let w_cs = g.i_ma * g.i_ra * w_os;
            (w_cs, g.i_sp * w_cs)
        };
        let main = if current == 0 {
            0.0
        } else {
            main_pos_of(p, &g)
        };
        let p_amb = p.pneumatics.p_amb_pa;
        let fx = cfg.effects.any().then(|| {
            (
                effects::Fx::new(&cfg.effects),
                effects::FxState::new(p.pneumatics.t_sup_k, p_amb, w_cs, w_os),
            )
        });
        Ok(Self {
            p: p.clone(),
            rng: Rng::new(cfg.seed),
            fx,
            lag_ref: (f64::NAN, w_cs, p_amb, w_os),
            noise_rng: Rng::new(cfg.seed ^ 0x5e45_0a15_e000_0001),
            opts: Options::default(),
            t: None,
            w_cs,
            w_is,
            w_os,
            w_engine: w_is,
            p_csb: p_amb,
            clutch: Actuator::new(0.0, cfg.clutch_open_s, 1.0),
            main: Actuator::new(main, cfg.main_to_neutral_s, 1.0),
            split: Actuator::new(split_pos_of(gpos), cfg.split_s, 2.0),
            range: Actuator::new(range_pos_of(gpos), cfg.range_s, 2.0),
            split_from_ratio: g.i_sp,
            phase: ShiftPhase::InGear,
            phase_t: 0.0,
            target: current,
            current,
            attempts: 0,
            dog: DogState::Idle,
            duty: 0.0,
            cfg,
        })
    }

    /// The plant's settings.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    fn gear(&self, n: u8) -> Option<Gear> {
        self.p.gear(n).ok()
    }

    /// Split ratio engaged now (the one the split actuator is at or moving to).
    fn split_ratio(&self, pos: f64) -> f64 {
        let pick = |want: f64| {
            self.p
                .gears
                .iter()
                .find(|g| split_pos_of(g.gear) == want)
                .map(|g| g.i_sp)
                .unwrap_or(1.0)
        };
        pick(if pos < 0.0 { -1.0 } else { 1.0 })
    }

    fn set_phase(&mut self, ph: ShiftPhase, now: f64) {
        if ph != self.phase {
            tracing::trace!(from = ?self.phase, to = ?ph, t_s = now, "sequencer phase");
        }
        self.phase = ph;
        self.phase_t = now;
    }

    /// Output-side inertia at the output shaft [kg m²]: J2 of the target gear reduced through the range.
    fn j_out(&self, g: &Gear) -> f64 {
        self.p.j2(g, self.cfg.rig) * g.i_ra * g.i_ra
    }

    /// Chamber only (input side driven or in gear) over [t_from, t_from + dt] at duty u.
    fn chamber_only(&mut self, t_from: f64, dt: f64, u: f64) {
        match &mut self.fx {
            None => self.p_csb = chamber::advance(&self.p.pneumatics, self.p_csb, u, dt),
            Some((fx, st)) => {
                let side = effects::InputSide {
                    j: 1.0,
                    a_nm: 0.0,
                    b_nms_rad: 0.0,
                    c_csb_nm_pa: 0.0,
                };
                let mut w = self.w_cs;
                st.advance(
                    fx,
                    &self.p.pneumatics,
                    &side,
                    false,
                    t_from,
                    dt,
                    &mut w,
                    &mut self.p_csb,
                    (self.w_os, self.w_os),
                );
                self.lag_ref = (t_from + dt, self.w_cs, self.p_csb, self.w_os);
            }
        }
    }

    /// Input shaft speed after `dt` of a slipping clutch in neutral: from `w_is` towards the
    /// engine's `w_engine`, the clutch torque `clutch_torque_nm·(1 − pos)` accelerating the input
    /// side's inertia referred to the input shaft, `Params::j_cs_red`/i_sp² = J_cl + J_is + J_cs/i_sp²
    /// (plant model).
    fn clutch_drag(&self, w_is: f64, w_engine: f64, dt: f64, i_sp: f64) -> f64 {
        let tg = self
            .gear(self.target)
            .or_else(|| self.gear(1))
            .expect("gear table not empty");
        let j = self.p.j_cs_red(&Gear { i_sp, ..tg }) / (i_sp * i_sp);
        let t_cl = self.cfg.clutch_torque_nm * (1.0 - self.clutch.pos).clamp(0.0, 1.0);
        let max_dw = t_cl / j * dt;
        w_is + (w_engine - w_is).clamp(-max_dw, max_dw)
    }

    /// Free input side (clutch open, main in neutral, no face contact) over dt at duty u, from t_from.
    fn free_input(&mut self, t_from: f64, dt: f64, u: f64) {
        if dt <= 0.0 {
            return;
        }
        let tg = self
            .gear(self.target)
            .or_else(|| self.gear(1))
            .expect("gear table not empty");
        let i_sp = self.split_ratio(self.split.target);
        let g = Gear { i_sp, ..tg };
        let w_os0 = self.w_os;
        if let Some((fx, _)) = &self.fx {
            if fx.out_torque_nm > 0.0 {
                self.w_os = (self.w_os - dt * fx.out_torque_nm / self.j_out(&g)).max(0.0);
            }
        }
        if let Some((fx, st)) = &mut self.fx {
            let side = effects::InputSide {
                j: self.p.j_cs_red(&g),
                a_nm: self.p.losses.a_nm,
                b_nms_rad: self.p.losses.b_nms_rad,
                c_csb_nm_pa: self.p.losses.c_csb_nm_pa,
            };
            st.advance(
                fx,
                &self.p.pneumatics,
                &side,
                true,
                t_from,
                dt,
                &mut self.w_cs,
                &mut self.p_csb,
                (w_os0, self.w_os),
            );
            self.lag_ref = (t_from + dt, self.w_cs, self.p_csb, self.w_os);
        } else {
            let w2 = g.i_ra * self.w_os;
            let dw = self.w_cs / g.i_ma - w2;
            let (dw2, p2) = FreeFly {
                p: &self.p,
                g: &g,
                rig: self.cfg.rig,
                w2_rad_s: w2,
                o: &self.opts,
            }
            .step(dw, self.p_csb, u, dt);
            self.w_cs = ((dw2 + w2) * g.i_ma).max(0.0);
            self.p_csb = p2;
        }
        if self.split.moving() {
            // split synchromesh: over the second half of the stroke close the slip ω_is − i_sp ω_cs,
            // exchanging momentum between input shaft and countershaft (J_in ω_is + J_cs ω_cs / i_sp kept)
            let rem = self.split.remaining_s();
            let half = 0.5 * self.cfg.split_s;
            if rem < half {
                let ji = self.p.inertia.j_cl_kgm2 + self.p.inertia.j_is_kgm2;
                let jc = self.p.inertia.j_cs_kgm2;
                let slip = self.w_is - i_sp * self.w_cs;
                let f = (dt / rem.max(dt)).min(1.0);
                let h = f * slip / (1.0 / ji + i_sp * i_sp / jc);
                self.w_is -= h / ji;
                self.w_cs += h * i_sp / jc;
            }
        } else {
            self.w_is = i_sp * self.w_cs;
        }
    }

    /// Advance the plant to `now` (monotonic time since the start of the run, supplied by the
    /// caller) with the inputs held since the last step; return the sensors at `now`. A `now` not
    /// after the last step's advances nothing. The physics runs in seconds: [`Plant::step_s`] at
    /// `now.as_secs_f64()`.
    pub fn step(&mut self, now: Duration, inp: &PlantInputs) -> PlantOutputs {
        self.step_s(now.as_secs_f64(), inp)
    }

    /// [`Plant::step`] on a clock of `f64` seconds, for a loop that counts its time in seconds (the
    /// `sim` loop: `t0 + k · 0.01`). The actuators integrate the differences of successive times,
    /// so the same instants in another representation (a few units in the last place apart) may end
    /// a travel one step earlier or later; a loop keeps to one clock.
    pub fn step_s(&mut self, now_s: f64, inp: &PlantInputs) -> PlantOutputs {
        let dt = match self.t {
            Some(t) if now_s.is_finite() && now_s > t => now_s - t,
            _ => 0.0,
        };
        let t0 = self.t.unwrap_or(now_s);
        if now_s.is_finite() && self.t.is_none_or(|t| now_s > t) {
            self.t = Some(now_s);
        }
        let u = if inp.duty.is_finite() {
            inp.duty.clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.duty = u;
        if let Some((fx, st)) = &mut self.fx {
            // the command in force since the last step reaches the valve after its dead time
            st.command(fx, t0, u);
            if self.lag_ref.0.is_nan() {
                self.lag_ref.0 = t0;
            }
        }
        let mut contact = None;
        self.advance(t0, dt, u, inp, &mut contact);
        let now = t0 + dt;
        if let Some((fx, st)) = &mut self.fx {
            // sensor lags over what the effect integration did not cover (face contact, engagement)
            let (tl, w0, p0, o0) = self.lag_ref;
            if now - tl > 1e-12 {
                st.follow(fx, now - tl, w0, self.w_cs, p0, self.p_csb, o0, self.w_os);
            }
            self.lag_ref = (now, self.w_cs, self.p_csb, self.w_os);
        }
        let mut o = self.outputs(now_s, contact);
        self.measure(&mut o);
        o
    }

    /// Sensor side of the outputs: lags of the hidden effects, then white noise (a speed sensor at rest
    /// reads zero).
    fn measure(&mut self, o: &mut PlantOutputs) {
        if let Some((_, st)) = &self.fx {
            let i_sp = self.split_ratio(self.split.pos);
            o.w_is_rad_s = (o.w_is_rad_s + i_sp * (st.wcs_meas - self.w_cs)).max(0.0);
            o.w_os_rad_s = st.wos_meas.max(0.0);
            if let Some(ps) = &mut o.p_sensor_pa {
                *ps = st.p_meas;
            }
        }
        let n = &self.cfg.sensor_noise;
        if n.speed_noise_rpm > 0.0 {
            let s = dogsync_physics::params::rpm_to_rad_s(n.speed_noise_rpm);
            for w in [&mut o.w_is_rad_s, &mut o.w_os_rad_s] {
                if *w > 0.5 {
                    *w = (*w + s * self.noise_rng.normal()).max(0.0);
                }
            }
        }
        if n.pressure_noise_kpa > 0.0 {
            if let Some(ps) = &mut o.p_sensor_pa {
                *ps += 1000.0 * n.pressure_noise_kpa * self.noise_rng.normal();
            }
        }
    }

    fn advance(
        &mut self,
        t0: f64,
        dt: f64,
        u: f64,
        inp: &PlantInputs,
        contact: &mut Option<Contact>,
    ) {
        let now = t0 + dt;
        let idle = self.p.idle_rad_s();
        // console request: start a shift from a settled state, or retarget before the dog moves
        let req = inp.requested_gear;
        let valid = req == 0 || self.gear(req).is_some();
        if valid && req != self.target {
            match self.phase {
                ShiftPhase::InGear if req != self.current => {
                    self.target = req;
                    self.attempts = 0;
                    self.clutch.go(1.0);
                    self.set_phase(ShiftPhase::OpeningClutch, t0);
                }
                ShiftPhase::OpeningClutch
                | ShiftPhase::ToNeutral
                | ShiftPhase::InNeutral
                | ShiftPhase::WaitingForDog => {
                    self.target = req;
                    self.attempts = 0;
                    if req == 0
                        && matches!(
                            self.phase,
                            ShiftPhase::InNeutral | ShiftPhase::WaitingForDog
                        )
                    {
                        self.clutch.go(0.0);
                        self.set_phase(ShiftPhase::ClosingClutch, t0);
                    } else if matches!(self.phase, ShiftPhase::WaitingForDog) {
                        self.set_phase(ShiftPhase::InNeutral, t0);
                    }
                }
                _ => {}
            }
        }
        // output side
        if self.cfg.rig == Rig::Vehicle && self.current == 0 && self.cfg.road_decel_m_s2 > 0.0 {
            let wdot = self.cfg.road_decel_m_s2 / self.p.inertia.r_wh_m * self.p.inertia.i_fd;
            self.w_os = (self.w_os - wdot * dt).max(0.0);
        }
        // driving in gear: the engine pulls the vehicle up to its speed limit
        let driving = self.cfg.rig == Rig::Vehicle
            && self.current != 0
            && self.cfg.drive_accel_m_s2 > 0.0
            && matches!(self.phase, ShiftPhase::InGear | ShiftPhase::ClosingClutch);
        if driving {
            if let Some(g) = self.gear(self.current) {
                let w_max = dogsync_physics::params::rpm_to_rad_s(self.cfg.drive_max_engine_rpm)
                    / g.total();
                let wdot = self.cfg.drive_accel_m_s2 / self.p.inertia.r_wh_m * self.p.inertia.i_fd;
                if self.w_os < w_max {
                    self.w_os = (self.w_os + wdot * dt).min(w_max);
                }
            }
        }
        // actuators
        let clutch_was_open = self.clutch.pos >= 1.0 - 1e-9;
        self.clutch.step(dt);
        self.main.step(dt);
        let split_moving = self.split.moving();
        self.split.step(dt);
        self.range.step(dt);
        let _ = split_moving;
        let declutched = clutch_was_open && self.clutch.pos >= 1.0 - 1e-9;
        let in_gear = self.current != 0;

        // driveline
        match (&self.dog, in_gear) {
            (_, true) => {
                let g = self.gear(self.current).expect("current gear valid");
                self.w_cs = g.i_ma * g.i_ra * self.w_os;
                self.w_is = g.i_sp * self.w_cs;
                self.chamber_only(t0, dt, u);
                if !declutched {
                    self.w_engine = if driving {
                        self.w_is.max(idle)
                    } else {
                        self.w_is
                    };
                }
            }
            (DogState::Contact { .. }, false) => {}
            _ if !declutched => {
                // clutch (partly) engaged in neutral: the engine at low idle drags the input side
                // through the slipping clutch (capacity ∝ engagement) until it turns at idle
                self.w_engine = idle;
                let i_sp = self.split_ratio(self.split.pos);
                self.w_is = self.clutch_drag(self.w_cs * i_sp, idle, dt, i_sp);
                self.w_cs = self.w_is / i_sp;
                self.chamber_only(t0, dt, u);
            }
            _ => {
                self.w_engine = idle;
                // free fly or waiting in neutral
                if let DogState::Flying { t_start } = self.dog {
                    let t1 = t_start + self.p.dog.t_fly_s;
                    if now >= t1 - 1e-9 {
                        let d1 = (t1 - t0).clamp(0.0, dt);
                        self.free_input(t0, d1, u);
                        *contact = Some(self.start_contact(t1, u));
                        let rest = dt - d1;
                        self.contact_step(now, rest);
                    } else {
                        self.free_input(t0, dt, u);
                    }
                } else {
                    self.free_input(t0, dt, u);
                }
            }
        }
        if matches!(self.dog, DogState::Contact { .. }) && contact.is_none() {
            self.contact_step(now, dt);
        }
        self.sequence(now, inp);
    }

    fn start_contact(&mut self, t1: f64, u: f64) -> Contact {
        let g = self.gear(self.target).expect("target gear valid");
        let w2 = g.i_ra * self.w_os;
        let dw1 = self.w_cs / g.i_ma - w2;
        let (c, trace) = dog::contact(
            &self.p,
            &g,
            self.cfg.rig,
            w2,
            dw1,
            self.p_csb,
            u,
            t1,
            self.attempts + 1,
            self.cfg.torsional_stiffness_nm_rad,
            &mut self.rng,
        );
        self.dog = DogState::Contact {
            t1,
            c: c.clone(),
            trace: Box::new(trace),
        };
        c
    }

    /// Follow the contact-phase trace; finish with engagement or a tooth-on-tooth.
    fn contact_step(&mut self, now: f64, _dt: f64) {
        let DogState::Contact { t1, c, trace } = &self.dog else {
            return;
        };
        let g = self.gear(self.target).expect("target gear valid");
        let tau = now - t1;
        let t_end = c.t_phase_s;
        let n = trace.t_s.len();
        if n > 0 {
            let t_first = trace.t_s[0];
            let k = trace
                .t_s
                .partition_point(|&t| t - t_first <= tau.min(t_end))
                .clamp(1, n)
                - 1;
            self.w_cs = (trace.w1_rad_s[k] * g.i_ma).max(0.0);
            self.p_csb = trace.p_pa[k];
        }
        let split_i = self.split_ratio(self.split.pos);
        self.w_is = split_i * self.w_cs;
        if c.engaged && tau >= t_end {
            // teeth in the slots: the two sides lock (momentum), the bench drive holds its speed
            let (j1, j2) = (self.p.j1(&g), self.p.j2(&g, self.cfg.rig));
            let w_common = (j1 * c.w1_end_rad_s + j2 * c.w2_end_rad_s) / (j1 + j2);
            if self.cfg.rig == Rig::Vehicle {
                self.w_os = w_common / g.i_ra;
            }
            self.w_cs = g.i_ma * g.i_ra * self.w_os;
            self.w_is = g.i_sp * self.w_cs;
            self.p_csb = c.p_end_pa;
            self.main.pos = main_pos_of(&self.p, &g);
            self.main.target = self.main.pos;
            self.current = self.target;
            self.dog = DogState::Idle;
            self.set_phase(ShiftPhase::Engaged, now);
        } else if !c.engaged && tau >= t_end.max(self.cfg.tot_detect_s) {
            self.w_cs = (c.w1_end_rad_s * g.i_ma).max(0.0);
            self.p_csb = chamber::advance(
                &self.p.pneumatics,
                c.p_end_pa,
                self.duty,
                (tau - t_end).max(0.0),
            );
            self.w_is = split_i * self.w_cs;
            self.dog = DogState::Retracting { t_start: now };
            self.set_phase(ShiftPhase::ToothOnTooth, now);
        }
    }

    /// The shift sequencer (GBX_STATUS ShiftPhase).
    fn sequence(&mut self, now: f64, inp: &PlantInputs) {
        match self.phase {
            ShiftPhase::InGear | ShiftPhase::NotAvailable => {}
            ShiftPhase::OpeningClutch => {
                if self.clutch.done() && self.clutch.pos >= 1.0 - 1e-9 {
                    if self.current != 0 {
                        self.current = 0;
                        self.main.go(0.0);
                        self.set_phase(ShiftPhase::ToNeutral, now);
                    } else {
                        self.start_stages(now);
                    }
                }
            }
            ShiftPhase::ToNeutral => {
                if self.main.done() {
                    self.start_stages(now);
                }
            }
            ShiftPhase::InNeutral => {
                if self.target == 0 {
                    self.clutch.go(0.0);
                    self.set_phase(ShiftPhase::ClosingClutch, now);
                } else if self.split.done() && self.range.done() {
                    self.set_phase(ShiftPhase::WaitingForDog, now);
                    self.split_from_ratio = self.split_ratio(self.split.pos);
                }
            }
            ShiftPhase::WaitingForDog => {
                if inp.dog_enable {
                    self.dog = DogState::Flying { t_start: now };
                    self.set_phase(ShiftPhase::DogMoving, now);
                }
            }
            ShiftPhase::DogMoving => {}
            ShiftPhase::Engaged => {
                if now - self.phase_t >= self.cfg.stroke_after_engage_s - 1e-9 {
                    self.clutch.go(0.0);
                    self.set_phase(ShiftPhase::ClosingClutch, now);
                }
            }
            ShiftPhase::ToothOnTooth => {
                if let DogState::Retracting { t_start } = self.dog {
                    if now - t_start >= self.cfg.dog_retract_s - 1e-9 {
                        self.attempts += 1;
                        if self.attempts < self.cfg.max_attempts {
                            self.dog = DogState::Idle;
                            self.set_phase(ShiftPhase::WaitingForDog, now);
                        }
                    }
                }
            }
            ShiftPhase::ClosingClutch => {
                if self.clutch.done() && self.clutch.pos <= 1e-9 {
                    self.set_phase(ShiftPhase::InGear, now);
                }
            }
        }
    }

    fn start_stages(&mut self, now: f64) {
        if self.target != 0 {
            self.split.go(split_pos_of(self.target));
            self.range.go(range_pos_of(self.target));
        }
        self.set_phase(ShiftPhase::InNeutral, now);
    }

    /// Sensor outputs now.
    fn outputs(&self, now: f64, contact: Option<Contact>) -> PlantOutputs {
        PlantOutputs {
            t_s: now,
            w_is_rad_s: self.w_is,
            w_os_rad_s: self.w_os,
            p_sensor_pa: self.cfg.pressure_sensor.then_some(self.p_csb),
            clutch_pos_pct: 100.0 * self.clutch.pos,
            requested_gear: self.target,
            current_gear: self.current,
            phase: self.phase,
            split_shifting: self.split.moving(),
            range_shifting: self.range.moving(),
            main_pos: self.main.pos,
            split_pos: self.split.pos,
            range_pos: self.range.pos,
            contact,
            p_true_pa: self.p_csb,
            w_engine_rad_s: self.w_engine,
        }
    }

    /// Attempts (face contacts) made in the current shift.
    pub fn attempts(&self) -> u32 {
        self.attempts
    }
}

/// Convert plant outputs to synchronizer inputs (what the gateway would decode from GBX_* frames).
pub fn to_sync_inputs(o: &PlantOutputs) -> dogsync_sync::SyncInputs {
    dogsync_sync::SyncInputs {
        w_is_rad_s: o.w_is_rad_s,
        w_os_rad_s: o.w_os_rad_s,
        p_sensor_pa: o.p_sensor_pa,
        requested_gear: o.requested_gear,
        current_gear: o.current_gear,
        phase: o.phase,
        split_shifting: o.split_shifting,
        range_shifting: o.range_shifting,
        split_pos: o.split_pos,
        range_pos: o.range_pos,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `x` seconds as the plant's clock.
    fn secs(x: f64) -> Duration {
        Duration::from_secs_f64(x)
    }

    fn run_to(pl: &mut Plant, t: &mut f64, until: f64, inp: &PlantInputs) -> PlantOutputs {
        let mut o = pl.step(secs(*t), inp);
        while *t < until - 1e-9 {
            *t += 0.01;
            o = pl.step(secs(*t), inp);
        }
        o
    }

    #[test]
    fn launch_sequence_phases_and_free_input_decelerates_under_the_brake() {
        let p = Params::thesis();
        let cfg = PlantConfig {
            pressure_sensor: true,
            ..Default::default()
        };
        let mut pl = Plant::new(
            &p,
            cfg,
            Initial::Neutral {
                gear_positions: 1,
                w_os_rad_s: 0.0,
            },
        )
        .unwrap();
        let mut t = 0.0;
        let o = pl.step(secs(t), &PlantInputs::default());
        assert_eq!((o.phase, o.current_gear), (ShiftPhase::InGear, 0));
        assert!((o.w_is_rad_s - p.idle_rad_s()).abs() < 1e-9);
        let req = PlantInputs {
            requested_gear: 1,
            ..Default::default()
        };
        let o = run_to(&mut pl, &mut t, 0.05, &req);
        assert_eq!(o.phase, ShiftPhase::OpeningClutch);
        assert!(o.clutch_pos_pct > 0.0 && o.clutch_pos_pct < 100.0);
        let o = run_to(&mut pl, &mut t, 0.2, &req);
        assert_eq!(
            o.phase,
            ShiftPhase::WaitingForDog,
            "already in neutral, stages in place"
        );
        // load for 0.3 s: the input shaft slows much faster than on losses alone
        let w_a = o.w_is_rad_s;
        let load = PlantInputs { duty: 1.0, ..req };
        let o = run_to(&mut pl, &mut t, 0.5, &load);
        let w_b = o.w_is_rad_s;
        assert!(o.p_sensor_pa.unwrap() > 8e5, "{:?}", o.p_sensor_pa);
        assert!(w_b < w_a - 20.0, "{w_a} -> {w_b}");
        assert_eq!(o.phase, ShiftPhase::WaitingForDog);
    }

    #[test]
    fn dog_flies_then_engages_or_sticks_and_retries() {
        let p = Params::thesis();
        let mut engaged = 0;
        let mut tot = 0;
        for seed in 0..12 {
            let cfg = PlantConfig {
                seed,
                rig: Rig::Bench,
                ..Default::default()
            };
            let mut pl = Plant::new(
                &p,
                cfg,
                Initial::Neutral {
                    gear_positions: 5,
                    w_os_rad_s: 0.0,
                },
            )
            .unwrap();
            let mut t = 0.0;
            let req = PlantInputs {
                requested_gear: 5,
                ..Default::default()
            };
            run_to(&mut pl, &mut t, 0.2, &req);
            // brake the input shaft down to a small mismatch, then exhaust and enable
            let mut o = run_to(&mut pl, &mut t, 0.2, &PlantInputs { duty: 1.0, ..req });
            for _ in 0..5 {
                t += 0.01;
                o = pl.step(secs(t), &PlantInputs { duty: 1.0, ..req });
            }
            while o.w_is_rad_s / (0.95 * 1.0526) > 9.0 || o.p_true_pa > 1.2e5 {
                t += 0.01;
                o = pl.step(secs(t), &req);
            }
            let go = PlantInputs {
                dog_enable: true,
                ..req
            };
            let t_en = t + 0.01;
            let mut c = None;
            for _ in 0..200 {
                t += 0.01;
                let o = pl.step(secs(t), &go);
                if o.contact.is_some() && c.is_none() {
                    assert!(
                        (t - t_en - p.dog.t_fly_s).abs() < 1e-6,
                        "contact after the fly time"
                    );
                    c = o.contact;
                }
                if o.phase == ShiftPhase::InGear && o.current_gear == 5 {
                    break;
                }
            }
            let c = c.expect("a contact");
            if c.engaged {
                engaged += 1;
            } else {
                tot += 1;
            }
            assert!(c.dw1_rad_s > 0.0 && c.dw1_rad_s < 9.0, "{c:?}");
        }
        // from low mismatch at low pressure some attempts engage, some stick (P < 1 there)
        assert!(
            engaged > 0 && engaged + tot == 12,
            "engaged {engaged}, tot {tot}"
        );
    }

    #[test]
    fn upshift_with_range_takes_the_range_time_in_neutral() {
        let p = Params::thesis();
        let mut pl = Plant::new(
            &p,
            PlantConfig::default(),
            Initial::InGear {
                gear: 5,
                w_os_rad_s: 40.0,
            },
        )
        .unwrap();
        let mut t = 0.0;
        let o = pl.step(
            secs(t),
            &PlantInputs {
                requested_gear: 5,
                ..Default::default()
            },
        );
        let g5 = p.gear(5).unwrap();
        assert!((o.w_is_rad_s - g5.total() * 40.0).abs() < 1e-9);
        let req = PlantInputs {
            requested_gear: 7,
            ..Default::default()
        };
        let mut t_neutral = None;
        let mut t_wait = None;
        for _ in 0..200 {
            t += 0.01;
            let o = pl.step(secs(t), &req);
            if o.phase == ShiftPhase::InNeutral && t_neutral.is_none() {
                t_neutral = Some(t);
                assert!(o.range_shifting && !o.split_shifting && o.current_gear == 0);
            }
            if o.phase == ShiftPhase::WaitingForDog {
                t_wait = Some(t);
                assert!((o.range_pos - 1.0).abs() < 1e-12);
                break;
            }
        }
        let dt = t_wait.unwrap() - t_neutral.unwrap();
        assert!((dt - 0.4).abs() < 0.011, "range took {dt}");
        assert!(PlantConfig {
            split_s: -1.0,
            ..Default::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn clutch_closing_in_neutral_drags_the_stopped_input_shaft_up_to_idle_without_a_jump() {
        // Standing in gear 1, input shaft stopped; neutral requested: the clutch opens, the main
        // shaft goes to neutral, the clutch closes and drags the input shaft to low idle.
        let p = Params::thesis();
        let idle = p.idle_rad_s();
        let run = |torque: f64| {
            let cfg = PlantConfig {
                clutch_torque_nm: torque,
                ..Default::default()
            };
            let mut pl = Plant::new(
                &p,
                cfg,
                Initial::InGear {
                    gear: 1,
                    w_os_rad_s: 0.0,
                },
            )
            .unwrap();
            let req = PlantInputs::default(); // requested gear 0
            let mut t = 0.0;
            let mut trace = Vec::new();
            for _ in 0..150 {
                t += 0.01;
                let o = pl.step(secs(t), &req);
                trace.push((t, o.w_is_rad_s, o.clutch_pos_pct, o.current_gear));
            }
            trace
        };
        let tr = run(2000.0);
        assert_eq!(tr[0].1, 0.0);
        let max_step = tr
            .windows(2)
            .map(|w| (w[1].1 - w[0].1).abs())
            .fold(0.0, f64::max);
        // J = 0.1 + 0.0182 + 0.1936 / i_sp² ≈ 0.33 kg m²: at most 2000/0.33·0.01 ≈ 60 rad/s per
        // 10 ms at full closure, far less while the capacity grows; the gateway's plausibility
        // limit is 500 rpm = 52 rad/s per frame.
        assert!(max_step < 0.6 * idle, "step {max_step} rad/s");
        assert!(max_step > 0.05 * idle, "the clutch does drag: {max_step}");
        let (t_idle, ..) = *tr
            .iter()
            .find(|x| (x.1 - idle).abs() < 1e-9)
            .expect("reaches idle");
        let t_closing = tr.iter().find(|x| x.3 == 0 && x.2 < 100.0).unwrap().0;
        assert!(
            t_idle > t_closing + 0.02 && t_idle < t_closing + 0.3,
            "{t_idle} {t_closing}"
        );
        // monotone, never above idle
        assert!(tr
            .windows(2)
            .all(|w| w[1].1 >= w[0].1 - 1e-12 && w[1].1 <= idle + 1e-9));
        // a weaker clutch takes longer
        let weak = run(500.0);
        let t_weak = weak
            .iter()
            .find(|x| (x.1 - idle).abs() < 1e-9)
            .expect("weak reaches idle")
            .0;
        assert!(t_weak > t_idle + 0.02, "{t_weak} vs {t_idle}");
    }

    #[test]
    fn driving_in_gear_accelerates_the_vehicle_up_to_the_engine_limit() {
        let p = Params::thesis();
        let cfg = PlantConfig {
            drive_accel_m_s2: 1.0,
            drive_max_engine_rpm: 1500.0,
            ..PlantConfig::default()
        };
        let mut pl = Plant::new(
            &p,
            cfg,
            Initial::InGear {
                gear: 3,
                w_os_rad_s: 0.0,
            },
        )
        .unwrap();
        let inp = PlantInputs {
            requested_gear: 3,
            ..Default::default()
        };
        let mut t = 0.0;
        let o = run_to(&mut pl, &mut t, 1.0, &inp);
        // 1 m/s² for 1 s: 1 m/s at the wheel → ω_os = v i_fd / r_wh
        let want = 1.0 * p.inertia.i_fd / p.inertia.r_wh_m;
        assert!(
            (o.w_os_rad_s - want).abs() < 1e-6,
            "{} vs {want}",
            o.w_os_rad_s
        );
        // the clutch slips below low idle: the engine stays at idle
        assert!((o.w_engine_rad_s - p.idle_rad_s()).abs() < 1e-9);
        let o = run_to(&mut pl, &mut t, 20.0, &inp);
        let g = p.gear(3).unwrap();
        let w_max = dogsync_physics::params::rpm_to_rad_s(1500.0) / g.total();
        assert!(
            (o.w_os_rad_s - w_max).abs() < 1e-9,
            "held at the engine limit"
        );
        assert!((o.w_engine_rad_s - dogsync_physics::params::rpm_to_rad_s(1500.0)).abs() < 1e-6);
        // default: no drive, the speed is kept (as in `sim`)
        let mut pl = Plant::new(
            &p,
            PlantConfig::default(),
            Initial::InGear {
                gear: 3,
                w_os_rad_s: 5.0,
            },
        )
        .unwrap();
        let mut t = 0.0;
        assert_eq!(run_to(&mut pl, &mut t, 1.0, &inp).w_os_rad_s, 5.0);
    }
}
