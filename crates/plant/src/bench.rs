//! Bench-session generator: the gearbox on the test bench in neutral, output shaft held (or turning),
//! spin-ups with the clutch closed, coast-downs and brake pulses with the clutch open (thesis Section
//! 2.3.2), sampled like the I/O unit does (10 ms GBX_SENSORS, GW_CSB_CMD), with noise, quantisation and
//! timestamp jitter.
//!
//! This is part of dogsync's own plant. Its hidden effects (`[effects]` of a scenario file) are physical
//! extensions of the thesis model that the diagnosis has to find from the recording alone; nothing in
//! `dogsync_diagnose` reads this configuration.
//!
//! Pure core: [`generate`] returns the frames as values; writing them as a candump log is done by
//! [`to_candump`] through the CAN codec.

use dogsync_base::rng::Rng;
use dogsync_physics::numerical::Interval;
use dogsync_physics::params::{rad_s_to_rpm, rpm_to_rad_s, Params};
use dogsync_physics::pneumatics::psi;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use dogsync_can::wire::BenchFrame;
pub use dogsync_physics::effects::{
    DpPa, EffectError, HiddenEffects, Leak, QuadraticDrag, Ripple, Tau, Torque, ValveDeadTime,
};

/// Errors of the bench-session generator.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The scenario file could not be read.
    #[error("cannot read bench scenario {path}")]
    Read {
        /// The scenario file.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The scenario file is not valid TOML of the scenario schema.
    #[error("invalid bench scenario {path}")]
    Parse {
        /// The scenario file.
        path: String,
        /// The TOML error, naming the key.
        source: toml::de::Error,
    },
    /// A value of the scenario is out of range.
    #[error("invalid bench scenario {path}: {problem}")]
    Invalid {
        /// The scenario file.
        path: String,
        /// Which value and the rule it breaks.
        problem: BenchProblem,
    },
    /// The scenario's hidden effects are out of range.
    #[error("invalid bench scenario {path}: {problem}")]
    Effect {
        /// The scenario file.
        path: String,
        /// Which effect parameter and why.
        problem: EffectError,
    },
    /// A frame could not be encoded.
    #[error("cannot encode bench frame at t = {t_s} s")]
    Encode {
        /// Session time of the frame (s).
        t_s: f64,
        /// Why the codec refused it.
        #[source]
        source: dogsync_can::codec::CodecError,
    },
    /// A frame's session time is negative or not finite.
    #[error("cannot encode bench frame at t = {t_s} s: negative time stamp")]
    TimeStamp {
        /// Session time of the frame (s).
        t_s: f64,
    },
}

/// A bench-scenario value that breaks its rule: the key, the value as read and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BenchProblem {
    /// A number outside its interval (`(1, 3600]`, `[0, 0.004]`, …).
    #[error("{key} = {value} must be in {range}")]
    OutOfRange {
        /// The dotted key (`session.duration_s`).
        key: &'static str,
        /// The value read, in the key's unit.
        value: f64,
        /// The interval it must be in.
        range: Interval,
    },
    /// A choice that is none of the allowed words.
    #[error("{key} = {value:?} must be \"low\" or \"high\"")]
    Split {
        /// The dotted key (`session.split`).
        key: &'static str,
        /// The value read.
        value: String,
    },
    /// A `[lo, hi]` pair that is not increasing within its interval.
    #[error("{key} = {value:?} must be increasing within {range}")]
    PairOutside {
        /// The dotted key (`session.spinup_rpm`).
        key: &'static str,
        /// The pair read, in the key's unit.
        value: [f64; 2],
        /// The interval both must be in.
        range: Interval,
    },
    /// A `[lo, hi]` count pair that is not increasing.
    #[error("{key} = {value:?} must be increasing")]
    CountsDecreasing {
        /// The dotted key (`session.pulses_per_coast`).
        key: &'static str,
        /// The pair read.
        value: [u32; 2],
    },
    /// A value that must be finite and not negative.
    #[error("{key} = {value} must be finite and >= 0")]
    Negative {
        /// The dotted key (`truth.a_nm`).
        key: &'static str,
        /// The value read, in the key's unit.
        value: f64,
    },
}

/// The session schedule.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Session {
    /// Seed of every random choice (schedule, noise, jitter).
    pub seed: u64,
    /// Length of the recording.
    pub duration_s: f64,
    /// Whether a chamber pressure sensor is fitted (else 0xFFFF is sent).
    pub pressure_sensor: bool,
    /// Split position during the session: "low" (i_sp of gear 1) or "high" (gear 2).
    pub split: String,
    /// Range of spin-up target input shaft speeds.
    pub spinup_rpm: [f64; 2],
    /// Range of brake pulse lengths (commanded load time).
    pub pulse_ms: [f64; 2],
    /// Brake pulses per open-clutch stretch (inclusive range).
    pub pulses_per_coast: [u32; 2],
    /// Every n-th open-clutch stretch coasts down to standstill (0: never).
    pub standstill_every: u32,
    /// Output shaft speed; 0 = held. When turning it is re-accelerated during every spin-up.
    pub output_rpm: f64,
}

impl Default for Session {
    fn default() -> Self {
        Session {
            seed: 1,
            duration_s: 60.0,
            pressure_sensor: true,
            split: "low".into(),
            spinup_rpm: [900.0, 1900.0],
            pulse_ms: [40.0, 400.0],
            pulses_per_coast: [1, 3],
            standstill_every: 3,
            output_rpm: 0.0,
        }
    }
}

/// Sensor imperfections.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    /// White noise on the speed sensors (before the 0.125 rpm quantisation).
    pub speed_noise_rpm: f64,
    /// White noise on the pressure sensor (before the 0.05 kPa quantisation).
    pub pressure_noise_kpa: f64,
    /// Sampling instant scatter around the 10 ms grid (uniform ±).
    pub sample_jitter_s: f64,
    /// Scatter of the logged time stamp around the true frame time (uniform ±).
    pub stamp_jitter_s: f64,
}

impl Default for Sensors {
    fn default() -> Self {
        Sensors {
            speed_noise_rpm: 0.5,
            pressure_noise_kpa: 0.3,
            sample_jitter_s: 0.0005,
            stamp_jitter_s: 0.00005,
        }
    }
}

/// True values that differ from `config/gearbox.toml` (identification has to find them). Unset = config.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Truth {
    /// True friction loss constant a (N m).
    pub a_nm: Option<f64>,
    /// True friction loss linear coefficient b [N m s/rad].
    pub b_nms_rad: Option<f64>,
    /// True brake torque constant c_csb [N m/Pa].
    pub c_csb_nm_pa: Option<f64>,
    /// True equivalent load cross-section A_load (m²).
    pub a_load_m2: Option<f64>,
    /// True equivalent exhaust cross-section A_exh (m²).
    pub a_exh_m2: Option<f64>,
}

/// A bench scenario file: `[session]`, `[sensors]`, `[truth]`, `[effects]`.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BenchConfig {
    /// The session schedule (`[session]`).
    pub session: Session,
    /// The I/O unit's sensors (`[sensors]`).
    pub sensors: Sensors,
    /// True parameters that differ from the configuration (`[truth]`).
    pub truth: Truth,
    /// Hidden effects (`[effects]`).
    pub effects: HiddenEffects,
}

impl BenchConfig {
    /// Parse a scenario from TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, BenchError> {
        let c: BenchConfig = toml::from_str(text).map_err(|e| BenchError::Parse {
            path: origin.into(),
            source: e,
        })?;
        c.validate(origin)?;
        Ok(c)
    }

    /// Read a scenario file.
    pub fn load(path: &Path) -> Result<Self, BenchError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| BenchError::Read {
            path: name.clone(),
            source: e,
        })?;
        Self::from_toml_str(&text, &name)
    }

    fn validate(&self, origin: &str) -> Result<(), BenchError> {
        let bad = |problem: BenchProblem| {
            Err(BenchError::Invalid {
                path: origin.into(),
                problem,
            })
        };
        let s = &self.session;
        if !(s.duration_s.is_finite() && s.duration_s > 1.0 && s.duration_s <= 3600.0) {
            return bad(BenchProblem::OutOfRange {
                key: "session.duration_s",
                value: s.duration_s,
                range: Interval::open_closed(1.0, 3600.0),
            });
        }
        if s.split != "low" && s.split != "high" {
            return bad(BenchProblem::Split {
                key: "session.split",
                value: s.split.clone(),
            });
        }
        if !(s.spinup_rpm[0] > 100.0
            && s.spinup_rpm[1] >= s.spinup_rpm[0]
            && s.spinup_rpm[1] < 3000.0)
        {
            return bad(BenchProblem::PairOutside {
                key: "session.spinup_rpm",
                value: s.spinup_rpm,
                range: Interval::open(100.0, 3000.0),
            });
        }
        if !(s.pulse_ms[0] >= 10.0 && s.pulse_ms[1] >= s.pulse_ms[0] && s.pulse_ms[1] <= 2000.0) {
            return bad(BenchProblem::PairOutside {
                key: "session.pulse_ms",
                value: s.pulse_ms,
                range: Interval::closed(10.0, 2000.0),
            });
        }
        if s.pulses_per_coast[1] < s.pulses_per_coast[0] {
            return bad(BenchProblem::CountsDecreasing {
                key: "session.pulses_per_coast",
                value: s.pulses_per_coast,
            });
        }
        if !(s.output_rpm >= 0.0 && s.output_rpm < 3000.0) {
            return bad(BenchProblem::OutOfRange {
                key: "session.output_rpm",
                value: s.output_rpm,
                range: Interval::closed_open(0.0, 3000.0),
            });
        }
        let n = &self.sensors;
        for (key, value, hi) in [
            ("sensors.speed_noise_rpm", n.speed_noise_rpm, 100.0),
            ("sensors.pressure_noise_kpa", n.pressure_noise_kpa, 100.0),
            ("sensors.sample_jitter_s", n.sample_jitter_s, 0.004),
            ("sensors.stamp_jitter_s", n.stamp_jitter_s, 0.004),
        ] {
            if !(value.is_finite() && (0.0..=hi).contains(&value)) {
                return bad(BenchProblem::OutOfRange {
                    key,
                    value,
                    range: Interval::closed(0.0, hi),
                });
            }
        }
        let t = &self.truth;
        for (key, v) in [
            ("truth.a_nm", t.a_nm),
            ("truth.b_nms_rad", t.b_nms_rad),
            ("truth.c_csb_nm_pa", t.c_csb_nm_pa),
            ("truth.a_load_m2", t.a_load_m2),
            ("truth.a_exh_m2", t.a_exh_m2),
        ] {
            if let Some(value) = v {
                if !(value.is_finite() && value >= 0.0) {
                    return bad(BenchProblem::Negative { key, value });
                }
            }
        }
        self.effects
            .validate("effects")
            .map_err(|problem| BenchError::Effect {
                path: origin.into(),
                problem,
            })?;
        Ok(())
    }
}

/// What the generator did (for logs and tests; never given to the diagnosis).
#[derive(Debug, Clone, Default)]
pub struct SessionSummary {
    /// Spin-ups with the clutch closed.
    pub spinups: usize,
    /// Brake pulses.
    pub pulses: usize,
    /// Stretches at standstill.
    pub standstills: usize,
}

/// Planned actions on the time line.
#[derive(Debug, Clone, Copy)]
enum Phase {
    /// Clutch closed, engine drives the input shaft towards `target` rad/s (countershaft).
    SpinUp { until: f64, target: f64 },
    /// Clutch open, command `duty` (0 or 1) until `until`.
    Open { until: f64, duty: f64 },
}

fn quantise(x: f64, lsb: f64) -> f64 {
    (x / lsb).round() * lsb
}

/// True state of the bench.
struct State {
    w_cs: f64,
    p: f64,
    /// Chamber gas temperature (thermal_chamber only).
    temp: f64,
    w_os: f64,
    /// Sensor-side first-order states.
    p_meas: f64,
    w_meas: f64,
    wos_meas: f64,
}

/// Generate a bench session (eq 37, 38 with the brake, 39–44 chamber, plus the hidden effects): frames in
/// time order, plus a summary.
pub fn generate(p: &Params, cfg: &BenchConfig) -> (Vec<BenchFrame>, SessionSummary) {
    let s = &cfg.session;
    let e = &cfg.effects;
    let mut rng = Rng::new(s.seed);
    let gear = p
        .gear(if s.split == "high" { 2 } else { 1 })
        .expect("gears 1 and 2 exist");
    let i_sp = gear.i_sp;
    let j = p.j_cs_red(&gear);
    let mut pn = p.pneumatics.clone();
    let t = &cfg.truth;
    let a = t.a_nm.unwrap_or(p.losses.a_nm);
    let b = t.b_nms_rad.unwrap_or(p.losses.b_nms_rad);
    let c_csb = t.c_csb_nm_pa.unwrap_or(p.losses.c_csb_nm_pa);
    pn.a_load_m2 = t.a_load_m2.unwrap_or(pn.a_load_m2);
    pn.a_exh_m2 = t.a_exh_m2.unwrap_or(pn.a_exh_m2);
    let p_amb = pn.p_amb_pa;
    let p_sup = pn.p_sup_pa
        + e.supply_pressure_offset
            .as_ref()
            .map(|x| x.dp_pa)
            .unwrap_or(0.0);
    let c2 = e.quadratic_drag.as_ref().map(|x| x.c_nms2).unwrap_or(0.0);
    let dp_pre = e.spring_preload.as_ref().map(|x| x.dp_pa).unwrap_or(0.0);
    let a_leak = e.chamber_leak.as_ref().map(|x| x.area_m2).unwrap_or(0.0);
    let tau_th = e.thermal_chamber.as_ref().map(|x| x.tau_s);
    let tau_p = e
        .pressure_sensor_lag
        .as_ref()
        .map(|x| x.tau_s)
        .unwrap_or(0.0);
    let tau_w = e.speed_sensor_lag.as_ref().map(|x| x.tau_s).unwrap_or(0.0);
    let (dead_load, dead_exh) = e
        .valve_dead_time
        .as_ref()
        .map(|x| (x.load_s, x.exhaust_s))
        .unwrap_or((0.0, 0.0));
    let t_load = e
        .output_shaft_load
        .as_ref()
        .map(|x| x.torque_nm)
        .unwrap_or(0.0);
    let (rip_a, rip_n) = e
        .countershaft_ripple
        .as_ref()
        .map(|x| (x.amplitude_nm, x.per_rev))
        .unwrap_or((0.0, 0.0));
    let mut theta = 0.0f64;
    // J2 is the output side referred to the sliding dog (model.md "Reduced inertias"); the output shaft
    // turns i_ra times slower, so a torque on it sees J2 · i_ra²
    let j_os = p.inertia.j2_bench_kgm2 * p.gear(1).map_or(1.0, |g| g.i_ra * g.i_ra);
    let w_os_set = rpm_to_rad_s(s.output_rpm);

    // ---- schedule ----
    let mut plan: Vec<Phase> = Vec::new();
    let mut summary = SessionSummary::default();
    let mut tt = 0.0;
    let mut stretch = 0u32;
    // start with the clutch open for a moment at standstill → first spin-up
    plan.push(Phase::Open {
        until: 0.3,
        duty: 0.0,
    });
    tt += 0.3;
    while tt < s.duration_s {
        let target = rpm_to_rad_s(rng.range(s.spinup_rpm[0], s.spinup_rpm[1])) / i_sp;
        let dur = rng.range(1.2, 2.0);
        tt += dur;
        plan.push(Phase::SpinUp { until: tt, target });
        summary.spinups += 1;
        stretch += 1;
        // open clutch: settle, then pulses separated by coasts
        tt += rng.range(0.3, 0.6);
        plan.push(Phase::Open {
            until: tt,
            duty: 0.0,
        });
        let n = s.pulses_per_coast[0]
            + (rng.uniform() * (s.pulses_per_coast[1] - s.pulses_per_coast[0] + 1) as f64) as u32;
        let n = n.min(s.pulses_per_coast[1]);
        // crude speed estimate for planning: coast with the loss law, brake at ≈ 250 rad/s²
        let coast = |w: f64, d: f64| ((w + a / b) * (-b * d / j).exp() - a / b).max(0.0);
        let mut w_est = coast(target, tt - plan_until(plan.last().expect("plan")));
        w_est = w_est.min(target);
        for _ in 0..n {
            if w_est < 40.0 {
                break;
            }
            let mut pulse = (rng.range(s.pulse_ms[0], s.pulse_ms[1]) / 10.0).round() * 0.010;
            // keep some speed for what follows (the bench operator does not brake to a stop)
            pulse = pulse
                .min(((0.6 * w_est / 250.0) / 0.010).floor() * 0.010)
                .max(0.04);
            tt += pulse;
            plan.push(Phase::Open {
                until: tt,
                duty: 1.0,
            });
            summary.pulses += 1;
            w_est = (w_est - 250.0 * pulse).max(0.0);
            let gap = rng.range(0.6, 1.3);
            tt += gap;
            w_est = coast(w_est, gap);
            plan.push(Phase::Open {
                until: tt,
                duty: 0.0,
            });
        }
        if s.standstill_every > 0 && stretch.is_multiple_of(s.standstill_every) {
            // coast to rest, then a short standstill
            let t_stop = j / b * (1.0 + b * w_est / a).ln();
            tt += t_stop + 1.0;
            summary.standstills += 1;
        } else {
            tt += rng.range(0.5, 1.5);
        }
        plan.push(Phase::Open {
            until: tt,
            duty: 0.0,
        });
    }

    // ---- integration ----
    let dt = 1e-4;
    let n_steps = (s.duration_s / dt).round() as usize;
    let mut st = State {
        w_cs: 0.0,
        p: p_amb,
        temp: pn.t_sup_k,
        w_os: w_os_set,
        p_meas: p_amb,
        w_meas: 0.0,
        wos_meas: w_os_set,
    };
    let mut frames = Vec::new();
    let mut k_plan = 0usize;
    // command history as the valve sees it: (time received, duty)
    let mut cmd_duty = 0.0; // last command sent
    let mut valve_events: Vec<(f64, f64)> = vec![(f64::NEG_INFINITY, 0.0)];
    let mut valve_u;
    let mut ev_idx = 0usize;
    let mut next_sensor = 0.010;
    let mut next_sensor_sample = next_sensor + rng.range(-1.0, 1.0) * cfg.sensors.sample_jitter_s;
    let mut next_cmd = 0.005;
    let mut next_status = 0.007;
    let sigma_w = cfg.sensors.speed_noise_rpm;
    let sigma_p = cfg.sensors.pressure_noise_kpa;
    let jit = cfg.sensors.stamp_jitter_s;
    let kappa = pn.kappa;
    let r_gas = pn.r_gas_j_kgk;
    let v = pn.v_csb_m3;
    let t_sup = pn.t_sup_k;
    for step in 0..n_steps {
        let now = step as f64 * dt;
        while k_plan + 1 < plan.len() && now >= plan_until(&plan[k_plan]) {
            k_plan += 1;
        }
        let phase = plan[k_plan];
        let (clutch_closed, duty) = match phase {
            Phase::SpinUp { .. } => (true, 0.0),
            Phase::Open { duty, .. } => (false, duty),
        };
        if now >= next_sensor_sample {
            let w_rpm = rad_s_to_rpm(st.w_meas * i_sp) + sigma_w * rng.normal();
            let wos_rpm = rad_s_to_rpm(st.wos_meas)
                + sigma_w * rng.normal() * (s.output_rpm > 0.0) as u8 as f64;
            let pk = st.p_meas / 1000.0 + sigma_p * rng.normal();
            frames.push(BenchFrame::Sensors {
                t_s: now + rng.range(-jit, jit),
                input_rpm: quantise(w_rpm.clamp(0.0, 8191.0), 0.125),
                output_rpm: quantise(wos_rpm.clamp(0.0, 8191.0), 0.125),
                pressure_kpa: if s.pressure_sensor {
                    Some(quantise(pk.clamp(0.0, 3000.0), 0.05))
                } else {
                    None
                },
                clutch_pct: if clutch_closed { 0.0 } else { 100.0 },
            });
            next_sensor += 0.010;
            next_sensor_sample = next_sensor + rng.range(-1.0, 1.0) * cfg.sensors.sample_jitter_s;
        }
        // gateway command frame (10 ms): the duty in force now
        if now >= next_cmd {
            cmd_duty = duty;
            let delay = if duty > valve_events.last().map(|x| x.1).unwrap_or(0.0) {
                dead_load
            } else {
                dead_exh
            };
            if (duty - valve_events.last().map(|x| x.1).unwrap_or(0.0)).abs() > 1e-9 {
                valve_events.push((now + delay, duty));
            }
            frames.push(BenchFrame::Cmd {
                t_s: now + rng.range(-jit, jit),
                duty_pct: quantise(cmd_duty * 100.0, 0.4),
            });
            next_cmd += 0.010;
        }
        if now >= next_status {
            frames.push(BenchFrame::Status {
                t_s: now + rng.range(-jit, jit),
                split_high: s.split == "high",
            });
            next_status += 0.010;
        }
        while ev_idx + 1 < valve_events.len() && now >= valve_events[ev_idx + 1].0 {
            ev_idx += 1;
        }
        // valve position averaged over the step (a switch inside the step counts by its fraction)
        valve_u = valve_events[ev_idx].1;
        if ev_idx + 1 < valve_events.len() && valve_events[ev_idx + 1].0 < now + dt {
            let f = (valve_events[ev_idx + 1].0 - now) / dt;
            valve_u = f * valve_u + (1.0 - f) * valve_events[ev_idx + 1].1;
        }
        let prev = (st.p, st.w_cs, st.w_os);
        // ---- mechanics ----
        if clutch_closed {
            if let Phase::SpinUp { target, .. } = phase {
                st.w_cs += (target - st.w_cs) * (dt / 0.25);
            }
            // bench drive re-accelerates a turning output shaft
            st.w_os += (w_os_set - st.w_os) * (dt / 0.2);
        } else if st.w_os > 0.0 {
            st.w_os = (st.w_os - dt * t_load / j_os).max(0.0);
        }
        // ---- input side and chamber (Heun; thermal chamber: fine Euler steps) ----
        let pnl = dogsync_physics::params::Pneumatics {
            p_sup_pa: p_sup,
            ..pn.clone()
        };
        let mech = |w: f64, pr: f64| -> f64 {
            if clutch_closed || w <= 0.0 {
                return 0.0;
            }
            let tcsb = c_csb * (pr - p_amb - dp_pre).max(0.0);
            let ripple = rip_a * (rip_n * theta).sin();
            -(a + b * w + c2 * w * w + tcsb + ripple) / j
        };
        // flows: load from supply at T_sup; exhaust and leak from the chamber at its temperature
        let flows = |pr: f64, temp: f64| -> (f64, f64) {
            let th = if tau_th.is_some() {
                (t_sup / temp).sqrt()
            } else {
                1.0
            };
            let m_load = valve_u * pnl.a_load_m2 * p_sup * psi(&pnl, pr / p_sup);
            let m_out = if pr > p_amb {
                ((1.0 - valve_u) * pnl.a_exh_m2 + a_leak) * pr * psi(&pnl, p_amb / pr) * th
            } else {
                0.0
            };
            (m_load, m_out)
        };
        match tau_th {
            None => {
                let k = r_gas * t_sup / v;
                let (l1, o1) = flows(st.p, t_sup);
                let (dw1, dp1) = (mech(st.w_cs, st.p), k * (l1 - o1));
                let (we, pe) = ((st.w_cs + dt * dw1).max(0.0), st.p + dt * dp1);
                let (l2, o2) = flows(pe, t_sup);
                let (dw2, dp2) = (mech(we, pe), k * (l2 - o2));
                if !clutch_closed {
                    st.w_cs = (st.w_cs + 0.5 * dt * (dw1 + dw2)).max(0.0);
                }
                st.p += 0.5 * dt * (dp1 + dp2);
            }
            Some(tau) => {
                let sub = 10;
                let h = dt / sub as f64;
                for _ in 0..sub {
                    if !clutch_closed {
                        st.w_cs = (st.w_cs + h * mech(st.w_cs, st.p)).max(0.0);
                    }
                    let pr = st.p;
                    let (m_load, m_out) = flows(pr, st.temp);
                    // energy balance: d(m c_v T)/dt = c_p (T_sup ṁ_in − T ṁ_out) + wall heat
                    let m = pr * v / (r_gas * st.temp);
                    let dp = kappa * r_gas / v * (t_sup * m_load - st.temp * m_out);
                    let p_new = pr + h * dp;
                    let m_new = m + h * (m_load - m_out);
                    let temp_adi = p_new * v / (m_new * r_gas);
                    // wall heat exchange, exact relaxation of T towards T_sup at constant volume/mass
                    let temp_new = t_sup + (temp_adi - t_sup) * (-h / tau.max(1e-6)).exp();
                    st.p = p_new * temp_new / temp_adi;
                    st.temp = temp_new;
                }
            }
        }
        st.p = st.p.max(1000.0);
        theta += dt * st.w_cs;
        // ---- sensor dynamics: first-order lags, exact for inputs linear over the step ----
        let lag = |y: f64, x0: f64, x1: f64, tau: f64| -> f64 {
            if tau <= 0.0 {
                return x1;
            }
            let e = (-dt / tau).exp();
            x1 + (y - x0) * e - (x1 - x0) * tau / dt * (1.0 - e)
        };
        st.p_meas = lag(st.p_meas, prev.0, st.p, tau_p);
        st.w_meas = lag(st.w_meas, prev.1, st.w_cs, tau_w);
        st.wos_meas = lag(st.wos_meas, prev.2, st.w_os, tau_w);
    }
    let _ = cmd_duty;
    frames.sort_by(|x, y| x.t_s().total_cmp(&y.t_s()));
    (frames, summary)
}

/// Absolute time of the first frame in written logs (2023-12-13 12:00:00 UTC, as the contract's example).
pub const LOG_EPOCH_S: u64 = 1_702_468_800;

/// Encode the frames through the contract DBC codec (counters, checksums) as `candump -l` lines on
/// interface `iface`.
pub fn to_candump(frames: &[BenchFrame], iface: &str) -> Result<Vec<u8>, BenchError> {
    use dogsync_can::candump::format_line;
    use dogsync_can::wire::{GbxSensors, Wire, IO_UNIT_SA};
    let mut wire = Wire::contract();
    let mut out = Vec::with_capacity(frames.len() * 40);
    for f in frames {
        let t_s = f.t_s();
        let enc = |source: dogsync_can::codec::CodecError| BenchError::Encode { t_s, source };
        let frame = match f {
            BenchFrame::Sensors {
                input_rpm,
                output_rpm,
                pressure_kpa,
                clutch_pct,
                ..
            } => wire
                .encode_sensors(
                    IO_UNIT_SA,
                    &GbxSensors {
                        input_rpm: Some(*input_rpm),
                        output_rpm: Some(*output_rpm),
                        chamber_kpa: *pressure_kpa,
                        clutch_pct: Some(*clutch_pct),
                    },
                )
                .map_err(enc)?,
            BenchFrame::Status { split_high, .. } => wire
                .codec
                .encode_opt(
                    "GBX_STATUS",
                    &[
                        ("RequestedGear", Some(0.0)),
                        ("CurrentGear", Some(0.0)),
                        ("ShiftPhase", Some(3.0)),
                        ("SplitShifting", Some(0.0)),
                        ("RangeShifting", Some(0.0)),
                        ("MainShiftPosition", Some(0.0)),
                        ("SplitPosition", Some(if *split_high { 1.0 } else { -1.0 })),
                        ("RangePosition", Some(-1.0)),
                    ],
                )
                .map_err(enc)?,
            BenchFrame::Cmd { duty_pct, .. } => wire
                .codec
                .encode_opt(
                    "GW_CSB_CMD",
                    &[
                        ("CsbSolenoidDuty", Some(*duty_pct)),
                        ("DogEnable", Some(0.0)),
                        ("SyncMode", Some(0.0)),
                        ("SyncPhase", Some(0.0)),
                    ],
                )
                .map_err(enc)?,
        };
        if !(t_s >= 0.0 && t_s.is_finite()) {
            return Err(BenchError::TimeStamp { t_s });
        }
        let t =
            std::time::Duration::from_secs(LOG_EPOCH_S) + std::time::Duration::from_secs_f64(t_s);
        format_line(t, iface, &frame, &mut out);
    }
    Ok(out)
}

fn plan_until(p: &Phase) -> f64 {
    match p {
        Phase::SpinUp { until, .. } | Phase::Open { until, .. } => *until,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensors(frames: &[BenchFrame]) -> Vec<(f64, f64, Option<f64>, f64)> {
        frames
            .iter()
            .filter_map(|f| match f {
                BenchFrame::Sensors {
                    t_s,
                    input_rpm,
                    pressure_kpa,
                    clutch_pct,
                    ..
                } => Some((*t_s, *input_rpm, *pressure_kpa, *clutch_pct)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn session_has_spinups_pulses_and_quantised_10ms_frames() {
        let p = Params::thesis();
        let mut cfg = BenchConfig::default();
        cfg.session.duration_s = 20.0;
        let (frames, sum) = generate(&p, &cfg);
        assert!(sum.spinups >= 2 && sum.pulses >= 2, "{sum:?}");
        let s = sensors(&frames);
        assert!((1990..=2010).contains(&s.len()), "{}", s.len());
        for w in s.windows(2) {
            let d = w[1].0 - w[0].0;
            assert!((0.008..0.012).contains(&d), "sensor period {d}");
        }
        for (_, w, pk, _) in &s {
            assert!((w / 0.125 - (w / 0.125).round()).abs() < 1e-9);
            let pk = pk.unwrap();
            assert!((pk / 0.05 - (pk / 0.05).round()).abs() < 1e-6);
        }
        // input shaft reaches spin-up speeds, pressure rises during pulses
        let wmax = s.iter().map(|x| x.1).fold(0.0, f64::max);
        let pmax = s.iter().map(|x| x.2.unwrap()).fold(0.0, f64::max);
        assert!(wmax > 850.0 && wmax < 2000.0, "{wmax}");
        assert!(pmax > 250.0 && pmax < 905.0, "{pmax}");
    }

    #[test]
    fn coast_down_deceleration_matches_the_loss_law() {
        // noise-free: in the open-clutch stretches without brake, J dω/dt = −(a + b ω) (eq 37, 49)
        let p = Params::thesis();
        let mut cfg = BenchConfig::default();
        cfg.session.duration_s = 15.0;
        cfg.sensors = Sensors {
            speed_noise_rpm: 0.0,
            pressure_noise_kpa: 0.0,
            sample_jitter_s: 0.0,
            stamp_jitter_s: 0.0,
        };
        let (frames, _) = generate(&p, &cfg);
        let s = sensors(&frames);
        let g = p.gear(1).unwrap();
        let j = p.j_cs_red(&g);
        let mut checked = 0;
        for w in s.windows(3) {
            let all_open = w.iter().all(|x| x.3 == 100.0);
            let ambient = w.iter().all(|x| (x.2.unwrap() - 104.0).abs() < 0.1);
            if all_open && ambient && w[2].1 > 300.0 {
                let wcs = rpm_to_rad_s(w[1].1) / g.i_sp;
                let dw = rpm_to_rad_s(w[2].1 - w[0].1) / g.i_sp / (w[2].0 - w[0].0);
                let t_loss = -j * dw;
                let model = p.losses.a_nm + p.losses.b_nms_rad * wcs;
                assert!((t_loss - model).abs() < 0.05 * model, "{t_loss} vs {model}");
                checked += 1;
            }
        }
        assert!(checked > 50, "{checked}");
    }

    #[test]
    fn bad_scenario_values_are_named() {
        let e = BenchConfig::from_toml_str("[session]\nsplit = \"mid\"\n", "x.toml").unwrap_err();
        assert!(
            dogsync_base::error::Chain(&e)
                .to_string()
                .contains("session.split"),
            "{e}"
        );
        let e = BenchConfig::from_toml_str("[effects.chamber_leak]\narea_m2 = -1.0\n", "x.toml")
            .unwrap_err();
        assert!(
            dogsync_base::error::Chain(&e)
                .to_string()
                .contains("chamber_leak.area_m2"),
            "{e}"
        );
        let e = BenchConfig::from_toml_str("[effects.nonsense]\nx = 1\n", "x.toml").unwrap_err();
        assert!(
            dogsync_base::error::Chain(&e)
                .to_string()
                .contains("nonsense"),
            "{e}"
        );
    }

    #[test]
    fn range_problems_are_typed_and_read_as_before() {
        let cases = [
            (
                "[session]\nduration_s = 0.5\n",
                BenchProblem::OutOfRange {
                    key: "session.duration_s",
                    value: 0.5,
                    range: Interval::open_closed(1.0, 3600.0),
                },
                "session.duration_s = 0.5 must be in (1, 3600]",
            ),
            (
                "[session]\nspinup_rpm = [900.0, 800.0]\n",
                BenchProblem::PairOutside {
                    key: "session.spinup_rpm",
                    value: [900.0, 800.0],
                    range: Interval::open(100.0, 3000.0),
                },
                "session.spinup_rpm = [900.0, 800.0] must be increasing within (100, 3000)",
            ),
            (
                "[session]\npulses_per_coast = [3, 2]\n",
                BenchProblem::CountsDecreasing {
                    key: "session.pulses_per_coast",
                    value: [3, 2],
                },
                "session.pulses_per_coast = [3, 2] must be increasing",
            ),
            (
                "[sensors]\nsample_jitter_s = 0.01\n",
                BenchProblem::OutOfRange {
                    key: "sensors.sample_jitter_s",
                    value: 0.01,
                    range: Interval::closed(0.0, 0.004),
                },
                "sensors.sample_jitter_s = 0.01 must be in [0, 0.004]",
            ),
            (
                "[truth]\na_nm = -1.0\n",
                BenchProblem::Negative {
                    key: "truth.a_nm",
                    value: -1.0,
                },
                "truth.a_nm = -1 must be finite and >= 0",
            ),
        ];
        for (text, want, line) in cases {
            match BenchConfig::from_toml_str(text, "b.toml").unwrap_err() {
                e @ BenchError::Invalid { .. } => {
                    assert_eq!(
                        e.to_string(),
                        format!("invalid bench scenario b.toml: {line}")
                    );
                    let BenchError::Invalid { path, problem } = e else {
                        unreachable!()
                    };
                    assert_eq!(path, "b.toml");
                    assert_eq!(problem, want);
                }
                e => panic!("{text}: {e}"),
            }
        }
    }
}
