//! The synchronizer state machine (thesis 3.2.3–3.2.5, Figures 48, 52, 54) as a sans-IO
//! `step(now, inputs) -> outputs`, and the shared frame the prior-art baselines reuse.
//!
//! The frame does what every algorithm needs: integrate the pressure observer with the duty it
//! commanded, compute the mismatch (3) with the requested gear's ratios, pick the sub-algorithm
//! (80), estimate the remaining split/range actuation times, start a synchronization when the main
//! gearbox is in neutral with the clutch open, and abort (request withdrawn, tooth-on-tooth
//! reported, implausible speeds). A [`Policy`] decides duty and dog enable inside a synchronization.

use super::lut::{GearCurves, Lut};
use super::observer::PressureObserver;
use super::{range_pos_of, split_pos_of, ShiftPhase, SyncError};
use dogsync_physics::params::{Gear, Params, Rig};
use std::time::Duration;

/// Highest plausible input / output shaft speed (rad/s) (≈ 4000 / 3000 rpm).
const W_IS_MAX: f64 = 420.0;
const W_OS_MAX: f64 = 315.0;
/// Longest cycle the observer integrates in one go (s); longer gaps are treated as this.
const DT_MAX: f64 = 0.1;

/// Sensor and sequencer inputs of one control cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncInputs {
    /// Input shaft speed ω_is (rad/s).
    pub w_is_rad_s: f64,
    /// Output shaft speed ω_os (rad/s).
    pub w_os_rad_s: f64,
    /// Bench chamber pressure sensor (absolute), if fitted: compared, never used.
    pub p_sensor_pa: Option<f64>,
    /// Gear the sequencer shifts to (0 = neutral).
    pub requested_gear: u8,
    /// Gear engaged now (0 = neutral).
    pub current_gear: u8,
    /// The sequencer's shift phase (GBX_STATUS).
    pub phase: ShiftPhase,
    /// The split actuator is moving.
    pub split_shifting: bool,
    /// The range actuator is moving.
    pub range_shifting: bool,
    /// −1 … 1 (0 = neutral), as on GBX_STATUS.
    pub split_pos: f64,
    /// −1 (low range) … 1 (high range), 0 = neutral.
    pub range_pos: f64,
}

impl Default for SyncInputs {
    fn default() -> Self {
        Self {
            w_is_rad_s: 0.0,
            w_os_rad_s: 0.0,
            p_sensor_pa: None,
            requested_gear: 0,
            current_gear: 0,
            phase: ShiftPhase::InGear,
            split_shifting: false,
            range_shifting: false,
            split_pos: -1.0,
            range_pos: -1.0,
        }
    }
}

/// Which sub-algorithm runs (GW_CSB_CMD SyncMode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[repr(u8)]
pub enum SyncMode {
    /// No synchronization.
    #[default]
    None = 0,
    /// Not-moving sub-algorithm (vehicle at rest, ω_os below the selector (80)).
    NotMoving = 1,
    /// Moving sub-algorithm (ω_os at or above the selector (80)).
    Moving = 2,
}

/// Synchronizer phase (GW_CSB_CMD SyncPhase).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[repr(u8)]
pub enum SyncPhase {
    /// No synchronization.
    #[default]
    Idle = 0,
    /// Waiting for the main gearbox to reach neutral or the stages to settle.
    Waiting = 1,
    /// Chamber loading (duty 1).
    Loading = 2,
    /// Chamber exhausting before the dog is enabled.
    Exhausting = 3,
    /// Dog enabled: the sliding dog moves toward the faces.
    DogEnabled = 4,
    /// The synchronization finished (engaged).
    Done = 5,
    /// The synchronization was aborted ([`AbortReason`]).
    Aborted = 6,
}

/// Why a synchronization was aborted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum AbortReason {
    /// The sequencer no longer requests the gear.
    RequestWithdrawn,
    /// The I/O unit reported tooth-on-tooth.
    ToothOnTooth,
    /// The shaft speeds are outside the plausible range or not finite.
    ImplausibleSpeeds,
}

/// Outputs of one control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SyncOutputs {
    /// Solenoid duty 0 (exhaust) … 1 (load).
    pub duty: f64,
    /// Dog enable: the sliding dog may move.
    pub dog_enable: bool,
    /// The sub-algorithm running.
    pub mode: SyncMode,
    /// The synchronizer phase.
    pub phase: SyncPhase,
    /// Estimated chamber pressure p̂ (absolute) (Pa).
    pub p_est_pa: f64,
    /// Mismatch speed (3) with the requested gear's ratios (rad/s).
    pub dw_rad_s: f64,
    /// The moving sub-algorithm's current t_sync(Δω) (s).
    pub t_sync_s: Option<f64>,
    /// Bench sensor − p̂ (Pa), if a sensor is fitted.
    pub p_residual_pa: Option<f64>,
    /// Load phases commanded in the current (or last) synchronization.
    pub actuations: u32,
    /// Why the current (or last) synchronization was aborted, if it was.
    pub abort: Option<AbortReason>,
}

/// A countershaft brake synchronizer: the thesis algorithm or a baseline.
pub trait Controller: Send {
    /// Name of the algorithm, as [`crate::baselines::by_name`] accepts it and reports show it.
    fn name(&self) -> &'static str;
    /// One control cycle at `now`: monotonic time since the start of the run, supplied by the
    /// caller (the controller never reads a clock).
    fn step(&mut self, now: Duration, inp: &SyncInputs) -> SyncOutputs;
}

/// What a policy sees each cycle inside a synchronization.
#[derive(Debug, Clone, Copy)]
pub struct Ctx<'a> {
    /// The cycle's time `now` in seconds (`now.as_secs_f64()`), for the policies' arithmetic.
    pub now_s: f64,
    /// Time since the synchronization started (s).
    pub t_s: f64,
    /// Time since the previous cycle (s).
    pub dt_s: f64,
    /// Mismatch speed (3) with the requested gear's ratios (rad/s).
    pub dw_rad_s: f64,
    /// Observer estimate p̂ of the chamber pressure [Pa, absolute].
    pub p_hat_pa: f64,
    /// p̂ one control cycle ahead if the chamber keeps loading (observer model, no sensor derivative).
    pub p_next_load_pa: f64,
    /// Sliding-dog speed ω2 = i_ra ω_os of the requested gear.
    pub w2_rad_s: f64,
    /// The requested gear's stage ratios.
    pub gear: Gear,
    /// The sub-algorithm chosen at the start (80).
    pub mode: SyncMode,
    /// The look-up curves of the requested gear.
    pub curves: &'a GearCurves,
    /// Split and range in the requested positions, not moving.
    pub stages_ready: bool,
    /// max(t_sp, t_ra): estimated remaining split/range actuation time (s).
    pub t_stage_s: f64,
    /// Dog free-fly time t1 − t0 (s).
    pub t_fly_s: f64,
    /// Engine low idle (rad/s).
    pub idle_rad_s: f64,
}

/// The decision of a policy for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Solenoid duty 0 (exhaust) … 1 (load).
    pub duty: f64,
    /// Enable the dog.
    pub enable: bool,
    /// The phase to report.
    pub phase: SyncPhase,
    /// The moving sub-algorithm's t_sync(Δω) (s), if it computes one.
    pub t_sync_s: Option<f64>,
}

/// Duty and dog-enable rules of one algorithm, inside a synchronization.
pub trait Policy: Send {
    /// Name of the algorithm, as [`crate::baselines::by_name`] accepts it and reports show it.
    fn name(&self) -> &'static str;
    /// A new synchronization starts (reset per-sync state).
    fn start(&mut self, ctx: &Ctx);
    /// Decide duty and enable. Once `enable` was returned the frame keeps the dog enabled and the
    /// duty of later cycles is still the policy's.
    fn decide(&mut self, ctx: &Ctx, phase: SyncPhase) -> Decision;
    /// The dog reached the faces (estimated: enable time + t1 − t0) with this mismatch.
    fn contact(&mut self, _ctx: &Ctx, _dw1_rad_s: f64) {}
}

/// Sub-algorithm selection (80): moving if ω_out ≥ ω_idle / (2 i_sp i_ma i_ra).
pub fn select_mode(idle_rad_s: f64, g: &Gear, w_os_rad_s: f64) -> SyncMode {
    if w_os_rad_s >= idle_rad_s / (2.0 * g.total()) {
        SyncMode::Moving
    } else {
        SyncMode::NotMoving
    }
}

/// Mismatch speed from the sensors (3): Δω = ω_is / (i_sp i_ma) − i_ra ω_os.
pub fn mismatch(g: &Gear, w_is: f64, w_os: f64) -> f64 {
    w_is / (g.i_sp * g.i_ma) - g.i_ra * w_os
}

/// Estimated remaining actuation time of a stage (s) (Figure 51): falls with slope −1 from `t_rep_s`
/// from the moment `since` the new position was requested; 0 when the stage is not shifted.
fn remaining(since: Option<Duration>, t_rep_s: f64, now: Duration) -> f64 {
    since.map_or(0.0, |t0| {
        (t_rep_s - (now.as_secs_f64() - t0.as_secs_f64())).max(0.0)
    })
}

/// The common frame of every synchronizer; generic over the decision policy.
pub struct Synchronizer<P: Policy> {
    policy: P,
    gears: Vec<Gear>,
    curves: Vec<Option<GearCurves>>,
    rig: Rig,
    idle_rad_s: f64,
    t_fly_s: f64,
    /// Representative split / range actuation times (0.2 s / 0.4 s).
    t_split_s: f64,
    t_range_s: f64,
    observer: PressureObserver,
    /// The previous cycle's time.
    last_now: Option<Duration>,
    duty: f64,
    enable: bool,
    phase: SyncPhase,
    mode: SyncMode,
    gear: u8,
    /// When the synchronization started, and when the dog started moving.
    t_start: Duration,
    t_enable: Option<Duration>,
    contact_done: bool,
    actuations: u32,
    /// When the split / range actuator started moving towards the requested position.
    split_since: Option<Duration>,
    range_since: Option<Duration>,
    abort: Option<AbortReason>,
    t_sync_s: Option<f64>,
}

impl<P: Policy> Synchronizer<P> {
    /// Build for one rig from the parameters and a table checked against them.
    pub fn new(params: &Params, lut: &Lut, rig: Rig, policy: P) -> Result<Self, SyncError> {
        lut.check(params, "look-up table")?;
        let mut curves = vec![None; 256];
        for g in &params.gears {
            let c = lut.gear(g.gear, rig).ok_or(SyncError::LutMissingGear {
                path: "look-up table".into(),
                gear: g.gear,
                rig,
            })?;
            curves[g.gear as usize] = Some(c.clone());
        }
        Ok(Self {
            policy,
            gears: params.gears.clone(),
            curves,
            rig,
            idle_rad_s: params.idle_rad_s(),
            t_fly_s: params.dog.t_fly_s,
            t_split_s: 0.2,
            t_range_s: 0.4,
            observer: PressureObserver::new(&params.pneumatics),
            last_now: None,
            duty: 0.0,
            enable: false,
            phase: SyncPhase::Idle,
            mode: SyncMode::None,
            gear: 0,
            t_start: Duration::ZERO,
            t_enable: None,
            contact_done: false,
            actuations: 0,
            split_since: None,
            range_since: None,
            abort: None,
            t_sync_s: None,
        })
    }

    /// The rig the synchronizer was built for.
    pub fn rig(&self) -> Rig {
        self.rig
    }
    /// The policy (the algorithm's own state).
    pub fn policy(&self) -> &P {
        &self.policy
    }
    /// The pressure observer.
    pub fn observer(&self) -> &PressureObserver {
        &self.observer
    }

    fn observer_predict(&self, dt: f64) -> f64 {
        self.observer.predict(dt, 1.0)
    }

    fn gear_of(&self, g: u8) -> Option<Gear> {
        self.gears.iter().copied().find(|x| x.gear == g)
    }

    fn out(&self, dw: f64, resid: Option<f64>) -> SyncOutputs {
        SyncOutputs {
            duty: self.duty,
            dog_enable: self.enable,
            mode: self.mode,
            phase: self.phase,
            p_est_pa: self.observer.p_hat_pa(),
            dw_rad_s: dw,
            t_sync_s: self.t_sync_s,
            p_residual_pa: resid,
            actuations: self.actuations,
            abort: self.abort,
        }
    }

    fn set_duty(&mut self, u: f64) {
        let u = u.clamp(0.0, 1.0);
        if u > 0.5 && self.duty <= 0.5 {
            self.actuations += 1;
        }
        self.duty = u;
    }

    fn go_abort(&mut self, why: AbortReason) {
        self.phase = SyncPhase::Aborted;
        self.abort = Some(why);
        self.duty = 0.0;
        self.enable = false;
        self.t_enable = None;
        self.t_sync_s = None;
        tracing::debug!(reason = ?why, gear = self.gear, "synchronization aborted");
    }
}

impl<P: Policy> Controller for Synchronizer<P> {
    fn name(&self) -> &'static str {
        self.policy.name()
    }

    fn step(&mut self, now: Duration, inp: &SyncInputs) -> SyncOutputs {
        // the cycle's time in seconds for the arithmetic below (converted here, once)
        let now_s = now.as_secs_f64();
        // 1. observer: integrate the duty applied since the last cycle
        let dt = self
            .last_now
            .map_or(0.0, |t| (now_s - t.as_secs_f64()).clamp(0.0, DT_MAX));
        self.last_now = Some(now);
        self.observer.step(dt, self.duty);
        let resid = self.observer.compare(inp.p_sensor_pa);
        let p_hat = self.observer.p_hat_pa();
        let p_next = if self.duty > 0.5 || self.phase != SyncPhase::Loading {
            self.observer_predict(if dt > 0.0 { dt } else { 0.01 })
        } else {
            p_hat
        };

        let req = inp.requested_gear;
        let gear = self.gear_of(req);
        let plausible = inp.w_is_rad_s.is_finite()
            && inp.w_os_rad_s.is_finite()
            && (-1.0..=W_IS_MAX).contains(&inp.w_is_rad_s)
            && (-1.0..=W_OS_MAX).contains(&inp.w_os_rad_s);
        let dw = gear.map_or(0.0, |g| mismatch(&g, inp.w_is_rad_s, inp.w_os_rad_s));

        // stage actuation-time estimates (Figure 51): from the moment the actuator starts moving
        // towards the new position the remaining time falls with slope −1 from its representative
        // duration; a stage that must still move but has not started counts its full duration
        let mut t_stage = 0.0f64;
        let mut stages_ready = true;
        if gear.is_some() {
            let split_needed =
                inp.split_shifting || (inp.split_pos - split_pos_of(req)).abs() > 0.5;
            let range_needed =
                inp.range_shifting || (inp.range_pos - range_pos_of(req)).abs() > 0.5;
            if inp.split_shifting && self.split_since.is_none() {
                self.split_since = Some(now);
            }
            if !split_needed {
                self.split_since = None;
            }
            if inp.range_shifting && self.range_since.is_none() {
                self.range_since = Some(now);
            }
            if !range_needed {
                self.range_since = None;
            }
            let rem = |needed: bool, since: Option<Duration>, t_rep: f64| match (needed, since) {
                (false, _) => 0.0,
                (true, None) => t_rep,
                (true, s) => remaining(s, t_rep, now),
            };
            t_stage = rem(split_needed, self.split_since, self.t_split_s).max(rem(
                range_needed,
                self.range_since,
                self.t_range_s,
            ));
            stages_ready = !split_needed && !range_needed;
        }
        let active = matches!(
            self.phase,
            SyncPhase::Waiting | SyncPhase::Loading | SyncPhase::Exhausting | SyncPhase::DogEnabled
        );

        // 2. aborts
        if active {
            if req != self.gear {
                self.go_abort(AbortReason::RequestWithdrawn);
            } else if inp.phase == ShiftPhase::ToothOnTooth {
                self.go_abort(AbortReason::ToothOnTooth);
            } else if !plausible {
                self.go_abort(AbortReason::ImplausibleSpeeds);
            }
        }
        if self.phase == SyncPhase::Aborted && !plausible {
            self.abort = Some(AbortReason::ImplausibleSpeeds);
        }

        // 3. done / idle
        if self.phase == SyncPhase::DogEnabled
            && matches!(
                inp.phase,
                ShiftPhase::Engaged | ShiftPhase::ClosingClutch | ShiftPhase::InGear
            )
            && inp.current_gear == self.gear
        {
            self.phase = SyncPhase::Done;
            self.duty = 0.0;
            self.enable = false;
            self.t_sync_s = None;
            tracing::debug!(
                gear = self.gear,
                actuations = self.actuations,
                "synchronization done"
            );
        }
        if matches!(
            self.phase,
            SyncPhase::Done | SyncPhase::Aborted | SyncPhase::Idle
        ) && (req == 0 || req == inp.current_gear)
            && inp.phase == ShiftPhase::InGear
        {
            self.phase = SyncPhase::Idle;
            self.mode = SyncMode::None;
            self.duty = 0.0;
            self.enable = false;
        }

        // 4. start a synchronization: main gearbox in neutral, clutch open, a gear requested
        let can_start = matches!(self.phase, SyncPhase::Idle | SyncPhase::Aborted)
            && plausible
            && req != 0
            && req != inp.current_gear
            && matches!(inp.phase, ShiftPhase::InNeutral | ShiftPhase::WaitingForDog)
            && gear.is_some()
            && self.curves.get(req as usize).is_some_and(|c| c.is_some());
        let g = match gear {
            Some(g) => g,
            None => {
                if !active {
                    self.duty = 0.0;
                }
                return self.out(dw, resid);
            }
        };
        let w2 = g.i_ra * inp.w_os_rad_s;
        if can_start {
            self.gear = req;
            self.mode = select_mode(self.idle_rad_s, &g, inp.w_os_rad_s);
            self.phase = if self.mode == SyncMode::Moving {
                SyncPhase::Waiting
            } else {
                SyncPhase::Loading
            };
            self.t_start = now;
            self.t_enable = None;
            self.contact_done = false;
            self.actuations = 0;
            self.abort = None;
            self.duty = 0.0;
            self.enable = false;
            let curves = self.curves[req as usize].as_ref().expect("checked");
            let ctx = Ctx {
                now_s,
                t_s: 0.0,
                dt_s: dt,
                dw_rad_s: dw,
                p_hat_pa: p_hat,
                p_next_load_pa: p_next,
                w2_rad_s: w2,
                gear: g,
                mode: self.mode,
                curves,
                stages_ready,
                t_stage_s: t_stage,
                t_fly_s: self.t_fly_s,
                idle_rad_s: self.idle_rad_s,
            };
            self.policy.start(&ctx);
            tracing::debug!(gear = req, mode = ?self.mode, dw_rad_s = dw, "synchronization started");
        }

        if matches!(
            self.phase,
            SyncPhase::Waiting | SyncPhase::Loading | SyncPhase::Exhausting | SyncPhase::DogEnabled
        ) {
            let curves = self.curves[self.gear as usize].as_ref().expect("checked");
            let ctx = Ctx {
                now_s,
                t_s: now_s - self.t_start.as_secs_f64(),
                dt_s: dt,
                dw_rad_s: dw,
                p_hat_pa: p_hat,
                p_next_load_pa: p_next,
                w2_rad_s: w2,
                gear: g,
                mode: self.mode,
                curves,
                stages_ready,
                t_stage_s: t_stage,
                t_fly_s: self.t_fly_s,
                idle_rad_s: self.idle_rad_s,
            };
            // the dog starts when the sequencer reports it moving; it reaches the faces t1 − t0 later
            if self.enable && self.t_enable.is_none() && inp.phase == ShiftPhase::DogMoving {
                self.t_enable = Some(now);
            }
            if let Some(te) = self.t_enable {
                if !self.contact_done && now.saturating_sub(te).as_secs_f64() >= self.t_fly_s - 1e-9
                {
                    self.contact_done = true;
                    self.policy.contact(&ctx, dw);
                }
            }
            let d = self.policy.decide(&ctx, self.phase);
            self.set_duty(d.duty);
            self.t_sync_s = d.t_sync_s;
            if d.enable {
                self.enable = true;
            }
            self.phase = if self.enable {
                SyncPhase::DogEnabled
            } else {
                d.phase
            };
        } else {
            self.duty = 0.0;
            self.enable = false;
        }
        self.out(dw, resid)
    }
}

/// The thesis' look-up synchronizer (Figure 54): not-moving and moving sub-algorithms.
#[derive(Debug, Clone, Default)]
pub struct ThesisPolicy;

/// The thesis algorithm behind the frame.
pub type Thesis = Synchronizer<ThesisPolicy>;

impl Thesis {
    /// The thesis synchronizer for `rig`, with the curves of `lut` (fails if a gear's curves are missing).
    pub fn thesis(params: &Params, lut: &Lut, rig: Rig) -> Result<Self, SyncError> {
        Synchronizer::new(params, lut, rig, ThesisPolicy)
    }
}

impl Policy for ThesisPolicy {
    fn name(&self) -> &'static str {
        "thesis"
    }
    fn start(&mut self, _ctx: &Ctx) {}

    fn decide(&mut self, c: &Ctx, phase: SyncPhase) -> Decision {
        let (dw, p) = (c.dw_rad_s, c.p_hat_pa);
        let hold = |phase| Decision {
            duty: 0.0,
            enable: false,
            phase,
            t_sync_s: None,
        };
        match c.mode {
            SyncMode::NotMoving | SyncMode::None => {
                let nm = &c.curves.not_moving;
                match phase {
                    // load → exhaust curve → exhaust → starting curve → enable (3.2.3)
                    SyncPhase::Loading | SyncPhase::Waiting => {
                        if nm.starting_curve.crossed(dw, p) && c.stages_ready {
                            Decision {
                                enable: true,
                                ..hold(SyncPhase::DogEnabled)
                            }
                        } else if nm.exhaust_curve.crossed(dw, c.p_next_load_pa.max(p)) {
                            // stop loading when the next cycle would cross the exhaust curve: ending
                            // right of the curve is safe (the starting zone is entered at its bottom),
                            // overshooting it is not (the exhaust may pass above the starting zone)
                            hold(SyncPhase::Exhausting)
                        } else {
                            Decision {
                                duty: 1.0,
                                ..hold(SyncPhase::Loading)
                            }
                        }
                    }
                    SyncPhase::Exhausting => {
                        if nm.starting_curve.crossed(dw, p) && c.stages_ready {
                            Decision {
                                enable: true,
                                ..hold(SyncPhase::DogEnabled)
                            }
                        } else {
                            hold(SyncPhase::Exhausting)
                        }
                    }
                    _ => Decision {
                        enable: true,
                        ..hold(SyncPhase::DogEnabled)
                    },
                }
            }
            SyncMode::Moving => {
                let Some(w) = c.curves.moving_window(c.w2_rad_s) else {
                    return hold(SyncPhase::Waiting);
                };
                let t_sync = w.t_sync_s.at(dw);
                let crossed = w.limit_curve.crossed(dw, p);
                match phase {
                    // idle until max(t_sp, t_ra) ≤ t_sync(Δω) (3.2.4)
                    SyncPhase::Waiting => {
                        if crossed && c.stages_ready {
                            Decision {
                                enable: true,
                                t_sync_s: Some(t_sync),
                                ..hold(SyncPhase::DogEnabled)
                            }
                        } else if !crossed && c.t_stage_s <= t_sync {
                            Decision {
                                duty: 1.0,
                                t_sync_s: Some(t_sync),
                                ..hold(SyncPhase::Loading)
                            }
                        } else {
                            Decision {
                                t_sync_s: Some(t_sync),
                                ..hold(SyncPhase::Waiting)
                            }
                        }
                    }
                    // load until the limit curve is crossed, then exhaust and enable together
                    SyncPhase::Loading => {
                        if crossed && c.stages_ready {
                            Decision {
                                enable: true,
                                t_sync_s: Some(t_sync),
                                ..hold(SyncPhase::DogEnabled)
                            }
                        } else {
                            Decision {
                                duty: 1.0,
                                t_sync_s: Some(t_sync),
                                ..hold(SyncPhase::Loading)
                            }
                        }
                    }
                    _ => Decision {
                        enable: true,
                        ..hold(SyncPhase::DogEnabled)
                    },
                }
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::time::Duration;

    /// `x` seconds as the controller's clock.
    fn secs(x: f64) -> Duration {
        Duration::from_secs_f64(x)
    }
    use crate::lut::*;

    /// A small synthetic table: straight curves that make every transition easy to provoke.
    pub(crate) fn synthetic_lut(p: &Params) -> Lut {
        let mut curves = vec![];
        for g in &p.gears {
            for rig in [Rig::Bench, Rig::Vehicle] {
                let nm = NotMoving {
                    // exhaust curve: p from 1 bar at 5 rad/s to 9 bar at 25 rad/s
                    exhaust_curve: Curve::from_points(&[(5.0, 1.0e5), (25.0, 9.0e5)]),
                    // starting curve: p from 1 bar at 6 rad/s to 5 bar at 10 rad/s
                    starting_curve: Curve::from_points(&[(6.0, 1.0e5), (10.0, 5.0e5)]),
                    window_rad_s: 2.0,
                    prior_art: PriorArtWindow {
                        dw1_lo_rad_s: 10.0,
                        dw1_hi_rad_s: 12.0,
                        dw0_enable_rad_s: 30.0,
                    },
                    ..Default::default()
                };
                let mw = MovingWindow {
                    w2_rad_s: 10.0,
                    // limit curve: p from 1 bar at 0 rad/s to 9 bar at 20 rad/s
                    limit_curve: Curve::from_points(&[(0.0, 1.0e5), (20.0, 9.0e5)]),
                    t_sync_s: Table {
                        x: vec![0.0, 100.0],
                        y: vec![0.0, 0.5],
                    },
                    window_rad_s: 3.0,
                    ..Default::default()
                };
                curves.push(GearCurves {
                    gear: g.gear,
                    rig,
                    dw_opt_rad_s: 4.0,
                    dw_exh_min_rad_s: 6.0,
                    w_out_sel_rad_s: p.idle_rad_s() / (2.0 * g.total()),
                    not_moving: nm,
                    moving: vec![mw],
                    moving_prior_art: PriorArtWindow {
                        dw1_lo_rad_s: -8.0,
                        dw1_hi_rad_s: -5.0,
                        dw0_enable_rad_s: 10.0,
                    },
                });
            }
        }
        Lut {
            format_version: LUT_FORMAT_VERSION,
            params_hash: p.hash_hex(),
            generator: "synthetic test table".into(),
            t_fly_s: p.dog.t_fly_s,
            curves,
        }
    }

    fn sync() -> (Params, Thesis) {
        let p = Params::thesis();
        let lut = synthetic_lut(&p);
        let s = Thesis::thesis(&p, &lut, Rig::Vehicle).unwrap();
        (p, s)
    }

    /// Inputs for gear `g` with mismatch `dw` and output speed `w_os` in sequencer phase `ph`.
    fn at(p: &Params, g: u8, dw: f64, w_os: f64, ph: ShiftPhase) -> SyncInputs {
        let gr = p.gear(g).unwrap();
        SyncInputs {
            w_is_rad_s: (dw + gr.i_ra * w_os) * gr.i_sp * gr.i_ma,
            w_os_rad_s: w_os,
            requested_gear: g,
            current_gear: 0,
            phase: ph,
            split_pos: split_pos_of(g),
            range_pos: range_pos_of(g),
            ..Default::default()
        }
    }

    #[test]
    fn mismatch_and_selector_eq_80() {
        let p = Params::thesis();
        let g = p.gear(1).unwrap();
        let dw = mismatch(&g, 100.0, 2.0);
        assert!((dw - (100.0 / (0.95 * 2.842) - 4.65 * 2.0)).abs() < 1e-12);
        // half of low idle in gear 1: 600 rpm / 2 / 12.55 → 2.503 rad/s at the output
        let w_sel = p.idle_rad_s() / (2.0 * g.total());
        assert!((w_sel - 62.83 / 2.0 / 12.554).abs() < 0.01, "{w_sel}");
        assert_eq!(
            select_mode(p.idle_rad_s(), &g, w_sel * 0.99),
            SyncMode::NotMoving
        );
        assert_eq!(select_mode(p.idle_rad_s(), &g, w_sel), SyncMode::Moving);
    }

    #[test]
    fn refuses_a_table_of_other_parameters() {
        let p = Params::thesis();
        let mut lut = synthetic_lut(&p);
        lut.params_hash = "deadbeefdeadbeef".into();
        let e = Thesis::thesis(&p, &lut, Rig::Vehicle)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("deadbeefdeadbeef"), "{e}");
        let mut lut = synthetic_lut(&p);
        lut.curves.retain(|c| c.gear != 7);
        let e = Thesis::thesis(&p, &lut, Rig::Vehicle)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("gear 7"), "{e}");
    }

    #[test]
    fn idle_until_a_gear_is_requested_in_neutral() {
        let (p, mut s) = sync();
        let mut i = at(&p, 1, 20.0, 0.0, ShiftPhase::OpeningClutch);
        let o = s.step(secs(0.0), &i);
        assert_eq!(
            (o.phase, o.duty, o.dog_enable),
            (SyncPhase::Idle, 0.0, false)
        );
        i.requested_gear = 0;
        i.phase = ShiftPhase::InNeutral;
        assert_eq!(s.step(secs(0.01), &i).phase, SyncPhase::Idle);
    }

    #[test]
    fn not_moving_load_exhaust_enable_with_one_load_phase() {
        let (p, mut s) = sync();
        // right of the exhaust curve at ambient: load
        let o = s.step(secs(0.0), &at(&p, 1, 20.0, 0.0, ShiftPhase::InNeutral));
        assert_eq!(
            (o.mode, o.phase, o.duty),
            (SyncMode::NotMoving, SyncPhase::Loading, 1.0)
        );
        assert_eq!(o.actuations, 1);
        // keep loading until the exhaust curve: at 20 rad/s the curve is at 7 bar
        let mut t = 0.0;
        let mut o = o;
        while o.phase == SyncPhase::Loading {
            t += 0.01;
            o = s.step(secs(t), &at(&p, 1, 20.0, 0.0, ShiftPhase::InNeutral));
            assert!(t < 1.0);
        }
        assert_eq!((o.phase, o.duty), (SyncPhase::Exhausting, 0.0));
        assert!(
            o.p_est_pa > 5.0e5 && o.p_est_pa < 7.0e5,
            "exhausts one cycle before p̂ would cross the curve's 7 bar: {}",
            o.p_est_pa
        );
        // exhausting, right of the starting curve: stay
        let o = s.step(
            secs(t + 0.01),
            &at(&p, 1, 12.0, 0.0, ShiftPhase::WaitingForDog),
        );
        assert_eq!(
            (o.phase, o.duty, o.dog_enable),
            (SyncPhase::Exhausting, 0.0, false)
        );
        // left of the starting curve: enable, no new load phase
        let o = s.step(
            secs(t + 0.02),
            &at(&p, 1, 5.9, 0.0, ShiftPhase::WaitingForDog),
        );
        assert_eq!(
            (o.phase, o.duty, o.dog_enable),
            (SyncPhase::DogEnabled, 0.0, true)
        );
        assert_eq!(o.actuations, 1);
        // engaged: done
        let mut i = at(&p, 1, 0.0, 0.0, ShiftPhase::Engaged);
        i.current_gear = 1;
        let o = s.step(secs(t + 0.2), &i);
        assert_eq!((o.phase, o.dog_enable), (SyncPhase::Done, false));
        i.phase = ShiftPhase::InGear;
        assert_eq!(s.step(secs(t + 0.3), &i).phase, SyncPhase::Idle);
    }

    #[test]
    fn not_moving_already_left_of_the_exhaust_curve_does_not_load() {
        let (p, mut s) = sync();
        let o = s.step(secs(0.0), &at(&p, 3, 5.5, 0.0, ShiftPhase::InNeutral));
        assert_eq!(
            (o.phase, o.duty, o.actuations),
            (SyncPhase::DogEnabled, 0.0, 0)
        );
    }

    #[test]
    fn not_moving_waits_for_split_and_range_before_enabling() {
        let (p, mut s) = sync();
        let mut i = at(&p, 2, 4.0, 0.0, ShiftPhase::InNeutral);
        i.split_shifting = true;
        let o = s.step(secs(0.0), &i);
        assert_eq!((o.phase, o.dog_enable), (SyncPhase::Exhausting, false));
        i.split_shifting = false;
        i.phase = ShiftPhase::WaitingForDog;
        assert!(s.step(secs(0.01), &i).dog_enable);
    }

    #[test]
    fn moving_idles_while_stages_take_longer_than_t_sync() {
        let (p, mut s) = sync();
        // gear 7 from 5: range shifts (0.4 s); Δω = 40 rad/s → t_sync = 0.2 s
        let mut i = at(&p, 7, 40.0, 30.0, ShiftPhase::InNeutral);
        i.range_pos = -1.0;
        i.range_shifting = true;
        let o = s.step(secs(0.0), &i);
        assert_eq!(
            (o.mode, o.phase, o.duty),
            (SyncMode::Moving, SyncPhase::Waiting, 0.0)
        );
        assert!((o.t_sync_s.unwrap() - 0.2).abs() < 1e-9);
        // t_ra = 0.4 − t; loading starts once 0.4 − t ≤ 0.2
        let mut t = 0.0;
        let mut o = o;
        while o.phase == SyncPhase::Waiting {
            t += 0.01;
            o = s.step(secs(t), &i);
        }
        assert!((t - 0.2).abs() < 0.011, "load started at {t}");
        assert_eq!(
            (o.phase, o.duty, o.actuations),
            (SyncPhase::Loading, 1.0, 1)
        );
    }

    #[test]
    fn moving_exhausts_and_enables_in_the_same_cycle_at_the_limit_curve() {
        let (p, mut s) = sync();
        let o = s.step(secs(0.0), &at(&p, 5, 30.0, 30.0, ShiftPhase::InNeutral));
        assert_eq!((o.phase, o.duty), (SyncPhase::Loading, 1.0));
        // at Δω = 10 the limit curve is at 5 bar: load until p̂ ≥ 5 bar
        let mut t = 0.0;
        let mut o = o;
        while o.phase == SyncPhase::Loading {
            t += 0.01;
            o = s.step(secs(t), &at(&p, 5, 10.0, 30.0, ShiftPhase::WaitingForDog));
            assert!(t < 1.0);
        }
        assert!(o.p_est_pa >= 5e5);
        assert_eq!(
            (o.phase, o.duty, o.dog_enable, o.actuations),
            (SyncPhase::DogEnabled, 0.0, true, 1)
        );
    }

    #[test]
    fn moving_holds_the_load_until_range_is_in_position() {
        let (p, mut s) = sync();
        let mut i = at(&p, 7, 30.0, 30.0, ShiftPhase::InNeutral);
        i.range_shifting = true;
        s.step(secs(0.0), &i);
        s.step(secs(0.3), &i);
        // limit curve crossed (Δω = −1) but range still moving: keep loading
        let mut j = at(&p, 7, -1.0, 30.0, ShiftPhase::InNeutral);
        j.range_shifting = true;
        let o = s.step(secs(0.31), &j);
        assert_eq!(
            (o.phase, o.duty, o.dog_enable),
            (SyncPhase::Loading, 1.0, false)
        );
        j.range_shifting = false;
        let o = s.step(secs(0.32), &j);
        assert_eq!(
            (o.phase, o.duty, o.dog_enable, o.actuations),
            (SyncPhase::DogEnabled, 0.0, true, 1)
        );
    }

    #[test]
    fn aborts_on_withdrawn_request_tooth_on_tooth_and_implausible_speeds_then_retries() {
        let (p, mut s) = sync();
        s.step(secs(0.0), &at(&p, 1, 20.0, 0.0, ShiftPhase::InNeutral));
        // request withdrawn
        let mut i = at(&p, 1, 20.0, 0.0, ShiftPhase::InNeutral);
        i.requested_gear = 0;
        let o = s.step(secs(0.01), &i);
        assert_eq!(
            (o.phase, o.duty, o.abort),
            (SyncPhase::Aborted, 0.0, Some(AbortReason::RequestWithdrawn))
        );
        // new request: a new synchronization
        let o = s.step(secs(0.02), &at(&p, 3, 20.0, 0.0, ShiftPhase::InNeutral));
        assert_eq!((o.phase, o.actuations), (SyncPhase::Loading, 1));
        // tooth-on-tooth reported
        let o = s.step(secs(0.03), &at(&p, 3, 1.0, 0.0, ShiftPhase::ToothOnTooth));
        assert_eq!(
            (o.phase, o.abort, o.dog_enable),
            (SyncPhase::Aborted, Some(AbortReason::ToothOnTooth), false)
        );
        // retry when the sequencer waits again: already left of both curves → enable without loading
        let o = s.step(secs(0.5), &at(&p, 3, 1.0, 0.0, ShiftPhase::WaitingForDog));
        assert_eq!(
            (o.phase, o.dog_enable, o.actuations),
            (SyncPhase::DogEnabled, true, 0)
        );
        // implausible speeds
        let mut i = at(&p, 3, 1.0, 0.0, ShiftPhase::DogMoving);
        i.w_is_rad_s = f64::NAN;
        let o = s.step(secs(0.51), &i);
        assert_eq!(
            (o.phase, o.abort, o.duty, o.dog_enable),
            (
                SyncPhase::Aborted,
                Some(AbortReason::ImplausibleSpeeds),
                0.0,
                false
            )
        );
        i.w_is_rad_s = 1e4;
        assert_eq!(s.step(secs(0.52), &i).phase, SyncPhase::Aborted);
    }

    #[test]
    fn observer_integrates_the_commanded_duty_and_ignores_the_sensor() {
        let (p, mut s) = sync();
        let (_, mut s2) = sync();
        let mut i = at(&p, 1, 40.0, 0.0, ShiftPhase::InNeutral);
        let mut last = 0.0;
        for k in 0..5 {
            i.p_sensor_pa = Some(1.0e5 * k as f64);
            let o = s.step(secs(0.01 * k as f64), &i);
            let mut j = i;
            j.p_sensor_pa = None;
            let o2 = s2.step(secs(0.01 * k as f64), &j);
            assert_eq!(o.p_est_pa, o2.p_est_pa);
            assert!(o.p_est_pa >= last);
            last = o.p_est_pa;
            assert!(o.p_residual_pa.is_some() && o2.p_residual_pa.is_none());
        }
        assert!(last > 3e5, "loading for 40 ms raised p̂ to {last}");
    }
}
