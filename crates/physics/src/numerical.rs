//! Numerical engagement model (thesis Section 2.3, eq 30–45): free fly, face impact through the contact
//! spring-damper, face friction, countershaft brake and friction loss, isothermal brake chamber with
//! orifice flows under an arbitrary duty u(t), relative-turning sweep → engagement probability.
//!
//! Fast formulation (event-driven, no stiff integration):
//! - the chamber pressure does not depend on the mechanics: p(t) and its integrals come from
//!   [`crate::chamber::Schedule`] (time-shifted master curves);
//! - the contact spring-damper (34–35) is linear while the faces touch: its exact solution gives the
//!   contact force and its first and second time integrals in closed form (7 µs / 0.24 ms modes);
//! - between events every torque is known in closed form, so a step of the speeds and of the relative
//!   angle is an exact integral (up to a second-order term in the tiny loss rate b i_ma²/J);
//! - sign changes are events: at Δω = 0 the faces stick if face friction can hold the external torque,
//!   else slip on in the other direction; at ω1 = 0 the gear wheel is held if brake and loss torque can
//!   hold face friction (the input cannot turn backwards);
//! - while stuck, the thesis' sigmoid sgn (58) lets the faces creep at the quasi-static mismatch
//!   Δω* = −(2/σ)·atanh(r), r = held torque ratio; this is integrated too (`Options::creep`).
//!
//! The thesis formulation itself (sigmoid sgn, spring-damper ODE, adaptive integration) lives in
//! [`crate::reference`] and is the yardstick of the tests.

use crate::analytical;
use crate::chamber::{Schedule, PIJ};
use crate::params::{Gear, Params, Rig};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Errors of case validation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NumericalError {
    /// The initial Δω (rad/s) is below −ω2: the input shaft would turn backwards (eq 48).
    #[error("initial mismatch speed {dw0} rad/s is below -w2 = {min} rad/s: the input shaft cannot turn backwards (eq 48)")]
    BackwardsInput {
        /// Initial mismatch speed (rad/s).
        dw0: f64,
        /// −ω2 (rad/s).
        min: f64,
    },
    /// ω2 (rad/s) is negative or not finite.
    #[error("output side speed w2 = {0} rad/s must be finite and >= 0")]
    BadW2(f64),
    /// The initial chamber pressure (Pa) is outside [lo, hi].
    #[error("initial chamber pressure {p0} Pa must be within [{lo}, {hi}] Pa")]
    BadPressure {
        /// Initial pressure (Pa).
        p0: f64,
        /// Lower bound (Pa).
        lo: f64,
        /// Upper bound (Pa).
        hi: f64,
    },
    /// Duty step `index` is malformed (time order, duty outside [0, 1]).
    #[error("duty step {index}: {why}")]
    BadDuty {
        /// Index of the step, 0-based.
        index: usize,
        /// What is wrong with it.
        why: DutyProblem,
    },
    /// An integrator option is out of its range.
    #[error("options: {option} = {value} must be in {range}")]
    BadOption {
        /// The option's name (a field of [`Options`]).
        option: &'static str,
        /// Its value.
        value: f64,
        /// The values it may take.
        range: Interval,
    },
    /// The face contact is not over-damped: d_f ≤ 2 √(k_f m2) [N s/m] (eq 57).
    #[error("contact is not over-damped: d_f = {d} N s/m must exceed 2 sqrt(k_f m2) = {min} N s/m (eq 57)")]
    Underdamped {
        /// Face damping d_f [N s/m].
        d: f64,
        /// 2 √(k_f m2) [N s/m].
        min: f64,
    },
}

/// What is wrong with one duty step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DutyProblem {
    /// The duty is outside [0, 1].
    #[error("u = {0} must be within [0, 1]")]
    OutOfUnit(f64),
    /// The step time (s) is not finite or lies before the previous step's.
    #[error("t = {0} s must be finite and not before the previous step")]
    OutOfOrder(f64),
}

/// An interval of allowed values, each end open or closed; displayed as `(0, 100]`, `[1e-6, 0.1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Whether the lower end itself is allowed.
    pub lo_closed: bool,
    /// Upper end.
    pub hi: f64,
    /// Whether the upper end itself is allowed.
    pub hi_closed: bool,
}

impl Interval {
    /// `(lo, hi)`.
    pub const fn open(lo: f64, hi: f64) -> Interval {
        Interval {
            lo,
            lo_closed: false,
            hi,
            hi_closed: false,
        }
    }
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Interval {
        Interval {
            lo,
            lo_closed: true,
            hi,
            hi_closed: true,
        }
    }
    /// `[lo, hi)`.
    pub const fn closed_open(lo: f64, hi: f64) -> Interval {
        Interval {
            lo,
            lo_closed: true,
            hi,
            hi_closed: false,
        }
    }
    /// `(lo, hi]`.
    pub const fn open_closed(lo: f64, hi: f64) -> Interval {
        Interval {
            lo,
            lo_closed: false,
            hi,
            hi_closed: true,
        }
    }
    /// Whether `x` lies in the interval (false for NaN).
    pub fn contains(&self, x: f64) -> bool {
        let above = if self.lo_closed {
            x >= self.lo
        } else {
            x > self.lo
        };
        let below = if self.hi_closed {
            x <= self.hi
        } else {
            x < self.hi
        };
        above && below
    }
}

impl std::fmt::Display for Interval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // small ends in exponent form (1e-6), the rest as Rust prints them (0.1, 100)
        let end = |x: f64| {
            if x != 0.0 && x.abs() < 1e-3 {
                format!("{x:e}")
            } else {
                format!("{x}")
            }
        };
        write!(
            f,
            "{}{}, {}{}",
            if self.lo_closed { '[' } else { '(' },
            end(self.lo),
            end(self.hi),
            if self.hi_closed { ']' } else { ')' }
        )
    }
}

/// Allowed `Options::t_end_s` (s).
pub const T_END_RANGE: Interval = Interval::open_closed(0.0, 100.0);
/// Allowed `Options::step_s` (s).
pub const STEP_RANGE: Interval = Interval::closed(1e-6, 0.1);

/// Simulation start time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Start {
    /// t0: the sliding dog starts from neutral; free fly for t1 − t0 with no face contact first.
    T0,
    /// t1: start at face contact.
    T1,
}

/// Solenoid duty input u(t): 1 = load from supply, 0 = exhaust (eq 39).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Duty {
    /// Constant duty.
    Const(f64),
    /// Piecewise constant: (t_from_s, u), t from the simulation start, ascending; u = 0 before the first.
    Steps(Vec<(f64, f64)>),
}

impl Duty {
    /// As (t_from, u) steps.
    pub fn steps(&self) -> Vec<(f64, f64)> {
        match self {
            Duty::Const(u) => vec![(0.0, *u)],
            Duty::Steps(v) => v.clone(),
        }
    }

    /// Duty at time t from the simulation start.
    pub fn at(&self, t: f64) -> f64 {
        match self {
            Duty::Const(u) => *u,
            Duty::Steps(v) => v
                .iter()
                .take_while(|s| s.0 <= t)
                .last()
                .map(|s| s.1)
                .unwrap_or(0.0),
        }
    }

    fn validate(&self) -> Result<(), NumericalError> {
        let mut last = f64::NEG_INFINITY;
        for (index, (t, u)) in self.steps().into_iter().enumerate() {
            let bad = |why: DutyProblem| Err(NumericalError::BadDuty { index, why });
            if !(0.0..=1.0).contains(&u) {
                return bad(DutyProblem::OutOfUnit(u));
            }
            if !t.is_finite() || t < last {
                return bad(DutyProblem::OutOfOrder(t));
            }
            last = t;
        }
        Ok(())
    }
}

/// Model switches and numerics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Options {
    /// Countershaft friction loss a + b ω_cs (eq 37).
    pub losses: bool,
    /// Countershaft brake torque c_csb (p − p_amb) (eq 38).
    pub brake: bool,
    /// End of the simulated time, measured from t0 (the thesis stops at 0.5 s for both start times, so a
    /// start at t1 simulates t_end − (t1 − t0)).
    pub t_end_s: f64,
    /// Emulate the sigmoid sgn's creep of stuck faces and of a held gear wheel (eq 58).
    pub creep: bool,
    /// Largest step between events (s) (the steps are exact integrals; this bounds event detection).
    pub step_s: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            losses: true,
            brake: true,
            t_end_s: 0.5,
            creep: true,
            step_s: 1e-2,
        }
    }
}

impl Options {
    /// The analytical model's assumptions: no losses, no brake.
    pub fn frictionless() -> Self {
        Options {
            losses: false,
            brake: false,
            ..Options::default()
        }
    }
}

/// One engagement simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Case {
    /// The gear being engaged.
    pub gear: Gear,
    /// Output side: bench or vehicle (sets J2).
    pub rig: Rig,
    /// Output side speed reduced to the gear wheel, ω2 = ω_is,4/(i_sp i_ma) = i_ra ω_os (eq 46).
    pub w2_rad_s: f64,
    /// Where the simulation starts: t0 (dog starts moving) or t1 (face contact).
    pub start: Start,
    /// Mismatch speed Δω = ω1 − ω2 at the start (eq 47).
    pub dw0_rad_s: f64,
    /// Chamber pressure at the start (absolute).
    pub p0_pa: f64,
    /// Solenoid duty u over time (1 = load, 0 = exhaust).
    pub duty: Duty,
}

impl Case {
    /// Case at face contact (t1), exhausting chamber.
    pub fn at_t1(gear: Gear, rig: Rig, w2_rad_s: f64, dw0_rad_s: f64, p0_pa: f64) -> Self {
        Case {
            gear,
            rig,
            w2_rad_s,
            start: Start::T1,
            dw0_rad_s,
            p0_pa,
            duty: Duty::Const(0.0),
        }
    }

    /// Check the initial conditions and the duty (bad input → error naming what).
    pub fn validate(&self, p: &Params, o: &Options) -> Result<(), NumericalError> {
        if !(self.w2_rad_s.is_finite() && self.w2_rad_s >= 0.0) {
            return Err(NumericalError::BadW2(self.w2_rad_s));
        }
        if !self.dw0_rad_s.is_finite() || self.dw0_rad_s < -self.w2_rad_s - 1e-12 {
            return Err(NumericalError::BackwardsInput {
                dw0: self.dw0_rad_s,
                min: -self.w2_rad_s,
            });
        }
        let (lo, hi) = (0.5 * p.pneumatics.p_amb_pa, 2.0 * p.pneumatics.p_sup_pa);
        if !(self.p0_pa.is_finite() && self.p0_pa >= lo && self.p0_pa <= hi) {
            return Err(NumericalError::BadPressure {
                p0: self.p0_pa,
                lo,
                hi,
            });
        }
        self.duty.validate()?;
        for (option, value, range) in [
            ("t_end_s", o.t_end_s, T_END_RANGE),
            ("step_s", o.step_s, STEP_RANGE),
        ] {
            if !range.contains(value) {
                return Err(NumericalError::BadOption {
                    option,
                    value,
                    range,
                });
            }
        }
        let d = &p.dog;
        let min = 2.0 * (d.k_f_n_m * d.m2_kg).sqrt();
        if d.d_f_ns_m <= min {
            return Err(NumericalError::Underdamped { d: d.d_f_ns_m, min });
        }
        Ok(())
    }
}

/// Why the simulation stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// P reached 1.
    Engaged,
    /// t_end reached.
    TimeUp,
    /// Both shafts at rest (nothing can change any more).
    Rest,
}

/// Result of one engagement simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// Engagement probability P = min(1, P_min + z Δφ_max/2π) (eq 24, 45).
    pub p_engage: f64,
    /// Mismatch speed at face contact t1.
    pub dw1_rad_s: f64,
    /// Chamber pressure at face contact t1.
    pub p1_pa: f64,
    /// Relative turning after t1: max − min of θ1 − θ2 (eq 45).
    pub dphi_max_rad: f64,
    /// Time of the stop, from t0.
    pub t_stop_s: f64,
    /// Why the simulation stopped.
    pub stop: Stop,
    /// Gear wheel speed ω1 at the stop (rad/s).
    pub w1_end_rad_s: f64,
    /// Sliding dog speed ω2 at the stop (rad/s).
    pub w2_end_rad_s: f64,
    /// Chamber pressure at the stop [Pa, absolute].
    pub p_end_pa: f64,
    /// Number of sign-change events (stick, slip reversal, held wheel, rest).
    pub events: u32,
}

/// Time series of one simulation (times from t0).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Sample times from t0 (s).
    pub t_s: Vec<f64>,
    /// Gear wheel speed ω1 (rad/s).
    pub w1_rad_s: Vec<f64>,
    /// Sliding dog speed ω2 (rad/s).
    pub w2_rad_s: Vec<f64>,
    /// Chamber pressure p [Pa, absolute].
    pub p_pa: Vec<f64>,
    /// Axial contact force F_f (eq 35).
    pub f_contact_n: Vec<f64>,
    /// Relative angle θ1 − θ2 since t1.
    pub dtheta_rad: Vec<f64>,
}

impl Trace {
    fn push(&mut self, t: f64, w1: f64, w2: f64, p: f64, f: f64, th: f64) {
        self.t_s.push(t);
        self.w1_rad_s.push(w1);
        self.w2_rad_s.push(w2);
        self.p_pa.push(p);
        self.f_contact_n.push(f);
        self.dtheta_rad.push(th);
    }
}

/// Exact solution of the face contact spring-damper m2 δ̈ + d δ̇ + k δ = F_act, δ(0) = 0, δ̇(0) = v1
/// (eq 34–35; over-damped, and F_f = kδ + dδ̇ stays positive, so the max(0, ·) never clips).
#[derive(Debug, Clone, Copy)]
pub struct Impact {
    m: f64,
    v1: f64,
    f_act: f64,
    k: f64,
    d: f64,
    de: f64,
    r1: f64,
    r2: f64,
    a1: f64,
    a2: f64,
}

impl Impact {
    /// Roots of m s² + d s + k (eq 57 ensures they are real).
    pub fn new(p: &Params) -> Impact {
        let d = &p.dog;
        let disc = (d.d_f_ns_m.powi(2) - 4.0 * d.m2_kg * d.k_f_n_m).max(1e-9 * d.d_f_ns_m.powi(2));
        let sq = disc.sqrt();
        let r1 = (-d.d_f_ns_m + sq) / (2.0 * d.m2_kg);
        let r2 = (-d.d_f_ns_m - sq) / (2.0 * d.m2_kg);
        let de = d.f_act_n / d.k_f_n_m;
        // a1 + a2 = −de, r1 a1 + r2 a2 = v1
        let a1 = (d.v1_m_s + r2 * de) / (r1 - r2);
        let a2 = -de - a1;
        Impact {
            m: d.m2_kg,
            v1: d.v1_m_s,
            f_act: d.f_act_n,
            k: d.k_f_n_m,
            d: d.d_f_ns_m,
            de,
            r1,
            r2,
            a1,
            a2,
        }
    }

    /// Penetration δ and its rate at time τ after contact.
    pub fn delta(&self, tau: f64) -> (f64, f64) {
        let (e1, e2) = ((self.r1 * tau).exp(), (self.r2 * tau).exp());
        (
            self.de + self.a1 * e1 + self.a2 * e2,
            self.r1 * self.a1 * e1 + self.r2 * self.a2 * e2,
        )
    }

    /// Axial contact force F_f = k δ + d δ̇ at τ after contact (0 before) (eq 35).
    pub fn force(&self, tau: f64) -> f64 {
        if tau < 0.0 {
            return 0.0;
        }
        if tau > 0.01 {
            return self.f_act;
        }
        let (x, v) = self.delta(tau);
        (self.k * x + self.d * v).max(0.0)
    }

    /// ∫₀^τ F_f = F_act τ + m2 (v1 − δ̇) and ∫₀^τ∫ F_f = F_act τ²/2 + m2 (v1 τ − δ) (momentum of eq 34).
    #[inline]
    pub fn integrals(&self, tau: f64) -> (f64, f64) {
        if tau <= 0.0 {
            return (0.0, 0.0);
        }
        // both contact modes have decayed below 1e-16 after 10 ms
        let (x, v) = if tau > 0.01 {
            (self.de, 0.0)
        } else {
            self.delta(tau)
        };
        (
            self.f_act * tau + self.m * (self.v1 - v),
            0.5 * self.f_act * tau * tau + self.m * (self.v1 * tau - x),
        )
    }
}

/// Constants of one case.
struct Sys {
    j1: f64,
    j2: f64,
    c_arm: f64,
    i_ma: f64,
    a: f64,
    b: f64,
    cb: f64,
    sigma: f64,
    creep: bool,
    imp: Impact,
}

impl Sys {
    fn new(p: &Params, g: &Gear, rig: Rig, o: &Options) -> Sys {
        Sys {
            j1: p.j1(g),
            j2: p.j2(g, rig),
            c_arm: p.face_friction_arm(),
            i_ma: g.i_ma,
            a: if o.losses { p.losses.a_nm } else { 0.0 },
            b: if o.losses { p.losses.b_nms_rad } else { 0.0 },
            cb: if o.brake { p.losses.c_csb_nm_pa } else { 0.0 },
            sigma: p.numerics.sigma,
            creep: o.creep,
            imp: Impact::new(p),
        }
    }

    /// Static ground torque on the gear wheel at ω1 = 0: i_ma (T_csb + a) (eq 37, 38).
    #[inline]
    fn ground0(&self, e: f64) -> f64 {
        self.i_ma * (self.cb * e + self.a)
    }

    /// Ratio of the torque face friction must transmit to keep the faces stuck to the face friction torque.
    #[inline]
    fn stick_ratio(&self, w: f64, e: f64, f: f64) -> f64 {
        let tg = self.ground0(e) + self.b * self.i_ma * self.i_ma * w.max(0.0);
        let need = tg * self.j2 / (self.j1 + self.j2);
        let cap = self.c_arm * f;
        if cap > 0.0 {
            need / cap
        } else if need > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    }

    /// Ratio of face friction torque to the static ground torque holding the stopped gear wheel.
    #[inline]
    fn hold_ratio(&self, e: f64, f: f64) -> f64 {
        let g = self.ground0(e);
        let t = self.c_arm * f;
        if g > 0.0 {
            t / g
        } else if t > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    }

    /// Creep speed of a sigmoid-sgn friction contact holding torque ratio r < 1: (2/σ) atanh(r).
    #[inline]
    fn creep_speed(&self, r: f64) -> f64 {
        if self.creep {
            (2.0 / self.sigma) * r.clamp(0.0, 1.0 - 1e-12).atanh()
        } else {
            0.0
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// No face contact yet (free fly): only brake and loss act on ω1; ω2 constant.
    Free,
    /// Faces slipping with sgn(Δω) = s.
    Slip(f64),
    /// Faces stuck: common speed.
    Stick,
    /// Gear wheel held at ω1 = 0 by brake + loss, faces slipping (Δω < 0).
    Held,
    /// Everything at rest.
    Rest,
}

#[derive(Debug, Clone, Copy)]
struct St {
    t: f64,
    w1: f64,
    w2: f64,
    th: f64,
    pij: PIJ,
}

struct Engine<'a> {
    sys: Sys,
    sched: &'a Schedule,
    /// Contact time (from the schedule start).
    tc: f64,
    p_amb: f64,
}

impl Engine<'_> {
    #[inline]
    fn e(&self, pij: &PIJ) -> f64 {
        (pij.p - self.p_amb).max(0.0)
    }

    /// Exact step of length h (may be negative) in `mode` from `a`.
    #[inline]
    fn advance(&self, mode: Mode, a: &St, h: f64) -> St {
        let s = &self.sys;
        let tb = a.t + h;
        let pb = self.sched.at(tb);
        if mode == Mode::Rest {
            return St {
                t: tb,
                pij: pb,
                ..*a
            };
        }
        let d_i = pb.i - a.pij.i;
        let d_j = pb.j - a.pij.j - a.pij.i * h;
        // ground (brake + constant loss) torque integrals on the gear wheel
        let gq1 = s.i_ma * (s.cb * d_i + s.a * h);
        let gq2 = s.i_ma * (s.cb * d_j + 0.5 * s.a * h * h);
        // face friction torque integrals (per unit sign)
        let (fq1, fq2) = if mode == Mode::Free {
            (0.0, 0.0)
        } else {
            let (g1a, g2a) = s.imp.integrals(a.t - self.tc);
            let (g1b, g2b) = s.imp.integrals(tb - self.tc);
            (s.c_arm * (g1b - g1a), s.c_arm * (g2b - g2a - g1a * h))
        };
        let lin = |w: f64, q1: f64, q2: f64, j: f64| {
            // ω̇ = q/J − λω with λ = b i_ma²/J; second-order expansion in λ
            let lam = s.b * s.i_ma * s.i_ma / j;
            let x = lam * h;
            let (e, em) = if x != 0.0 {
                ((-x).exp(), -(-x).exp_m1() / lam)
            } else {
                (1.0, h)
            };
            // ∫e^{−λ(h−s)} q ≈ Q1 − λ Q2 with Q2 = ∫(h−s) q; for the angle ∫(h−s)²/2 q ≈ Q2 h/2 − Q1 h²/12
            // (exact for q linear in s)
            (
                e * w + (q1 - lam * q2) / j,
                w * em + (q2 - lam * (0.5 * q2 * h - q1 * h * h / 12.0)) / j,
            )
        };
        match mode {
            Mode::Free => {
                let (w1, th1) = lin(a.w1, -gq1, -gq2, s.j1);
                let _ = th1;
                St {
                    t: tb,
                    w1,
                    w2: a.w2,
                    th: a.th,
                    pij: pb,
                }
            }
            Mode::Slip(sg) => {
                let (w1, th1) = lin(a.w1, -sg * fq1 - gq1, -sg * fq2 - gq2, s.j1);
                let w2 = a.w2 + sg * fq1 / s.j2;
                let th2 = a.w2 * h + sg * fq2 / s.j2;
                St {
                    t: tb,
                    w1,
                    w2,
                    th: a.th + th1 - th2,
                    pij: pb,
                }
            }
            Mode::Stick => {
                let (w, _) = lin(a.w1, -gq1, -gq2, s.j1 + s.j2);
                let creep = if s.creep {
                    let tm = a.t + 0.5 * h;
                    let em = 0.5 * (self.e(&a.pij) + self.e(&pb));
                    let f = s.imp.force(tm - self.tc);
                    -s.creep_speed(s.stick_ratio(0.5 * (a.w1 + w), em, f))
                } else {
                    0.0
                };
                St {
                    t: tb,
                    w1: w,
                    w2: w,
                    th: a.th + creep * h,
                    pij: pb,
                }
            }
            Mode::Held => {
                let w2 = a.w2 - fq1 / s.j2;
                let th2 = a.w2 * h - fq2 / s.j2;
                let creep = if s.creep {
                    let tm = a.t + 0.5 * h;
                    let em = 0.5 * (self.e(&a.pij) + self.e(&pb));
                    let f = s.imp.force(tm - self.tc);
                    s.creep_speed(s.hold_ratio(em, f))
                } else {
                    0.0
                };
                St {
                    t: tb,
                    w1: 0.0,
                    w2,
                    th: a.th + creep * h - th2,
                    pij: pb,
                }
            }
            Mode::Rest => unreachable!(),
        }
    }

    /// Smallest x in (0, h] where `g(advance(mode, a, x)) <= 0`, given it holds at h: Illinois
    /// (modified regula falsi) on the bracket, bisection when g(a) is not positive.
    fn root(&self, mode: Mode, a: &St, h: f64, g: impl Fn(&St) -> f64) -> (f64, St) {
        let mut best = self.advance(mode, a, h);
        let (mut x0, mut g0) = (0.0, g(a));
        let (mut x1, mut g1) = (h, g(&best));
        let mut side = 0i8;
        for _ in 0..80 {
            if x1 - x0 < 1e-12 {
                break;
            }
            let x = if g0 > 0.0 && g0 - g1 > 0.0 {
                let x = x1 - g1 * (x1 - x0) / (g1 - g0);
                if x > x0 && x < x1 {
                    x
                } else {
                    0.5 * (x0 + x1)
                }
            } else {
                0.5 * (x0 + x1)
            };
            let m = self.advance(mode, a, x);
            let gx = g(&m);
            if gx <= 0.0 && gx > -1e-13 {
                return (x, m);
            }
            if gx <= 0.0 {
                x1 = x;
                g1 = gx;
                best = m;
                if side == -1 {
                    g0 *= 0.5;
                }
                side = -1;
            } else {
                x0 = x;
                g0 = gx;
                if side == 1 {
                    g1 *= 0.5;
                }
                side = 1;
            }
        }
        (x1, best)
    }

    fn force(&self, t: f64) -> f64 {
        self.sys.imp.force(t - self.tc)
    }
}

/// Free fly of the gear wheel (no face contact) from `a` to time `t_b`: brake and loss only, ω2 constant,
/// ω1 stops at 0 and stays (or, for t_b < a.t, the same backwards in time; ω1 = 0 stays 0).
fn free_fly(en: &Engine, mut a: St, t_b: f64, step: f64, mut trace: Option<&mut Trace>) -> St {
    let back = t_b < a.t;
    loop {
        let rest = t_b - a.t;
        if rest.abs() <= 1e-15 {
            return a;
        }
        if a.w1 <= 0.0 {
            // input stopped: stays (the thesis' sigmoid sgn makes ω1 = 0 an equilibrium both ways)
            let pb = en.sched.at(t_b);
            let b = St {
                t: t_b,
                w1: 0.0,
                pij: pb,
                ..a
            };
            if let Some(tr) = trace.as_deref_mut() {
                tr.push(t_b, 0.0, a.w2, pb.p, 0.0, 0.0);
            }
            return b;
        }
        let h = if back {
            rest.max(-step)
        } else {
            rest.min(step)
        };
        let mut b = en.advance(Mode::Free, &a, h);
        if !back && b.w1 < 0.0 {
            let (_, r) = en.root(Mode::Free, &a, h, |s| s.w1);
            b = St { w1: 0.0, ..r };
        }
        if let Some(tr) = trace.as_deref_mut() {
            tr.push(b.t, b.w1, b.w2, b.pij.p, 0.0, 0.0);
        }
        a = b;
    }
}

fn simulate(p: &Params, c: &Case, o: &Options, mut trace: Option<&mut Trace>) -> Outcome {
    let t_fly = p.dog.t_fly_s;
    // sim time starts at 0 (= t0 or t1); absolute time from t0 = sim time + offset
    let offset = match c.start {
        Start::T0 => 0.0,
        Start::T1 => t_fly,
    };
    let t_end = (o.t_end_s - offset).max(0.0);
    let sched = Schedule::new(&p.pneumatics, c.p0_pa, &c.duty.steps(), t_end.max(1e-3));
    let tc = t_fly - offset;
    let en = Engine {
        sys: Sys::new(p, &c.gear, c.rig, o),
        sched: &sched,
        tc,
        p_amb: p.pneumatics.p_amb_pa,
    };
    let step = o.step_s;
    let w2 = c.w2_rad_s;
    let mut a = St {
        t: 0.0,
        w1: (w2 + c.dw0_rad_s).max(0.0),
        w2,
        th: 0.0,
        pij: sched.at(0.0),
    };
    if let Some(tr) = trace.as_deref_mut() {
        tr.push(offset, a.w1, a.w2, a.pij.p, 0.0, 0.0);
    }
    if tc > 0.0 {
        a = free_fly(&en, a, tc.min(t_end), step, trace.as_deref_mut());
        if let Some(tr) = trace.as_deref_mut() {
            for t in tr.t_s.iter_mut() {
                *t += offset;
            }
        }
    }
    let dw1 = a.w1 - a.w2;
    let p1 = a.pij.p;
    let pmin = analytical::p_min(p);
    let z = p.dog.z_teeth as f64;
    let dphi_full = (1.0 - pmin) * 2.0 * PI / z;
    let s = &en.sys;

    // mode at contact
    let decide_at_zero_dw = |st: &St| -> Mode {
        if st.w1 <= 0.0 {
            Mode::Rest
        } else if s.stick_ratio(st.w1, en.e(&st.pij), en.force(st.t)) <= 1.0 {
            Mode::Stick
        } else {
            Mode::Slip(-1.0)
        }
    };
    let mut mode = if dw1 > 0.0 {
        Mode::Slip(1.0)
    } else if dw1 < 0.0 {
        if a.w1 <= 0.0 {
            if s.hold_ratio(en.e(&a.pij), en.force(a.t + 1e-3)) <= 1.0 {
                Mode::Held
            } else {
                Mode::Slip(-1.0)
            }
        } else {
            Mode::Slip(-1.0)
        }
    } else {
        decide_at_zero_dw(&a)
    };
    let (mut th_min, mut th_max) = (0.0f64, 0.0f64);
    let mut events = 0u32;
    let mut stop = Stop::TimeUp;
    let mut guard = 0u32;
    let tracing = trace.is_some();
    let switches: Vec<f64> = c.duty.steps().iter().map(|s| s.0).collect();
    while a.t < t_end - 1e-15 {
        guard += 1;
        if guard > 200_000 {
            break;
        }
        if mode == Mode::Rest {
            stop = Stop::Rest;
            break;
        }
        let tau = a.t - tc;
        let mut h = step;
        // duty switches bound the steps (inside a constant-duty stretch p(t) is monotone)
        if let Some(&ts) = switches.iter().find(|&&ts| ts > a.t + 1e-12) {
            h = h.min(ts - a.t);
        }
        if tracing && tau < 2e-3 {
            h = h.min((0.5 * tau).max(2e-7));
        }
        h = h.min(t_end - a.t);
        let mut b = en.advance(mode, &a, h);
        let mut next = mode;
        match mode {
            Mode::Slip(sg) => {
                let ev_dw = sg * (b.w1 - b.w2) <= 0.0;
                let ev_w1 = b.w1 < 0.0;
                if ev_dw || ev_w1 {
                    events += 1;
                    let (x_dw, s_dw) = if ev_dw {
                        en.root(mode, &a, h, |q| sg * (q.w1 - q.w2))
                    } else {
                        (f64::INFINITY, b)
                    };
                    let (x_w1, s_w1) = if ev_w1 {
                        en.root(mode, &a, h, |q| q.w1)
                    } else {
                        (f64::INFINITY, b)
                    };
                    if x_dw <= x_w1 {
                        // faces reach equal speed
                        let w = 0.5 * (s_dw.w1 + s_dw.w2).max(0.0);
                        b = St {
                            w1: w,
                            w2: w,
                            ..s_dw
                        };
                        next = decide_at_zero_dw(&b);
                        if next == Mode::Slip(-1.0) && sg < 0.0 {
                            next = Mode::Stick;
                        }
                    } else {
                        b = St { w1: 0.0, ..s_w1 };
                        next = if b.w2 <= 0.0 {
                            b.w2 = 0.0;
                            Mode::Rest
                        } else if s.hold_ratio(en.e(&b.pij), en.force(b.t)) <= 1.0 {
                            Mode::Held
                        } else {
                            Mode::Slip(-1.0)
                        };
                    }
                }
            }
            Mode::Stick => {
                if b.w1 <= 0.0 {
                    events += 1;
                    let (_, r) = en.root(mode, &a, h, |q| q.w1);
                    b = St {
                        w1: 0.0,
                        w2: 0.0,
                        ..r
                    };
                    next = Mode::Rest;
                } else if s.stick_ratio(b.w1, en.e(&b.pij), en.force(b.t)) > 1.0 {
                    events += 1;
                    let (_, r) = en.root(mode, &a, h, |q| {
                        1.0 - s.stick_ratio(q.w1, en.e(&q.pij), en.force(q.t))
                    });
                    b = r;
                    next = Mode::Slip(-1.0);
                }
            }
            Mode::Held => {
                if b.w2 <= 0.0 {
                    events += 1;
                    let (_, r) = en.root(mode, &a, h, |q| q.w2);
                    b = St { w2: 0.0, ..r };
                    next = Mode::Rest;
                } else if s.hold_ratio(en.e(&b.pij), en.force(b.t)) > 1.0 {
                    events += 1;
                    let (_, r) = en.root(mode, &a, h, |q| {
                        1.0 - s.hold_ratio(en.e(&q.pij), en.force(q.t))
                    });
                    b = r;
                    next = Mode::Slip(-1.0);
                }
            }
            Mode::Free | Mode::Rest => {}
        }
        th_min = th_min.min(b.th);
        th_max = th_max.max(b.th);
        if let Some(tr) = trace.as_deref_mut() {
            tr.push(b.t + offset, b.w1, b.w2, b.pij.p, en.force(b.t), b.th);
        }
        a = b;
        mode = next;
        if th_max - th_min >= dphi_full {
            stop = Stop::Engaged;
            break;
        }
    }
    if mode == Mode::Rest {
        stop = Stop::Rest;
    }
    let dphi = th_max - th_min;
    Outcome {
        p_engage: (pmin + z * dphi / (2.0 * PI)).min(1.0),
        dw1_rad_s: dw1,
        p1_pa: p1,
        dphi_max_rad: dphi,
        t_stop_s: a.t + offset,
        stop,
        w1_end_rad_s: a.w1,
        w2_end_rad_s: a.w2,
        p_end_pa: a.pij.p,
        events,
    }
}

/// One engagement simulation → P and the state at contact (eq 30–45).
pub fn engage(p: &Params, c: &Case, o: &Options) -> Outcome {
    simulate(p, c, o, None)
}

/// As [`engage`], with the time series (t, ω1, ω2, p, contact force, θ1 − θ2) (eq 30–45).
pub fn engage_trace(p: &Params, c: &Case, o: &Options) -> (Outcome, Trace) {
    let mut tr = Trace::default();
    let out = simulate(p, c, o, Some(&mut tr));
    (out, tr)
}

/// The input side of one gear without face contact (free fly, synchronizing in neutral): gear, rig, the
/// constant output speed ω2 and the model switches. [`FreeFly::step`] advances a state (Δω, p) in time,
/// [`FreeFly::carry_back`] (the reverse-time model, `physics::reverse`) carries it back.
#[derive(Debug, Clone, Copy)]
pub struct FreeFly<'a> {
    /// The physics parameters.
    pub p: &'a Params,
    /// The gear whose input side turns (stage ratios, reduced inertia J1).
    pub g: &'a Gear,
    /// Output side: bench or vehicle.
    pub rig: Rig,
    /// Output side speed reduced to the gear wheel (eq 46).
    pub w2_rad_s: f64,
    /// Model switches (losses, brake, integrator tolerances).
    pub o: &'a Options,
}

impl FreeFly<'_> {
    /// Advance (Δω, p) by dt ≥ 0 under constant duty u; ω2 constant; ω1 stops at 0 and stays (eq 30,
    /// 37–44 without face friction).
    pub fn step(&self, dw: f64, p_pa: f64, u: f64, dt_s: f64) -> (f64, f64) {
        let dt = dt_s.max(0.0);
        let sched = Schedule::new(&self.p.pneumatics, p_pa, &[(0.0, u)], dt.max(1e-3));
        self.propagate(&sched, dw, dt)
    }

    /// Free-fly propagation of Δω over signed dt on a given pressure schedule → (Δω, p) at its end
    /// (shared with the reverse model).
    pub(crate) fn propagate(&self, sched: &Schedule, dw: f64, dt: f64) -> (f64, f64) {
        let en = Engine {
            sys: Sys::new(self.p, self.g, self.rig, self.o),
            sched,
            tc: f64::INFINITY,
            p_amb: self.p.pneumatics.p_amb_pa,
        };
        let a = St {
            t: 0.0,
            w1: (self.w2_rad_s + dw).max(0.0),
            w2: self.w2_rad_s,
            th: 0.0,
            pij: sched.at(0.0),
        };
        let b = free_fly(&en, a, dt, self.o.step_s.min(5e-3), None);
        (b.w1 - self.w2_rad_s, b.pij.p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytical;

    fn gear(p: &Params, n: u8) -> Gear {
        p.gear(n).unwrap()
    }

    #[test]
    fn frictionless_matches_analytical_everywhere() {
        let p = Params::thesis();
        let o = Options::frictionless();
        let mut worst: f64 = 0.0;
        for n in [1u8, 3, 5, 7, 12] {
            for rig in [Rig::Bench, Rig::Vehicle] {
                let g = gear(&p, n);
                for k in 0..=60 {
                    let dw = -6.0 + 0.2 * k as f64;
                    let w2 = 10.0;
                    let c = Case::at_t1(g, rig, w2, dw, p.pneumatics.p_amb_pa);
                    let num = engage(&p, &c, &o).p_engage;
                    let ana = analytical::prob(&p, &g, rig, dw);
                    worst = worst.max((num - ana).abs());
                    assert!(
                        (num - ana).abs() < 0.005,
                        "gear {n} {rig:?} dw {dw}: {num} vs {ana}"
                    );
                }
            }
        }
        eprintln!("worst |P_num - P_ana| = {worst:.2e}");
    }

    #[test]
    fn impact_conserves_momentum_and_dissipates_energy() {
        let p = Params::thesis();
        let imp = Impact::new(&p);
        // after the transient, the impulse beyond F_act t equals the dog's momentum m2 v1
        let (g1, _) = imp.integrals(0.01);
        let excess = g1 - p.dog.f_act_n * 0.01;
        assert!(
            (excess - p.dog.m2_kg * p.dog.v1_m_s).abs() < 1e-9,
            "{excess}"
        );
        // force starts at d_f v1 and never clips (over-damped, positive)
        assert!((imp.force(0.0) - p.dog.d_f_ns_m * p.dog.v1_m_s).abs() < 1e-6);
        let mut e_diss = 0.0;
        let dt = 1e-8;
        let mut t = 0.0;
        while t < 5e-3 {
            let f = imp.force(t);
            assert!(f >= p.dog.f_act_n - 1e-6);
            let (_, v) = imp.delta(t + 0.5 * dt);
            e_diss += p.dog.d_f_ns_m * v * v * dt;
            t += dt;
        }
        // energy: ½ m v1² + F_act δe = ½ k δe² + dissipated
        let de = p.dog.f_act_n / p.dog.k_f_n_m;
        let lhs = 0.5 * p.dog.m2_kg * p.dog.v1_m_s.powi(2) + p.dog.f_act_n * de;
        let rhs = 0.5 * p.dog.k_f_n_m * de * de + e_diss;
        assert!((lhs - rhs).abs() < 1e-4 * lhs, "{lhs} vs {rhs}");
        // angular momentum: J1 ω1 + J2 ω2 is conserved by face friction alone (no brake, no loss)
        let g = gear(&p, 5);
        let c = Case::at_t1(g, Rig::Bench, 3.0, 0.01, p.pneumatics.p_amb_pa);
        let (out, tr) = engage_trace(&p, &c, &Options::frictionless());
        let (j1, j2) = (p.j1(&g), p.j2(&g, Rig::Bench));
        let l0 = j1 * 3.01 + j2 * 3.0;
        for k in 0..tr.t_s.len() {
            let l = j1 * tr.w1_rad_s[k] + j2 * tr.w2_rad_s[k];
            assert!((l - l0).abs() < 1e-9 * l0, "{l} vs {l0}");
        }
        // a 0.01 rad/s mismatch is used up during the impact (K m2 v1 = 0.016)
        assert!(out.w1_end_rad_s - out.w2_end_rad_s < 1e-9);
        assert!(
            (out.p_engage - analytical::p_min(&p)).abs() < 1e-3,
            "{}",
            out.p_engage
        );
    }

    #[test]
    fn brake_and_losses_lower_p_and_p_is_monotone_in_dw() {
        let p = Params::thesis();
        let g = gear(&p, 1);
        let o = Options::default();
        let mut last = 0.0;
        for k in 0..=50 {
            let dw = 0.1 * k as f64;
            let c = Case::at_t1(g, Rig::Vehicle, 0.0, dw, 3e5);
            let v = engage(&p, &c, &o).p_engage;
            assert!(v >= last - 1e-9, "dw {dw}: {v} < {last}");
            last = v;
            let free = engage(&p, &c, &Options::frictionless()).p_engage;
            assert!(v <= free + 1e-9);
        }
        // pressure lowers P (brake acts like face friction for Δω > 0)
        let lo = engage(&p, &Case::at_t1(g, Rig::Vehicle, 0.0, 2.0, 1.04e5), &o).p_engage;
        let hi = engage(&p, &Case::at_t1(g, Rig::Vehicle, 0.0, 2.0, 5e5), &o).p_engage;
        assert!(hi < lo, "{hi} {lo}");
    }

    #[test]
    fn symmetric_without_external_torques_and_reversal_with_them() {
        let p = Params::thesis();
        let o = Options::frictionless();
        for n in [1u8, 5, 10] {
            let g = gear(&p, n);
            for rig in [Rig::Bench, Rig::Vehicle] {
                for k in 0..40 {
                    let dw = 0.15 * k as f64;
                    let a = engage(&p, &Case::at_t1(g, rig, 20.0, dw, 3e5), &o).p_engage;
                    let b = engage(&p, &Case::at_t1(g, rig, 20.0, -dw, 3e5), &o).p_engage;
                    assert!((a - b).abs() < 1e-9, "gear {n} {rig:?} dw {dw}: {a} vs {b}");
                }
            }
        }
        // with brake and loss, a negative mismatch on a moving vehicle is helped (the brake drives
        // the mismatch away from zero), a positive one is hurt
        let g = gear(&p, 5);
        let od = Options::default();
        let pos = engage(&p, &Case::at_t1(g, Rig::Vehicle, 1.047, 0.3, 3e5), &od).p_engage;
        let neg = engage(&p, &Case::at_t1(g, Rig::Vehicle, 1.047, -0.3, 3e5), &od).p_engage;
        assert!(neg > pos, "{neg} {pos}");
    }

    #[test]
    fn bad_cases_are_rejected_naming_the_problem() {
        let p = Params::thesis();
        let g = gear(&p, 1);
        let o = Options::default();
        let c = Case::at_t1(g, Rig::Bench, 1.0, -2.0, 2e5);
        assert!(matches!(
            c.validate(&p, &o),
            Err(NumericalError::BackwardsInput { .. })
        ));
        let c = Case::at_t1(g, Rig::Bench, 0.0, 1.0, 3e6);
        assert!(c
            .validate(&p, &o)
            .unwrap_err()
            .to_string()
            .contains("pressure"));
        let c = Case {
            duty: Duty::Steps(vec![(0.1, 1.0), (0.05, 0.0)]),
            ..Case::at_t1(g, Rig::Bench, 0.0, 1.0, 2e5)
        };
        assert!(c
            .validate(&p, &o)
            .unwrap_err()
            .to_string()
            .contains("duty step 1"));
        let c = Case {
            duty: Duty::Const(1.5),
            ..Case::at_t1(g, Rig::Bench, 0.0, 1.0, 2e5)
        };
        assert!(c.validate(&p, &o).is_err());
        let mut q = p.clone();
        q.dog.d_f_ns_m = 1e4;
        let c = Case::at_t1(g, Rig::Bench, 0.0, 1.0, 2e5);
        assert!(matches!(
            c.validate(&q, &o),
            Err(NumericalError::Underdamped { .. })
        ));
        assert!(c.validate(&p, &o).is_ok());
    }

    #[test]
    fn bad_duty_steps_and_options_carry_the_value_and_the_range() {
        let p = Params::thesis();
        let g = gear(&p, 1);
        let o = Options::default();
        let base = Case::at_t1(g, Rig::Bench, 0.0, 1.0, 2e5);
        let c = Case {
            duty: Duty::Steps(vec![(0.1, 1.0), (0.05, 0.0)]),
            ..base.clone()
        };
        let e = c.validate(&p, &o).unwrap_err();
        assert_eq!(
            e,
            NumericalError::BadDuty {
                index: 1,
                why: DutyProblem::OutOfOrder(0.05)
            }
        );
        assert_eq!(
            e.to_string(),
            "duty step 1: t = 0.05 s must be finite and not before the previous step"
        );
        let c = Case {
            duty: Duty::Const(1.5),
            ..base.clone()
        };
        let e = c.validate(&p, &o).unwrap_err();
        assert_eq!(e.to_string(), "duty step 0: u = 1.5 must be within [0, 1]");
        let cases = [
            (
                Options {
                    t_end_s: 0.0,
                    ..o.clone()
                },
                "t_end_s",
                0.0,
                "options: t_end_s = 0 must be in (0, 100]",
            ),
            (
                Options {
                    t_end_s: f64::INFINITY,
                    ..o.clone()
                },
                "t_end_s",
                f64::INFINITY,
                "options: t_end_s = inf must be in (0, 100]",
            ),
            (
                Options {
                    step_s: 5e-7,
                    ..o.clone()
                },
                "step_s",
                5e-7,
                "options: step_s = 0.0000005 must be in [1e-6, 0.1]",
            ),
            (
                Options {
                    step_s: 0.2,
                    ..o.clone()
                },
                "step_s",
                0.2,
                "options: step_s = 0.2 must be in [1e-6, 0.1]",
            ),
        ];
        for (opts, name, value, text) in cases {
            let e = base.validate(&p, &opts).unwrap_err();
            match &e {
                NumericalError::BadOption {
                    option,
                    value: v,
                    range,
                } => {
                    assert_eq!((*option, *v), (name, value));
                    assert!(!range.contains(value));
                }
                other => panic!("{other:?}"),
            }
            assert_eq!(e.to_string(), text);
        }
        // the ends: t_end_s may be 100 but not 0, step_s may be either end
        assert!(T_END_RANGE.contains(100.0) && !T_END_RANGE.contains(0.0));
        assert!(STEP_RANGE.contains(1e-6) && STEP_RANGE.contains(0.1));
        assert!(!STEP_RANGE.contains(f64::NAN));
        for (opts, ok) in [
            (
                Options {
                    t_end_s: 100.0,
                    ..o.clone()
                },
                true,
            ),
            (
                Options {
                    step_s: 1e-6,
                    ..o.clone()
                },
                true,
            ),
        ] {
            assert_eq!(base.validate(&p, &opts).is_ok(), ok);
        }
    }

    #[test]
    fn trace_is_consistent_with_outcome() {
        let p = Params::thesis();
        let g = gear(&p, 3);
        let c = Case {
            start: Start::T0,
            duty: Duty::Steps(vec![(0.0, 1.0), (0.04, 0.0)]),
            ..Case::at_t1(g, Rig::Vehicle, 5.0, 20.0, 1.04e5)
        };
        let (out, tr) = engage_trace(&p, &c, &Options::default());
        let plain = engage(&p, &c, &Options::default());
        assert_eq!((out.p_engage, out.stop), (plain.p_engage, plain.stop));
        assert!(
            (out.dw1_rad_s - plain.dw1_rad_s).abs() < 1e-9
                && (out.p1_pa - plain.p1_pa).abs() < 1e-6
        );
        let n = tr.t_s.len();
        assert!(n > 20 && tr.w1_rad_s.len() == n && tr.f_contact_n.len() == n);
        assert!(tr.t_s.windows(2).all(|w| w[1] >= w[0]));
        // pressure rises while loading, falls after; contact force peaks at the impact (d_f v1)
        let k40 = tr.t_s.iter().position(|&t| t >= 0.04).unwrap();
        assert!(tr.p_pa[k40] > 3e5 && tr.p_pa[n - 1] < tr.p_pa[k40]);
        let fmax = tr.f_contact_n.iter().cloned().fold(0.0, f64::max);
        assert!(fmax > 0.5 * p.dog.d_f_ns_m * p.dog.v1_m_s, "{fmax}");
        let th_max = tr.dtheta_rad.iter().cloned().fold(f64::MIN, f64::max);
        let th_min = tr.dtheta_rad.iter().cloned().fold(f64::MAX, f64::min);
        assert!((th_max - th_min - out.dphi_max_rad).abs() < 1e-12);
    }
}
