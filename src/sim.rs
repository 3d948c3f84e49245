//! In-process closed loop of the gearbox plant and a synchronizer at a fixed control cycle
//! (10 ms), no CAN. Shift scenarios, per-shift results and the summary the `sim` command prints.
//!
//! Pure: time is simulated, nothing is read from the clock; the same seed gives the same result.

use dogsync_base::rng::Rng;
use dogsync_physics::params::{Params, Rig};
use dogsync_plant::bench::HiddenEffects;
use dogsync_plant::{
    to_sync_inputs, Contact, Initial, Plant, PlantConfig, PlantInputs, PlantOutputs,
};
use dogsync_sync::{Controller, ShiftPhase, SyncInputs, SyncOutputs};
use serde::Serialize;
use std::time::Duration;

/// Control cycle.
pub const CYCLE: Duration = Duration::from_millis(10);
/// Control cycle (s).
pub const CYCLE_S: f64 = CYCLE.as_secs_f64();

/// `k` control cycles: the loops' clock is a cycle count times the period.
fn cycles(k: u64) -> Duration {
    Duration::from_nanos(CYCLE.as_nanos() as u64 * k)
}

/// Errors of the closed loop.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The plant refused its configuration or initial state.
    #[error(transparent)]
    Plant(#[from] dogsync_plant::PlantError),
    /// A shift names a gear the parameters do not have.
    #[error("gear {0} is not in the gear table")]
    UnknownGear(u8),
}

/// Kind of a shift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// Pulling away in a gear from standstill in neutral.
    Launch,
    /// A shift into a higher gear while driving.
    Upshift,
}

/// One shift to simulate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Shift {
    /// Launch or upshift.
    pub kind: Kind,
    /// Gear before the shift (0 = neutral).
    pub from: u8,
    /// Gear to engage.
    pub to: u8,
    /// Output shaft speed (rad/s).
    pub w_os_rad_s: f64,
    /// Seed of this shift's ξ draws.
    pub seed: u64,
}

impl Shift {
    /// The plant's state before this shift: neutral at standstill (launch) or in `from` (upshift).
    pub(crate) fn initial(&self) -> Initial {
        match self.kind {
            Kind::Launch => Initial::Neutral {
                gear_positions: self.to,
                w_os_rad_s: 0.0,
            },
            Kind::Upshift => Initial::InGear {
                gear: self.from,
                w_os_rad_s: self.w_os_rad_s,
            },
        }
    }
}

/// Scenario families of the `sim` command: `Launch` (launches only), `Upshift` (upshifts only),
/// `Mixed` (launches and upshifts in turn).
// No doc comments on the variants: clap would print them as help of the possible values.
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scenario {
    Launch,
    Upshift,
    Mixed,
}

/// A launch in `gear` from standstill.
pub fn launch(gear: u8, seed: u64) -> Shift {
    Shift {
        kind: Kind::Launch,
        from: 0,
        to: gear,
        w_os_rad_s: 0.0,
        seed,
    }
}

/// Draw the shifts of a scenario: launches in gears 1–6 at standstill; upshifts into gears 3–12
/// from two gears below (main or range stage) or one below (split and main), at engine speeds in
/// the old gear spread over 1300–2000 rpm (the gear's usable range).
pub fn scenario(p: &Params, sc: Scenario, n: usize, seed: u64) -> Vec<Shift> {
    let mut rng = Rng::new(seed);
    let n_gears = p.gears.len() as u8;
    (0..n)
        .map(|k| {
            let s = rng.next_u64();
            let is_launch = match sc {
                Scenario::Launch => true,
                Scenario::Upshift => false,
                Scenario::Mixed => k % 2 == 0,
            };
            if is_launch {
                let g = 1 + (rng.uniform() * 6.0).floor().min(5.0) as u8;
                launch(g.min(n_gears), s)
            } else {
                let to = 3
                    + (rng.uniform() * (n_gears - 2) as f64)
                        .floor()
                        .min((n_gears - 3) as f64) as u8;
                let from = if to % 2 == 1 && rng.uniform() < 0.5 {
                    to - 1
                } else {
                    to - 2
                };
                let g = p.gear(from).expect("gear in table");
                let w_e = dogsync_physics::params::rpm_to_rad_s(rng.range(1300.0, 2000.0));
                Shift {
                    kind: Kind::Upshift,
                    from,
                    to,
                    w_os_rad_s: w_e / g.total(),
                    seed: s,
                }
            }
        })
        .collect()
}

/// One recorded control cycle.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Sample {
    /// Episode time (s).
    pub t_s: f64,
    /// Mismatch speed Δω across the dog (eq 3), the synchronizer's (rad/s).
    pub dw_rad_s: f64,
    /// The synchronizer's chamber pressure estimate p̂, absolute (Pa).
    pub p_est_pa: f64,
    /// The plant's true chamber pressure, absolute (Pa).
    pub p_true_pa: f64,
    /// Commanded solenoid duty, 0 (exhaust) … 1 (load).
    pub duty: f64,
    /// Commanded dog enable.
    pub dog_enable: bool,
    /// The plant's shift phase (GBX_STATUS code 0…8).
    pub phase: u8,
    /// The synchronizer's phase (its number).
    pub sync_phase: u8,
    /// Input shaft speed (rad/s).
    pub w_is_rad_s: f64,
    /// Split actuator position, −1 (low) … 1 (high).
    pub split_pos: f64,
    /// Range actuator position, −1 (low) … 1 (high).
    pub range_pos: f64,
    /// Main shift position, −1 … 1, 0 = neutral.
    pub main_pos: f64,
}

/// Result of one shift.
#[derive(Debug, Clone, Serialize)]
pub struct ShiftResult {
    /// The shift simulated.
    pub shift: Shift,
    /// Mode the synchronizer chose (1 not moving, 2 moving).
    pub mode: u8,
    /// Each face contact of the sliding dog, in order.
    pub contacts: Vec<Contact>,
    /// The gear engaged.
    pub engaged: bool,
    /// A face contact ended in a permanent tooth-on-tooth.
    pub tooth_on_tooth: bool,
    /// Largest number of load phases within one synchronization.
    pub actuations_max: u32,
    /// From phase 3 (clutch open / main in neutral) to the first face contact (s).
    pub sync_time_s: Option<f64>,
    /// Time of phase 3 entry, and the end of the shift (in gear) (s, episode clock).
    pub t_neutral_s: Option<f64>,
    /// End of the shift, in gear (s, episode clock).
    pub t_done_s: Option<f64>,
    /// Every control cycle of the shift (not serialized).
    #[serde(skip)]
    pub trace: Vec<Sample>,
}

impl ShiftResult {
    pub(crate) fn first_contact(&self) -> Option<&Contact> {
        self.contacts.first()
    }
}

/// The two clocks of the in-process loop at the start of an episode: the controller's instant `now`
/// and the plant's seconds clock `plant_s`. The plant integrates differences of successive times, so
/// each caller keeps the seconds clock its figures were computed with (`Plant::step_s`).
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    /// The controller's instant.
    pub now: Duration,
    /// The plant's time (s).
    pub plant_s: f64,
}

impl Clock {
    /// Both clocks `k` cycles later.
    fn after(self, k: u64) -> Clock {
        Clock {
            now: self.now + cycles(k),
            plant_s: self.plant_s + k as f64 * CYCLE_S,
        }
    }
}

/// The instant of one control cycle: its number `k` in the episode, the episode clock `te`
/// (`k`·[`CYCLE_S`], s) and both clocks of the loop `k` cycles after the episode's start.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    /// Cycle number in the episode.
    pub k: u64,
    /// Episode time (s).
    pub te: f64,
    /// The controller's instant.
    pub now: Duration,
    /// The plant's time (s).
    pub plant_s: f64,
}

/// What one cycle of the in-process loop produced.
pub struct Stepped<'a> {
    /// The plant's outputs at `now`.
    pub plant: &'a PlantOutputs,
    /// What the controller was given (the plant's outputs as signals).
    pub inputs: &'a SyncInputs,
    /// What the controller decided (the plant's inputs of the next cycle).
    pub outputs: &'a SyncOutputs,
    /// The plant model (attempts, configuration).
    pub model: &'a Plant,
}

/// The in-process coupling of plant and controller: the plant's outputs go to the controller as
/// signals ([`to_sync_inputs`]), the controller's duty and dog enable drive the plant from the next
/// cycle on; no codec, no gateway, no jitter. (The loop over the CAN contract, through the codec
/// and the gateway core, is [`crate::replay::closed_loop::run_episodes`].)
pub struct InProcess<'c> {
    plant: Plant,
    ctl: &'c mut dyn Controller,
    out: SyncOutputs,
}

impl<'c> InProcess<'c> {
    /// `plant` at its initial state, `ctl` with its clock wherever it is; no command yet.
    pub fn new(plant: Plant, ctl: &'c mut dyn Controller) -> Self {
        InProcess {
            plant,
            ctl,
            out: SyncOutputs::default(),
        }
    }

    /// Run cycles from `t0`: each cycle steps the plant on the previous decision with the gear
    /// `request(tick)`, steps the controller on what the plant reports, hands both to `each` and
    /// advances both clocks by one cycle; it stops after the first cycle for which `each` returns
    /// true. Returns the clocks after the last cycle.
    pub fn run(
        &mut self,
        t0: Clock,
        request: impl Fn(&Tick) -> u8,
        mut each: impl FnMut(&Tick, &Stepped<'_>) -> bool,
    ) -> Clock {
        let mut k = 0u64;
        loop {
            let at = t0.after(k);
            let c = Tick {
                k,
                te: k as f64 * CYCLE_S,
                now: at.now,
                plant_s: at.plant_s,
            };
            let inp = PlantInputs {
                duty: self.out.duty,
                dog_enable: self.out.dog_enable,
                requested_gear: request(&c),
            };
            let po = self.plant.step_s(c.plant_s, &inp);
            let si = to_sync_inputs(&po);
            self.out = self.ctl.step(c.now, &si);
            let stop = each(
                &c,
                &Stepped {
                    plant: &po,
                    inputs: &si,
                    outputs: &self.out,
                    model: &self.plant,
                },
            );
            k += 1;
            if stop {
                return t0.after(k);
            }
        }
    }
}

/// Run one shift with `ctl`, starting at global time `t0` (the controller's clock keeps running
/// across shifts), on the plant of `p` without hidden effects. Returns the result and the time at the end.
pub fn run_shift(
    p: &Params,
    ctl: &mut dyn Controller,
    rig: Rig,
    shift: &Shift,
    t0: f64,
    record: bool,
) -> Result<(ShiftResult, f64), SimError> {
    run_shift_on(p, &HiddenEffects::default(), ctl, rig, shift, t0, record)
}

/// [`run_shift`] on the plant of `p` with the hidden `effects` switched on (`PlantConfig::effects`);
/// the controller brings its own parameters and tables.
pub(crate) fn run_shift_on(
    p: &Params,
    effects: &HiddenEffects,
    ctl: &mut dyn Controller,
    rig: Rig,
    shift: &Shift,
    t0: f64,
    record: bool,
) -> Result<(ShiftResult, f64), SimError> {
    let cfg = PlantConfig {
        rig,
        seed: shift.seed,
        effects: effects.clone(),
        ..PlantConfig::default()
    };
    let init = shift.initial();
    p.gear(shift.to)
        .map_err(|_| SimError::UnknownGear(shift.to))?;
    let plant = Plant::new(p, cfg, init)?;
    let mut res = ShiftResult {
        shift: *shift,
        mode: 0,
        contacts: vec![],
        engaged: false,
        tooth_on_tooth: false,
        actuations_max: 0,
        sync_time_s: None,
        t_neutral_s: None,
        t_done_s: None,
        trace: vec![],
    };
    let settle = 1.0;
    let t_end = settle + 6.0;
    let mut started = false;
    let mut lp = InProcess::new(plant, ctl);
    // the controller's clock counts cycles from the shift's start; the plant keeps the seconds
    // clock the figures were computed with
    let start = Clock {
        now: Duration::from_secs_f64(t0),
        plant_s: t0,
    };
    let t1 = lp.run(
        start,
        |c| if c.te >= settle { shift.to } else { shift.from },
        |c, st| {
            let (te, po, out, plant) = (c.te, st.plant, st.outputs, st.model);
            if let Some(ct) = &po.contact {
                if res.sync_time_s.is_none() {
                    res.sync_time_s = res.t_neutral_s.map(|t| te - t);
                }
                res.tooth_on_tooth |= !ct.engaged;
                res.engaged |= ct.engaged;
                let mut ct = ct.clone();
                ct.t1_s -= t0;
                res.contacts.push(ct);
            }
            if po.phase == ShiftPhase::InNeutral && res.t_neutral_s.is_none() && te >= settle {
                res.t_neutral_s = Some(te);
            }
            if out.mode as u8 != 0 && res.mode == 0 && te >= settle {
                res.mode = out.mode as u8;
            }
            res.actuations_max =
                res.actuations_max
                    .max(if te >= settle { out.actuations } else { 0 });
            if record {
                res.trace.push(Sample {
                    t_s: te,
                    dw_rad_s: out.dw_rad_s,
                    p_est_pa: out.p_est_pa,
                    p_true_pa: po.p_true_pa,
                    duty: out.duty,
                    dog_enable: out.dog_enable,
                    phase: po.phase.code(),
                    sync_phase: out.phase as u8,
                    w_is_rad_s: po.w_is_rad_s,
                    split_pos: po.split_pos,
                    range_pos: po.range_pos,
                    main_pos: po.main_pos,
                });
            }
            started |= te >= settle && po.phase != ShiftPhase::InGear;
            let done = started && po.phase == ShiftPhase::InGear && po.current_gear == shift.to;
            let stuck = started
                && po.phase == ShiftPhase::ToothOnTooth
                && plant.attempts() >= plant.config().max_attempts;
            if done {
                res.t_done_s = Some(te);
            }
            done || stuck || te >= t_end
        },
    );
    Ok((res, t1.plant_s))
}

/// Cycles per shift of [`record_inputs`] and the cycle at which the new gear is requested.
pub(crate) const RECORD_CYCLES: usize = 300;
pub(crate) const RECORD_REQUEST_AT: usize = 50;

/// The controller inputs of `shifts` run in closed loop with `ctl` on the default (vehicle) plant,
/// `RECORD_CYCLES` cycles each with the new gear requested from cycle `RECORD_REQUEST_AT`, as
/// `(now, inputs)` on one running clock: the input trace the controller step benchmarks replay.
pub fn record_inputs(
    p: &Params,
    ctl: &mut dyn Controller,
    shifts: &[Shift],
) -> Result<Vec<(Duration, SyncInputs)>, SimError> {
    let mut rec = Vec::with_capacity(shifts.len() * RECORD_CYCLES);
    let mut t0 = Clock {
        now: Duration::ZERO,
        plant_s: 0.0,
    };
    for s in shifts {
        let cfg = PlantConfig {
            seed: s.seed,
            ..Default::default()
        };
        let mut lp = InProcess::new(Plant::new(p, cfg, s.initial())?, &mut *ctl);
        t0 = lp.run(
            t0,
            |c| {
                if c.k >= RECORD_REQUEST_AT as u64 {
                    s.to
                } else {
                    s.from
                }
            },
            |c, st| {
                rec.push((c.now, *st.inputs));
                c.k + 1 >= RECORD_CYCLES as u64
            },
        );
    }
    Ok(rec)
}

/// Summary of many shifts (the `sim --json` contract keys first).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Shifts simulated.
    pub shifts: usize,
    /// Shifts that ended in a permanent tooth-on-tooth.
    pub tooth_on_tooth: usize,
    /// Largest number of load phases within one synchronization.
    pub actuations_per_sync_max: u32,
    /// Mean |Δω| at the first face contact (rad/s; NaN without contacts).
    pub mean_abs_dw_contact_rad_s: f64,
    /// 95th percentile of |Δω| at the first face contact (rad/s).
    pub p95_abs_dw_contact_rad_s: f64,
    /// Mean synchronization time, phase 3 to the first face contact (s).
    pub mean_sync_time_s: f64,
    /// Mean post-engagement torsional peak of the engaging contacts (eq 1) (N m).
    pub torsional_peak_nm_mean: f64,
    /// Name of the synchronizer that ran.
    pub algorithm: String,
    /// The scenario family.
    pub scenario: String,
    /// The output side simulated.
    pub rig: Rig,
    /// Seed the shifts were drawn with.
    pub seed: u64,
    /// Launches among the shifts.
    pub launches: usize,
    /// Upshifts among the shifts.
    pub upshifts: usize,
    /// Shifts whose gear did not engage.
    pub not_engaged: usize,
    /// Mean synchronization time of the launches (s).
    pub launch_mean_sync_time_s: f64,
    /// Mean synchronization time of the upshifts (s).
    pub upshift_mean_sync_time_s: f64,
    /// Mean |Δω| at the first face contact of the launches (rad/s).
    pub launch_mean_abs_dw_contact_rad_s: f64,
    /// Mean |Δω| at the first face contact of the upshifts (rad/s).
    pub upshift_mean_abs_dw_contact_rad_s: f64,
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn p95(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let idx = ((0.95 * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    s[idx]
}

/// Aggregate shift results.
pub fn summarize(
    rs: &[ShiftResult],
    algorithm: &str,
    scenario: &str,
    rig: Rig,
    seed: u64,
) -> Summary {
    let dw = |k: Option<Kind>| -> Vec<f64> {
        rs.iter()
            .filter(|r| k.is_none_or(|k| r.shift.kind == k))
            .filter_map(|r| r.first_contact().map(|c| c.dw1_rad_s.abs()))
            .collect()
    };
    let ts = |k: Option<Kind>| -> Vec<f64> {
        rs.iter()
            .filter(|r| k.is_none_or(|k| r.shift.kind == k))
            .filter_map(|r| r.sync_time_s)
            .collect()
    };
    let peaks: Vec<f64> = rs
        .iter()
        .flat_map(|r| {
            r.contacts
                .iter()
                .filter(|c| c.engaged)
                .map(|c| c.torsional_peak_nm)
        })
        .collect();
    let all = dw(None);
    Summary {
        shifts: rs.len(),
        tooth_on_tooth: rs.iter().filter(|r| r.tooth_on_tooth).count(),
        actuations_per_sync_max: rs.iter().map(|r| r.actuations_max).max().unwrap_or(0),
        mean_abs_dw_contact_rad_s: mean(&all),
        p95_abs_dw_contact_rad_s: p95(&all),
        mean_sync_time_s: mean(&ts(None)),
        torsional_peak_nm_mean: mean(&peaks),
        algorithm: algorithm.into(),
        scenario: scenario.into(),
        rig,
        seed,
        launches: rs.iter().filter(|r| r.shift.kind == Kind::Launch).count(),
        upshifts: rs.iter().filter(|r| r.shift.kind == Kind::Upshift).count(),
        not_engaged: rs.iter().filter(|r| !r.engaged).count(),
        launch_mean_sync_time_s: mean(&ts(Some(Kind::Launch))),
        upshift_mean_sync_time_s: mean(&ts(Some(Kind::Upshift))),
        launch_mean_abs_dw_contact_rad_s: mean(&dw(Some(Kind::Launch))),
        upshift_mean_abs_dw_contact_rad_s: mean(&dw(Some(Kind::Upshift))),
    }
}

/// Run a list of shifts in order with one controller (as one TCU would).
pub fn run_all(
    p: &Params,
    ctl: &mut dyn Controller,
    rig: Rig,
    shifts: &[Shift],
) -> Result<Vec<ShiftResult>, SimError> {
    run_all_on(p, &HiddenEffects::default(), ctl, rig, shifts)
}

/// [`run_all`] on the plant of `p` with the hidden `effects` switched on.
pub fn run_all_on(
    p: &Params,
    effects: &HiddenEffects,
    ctl: &mut dyn Controller,
    rig: Rig,
    shifts: &[Shift],
) -> Result<Vec<ShiftResult>, SimError> {
    let mut t = 0.0;
    let mut out = Vec::with_capacity(shifts.len());
    for s in shifts {
        let (r, t2) = run_shift_on(p, effects, ctl, rig, s, t, false)?;
        t = t2;
        out.push(r);
    }
    Ok(out)
}

/// One scenario of a plant comparison: the same shifts on the same plant, once with the synchronizer
/// on its nominal parameters and tables, once on those regenerated from the plant's parameter file.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The scenario family.
    pub scenario: String,
    /// Shifts simulated with each synchronizer.
    pub shifts: usize,
    /// Seed the shifts were drawn with.
    pub seed: u64,
    /// The synchronizer on its nominal parameters and tables.
    pub nominal: Summary,
    /// The synchronizer on the tables regenerated from the plant's parameter file.
    pub fitted: Summary,
}

/// Run `shifts` of `scenario` on the plant (`plant`, `effects`) with each controller in turn (each one
/// a TCU of its own, its clock running across the shifts) and summarise both.
#[allow(clippy::too_many_arguments)]
pub fn compare(
    plant: &Params,
    effects: &HiddenEffects,
    nominal: &mut dyn Controller,
    fitted: &mut dyn Controller,
    algorithm: &str,
    rig: Rig,
    scenario_family: Scenario,
    shifts: usize,
    seed: u64,
) -> Result<Comparison, SimError> {
    let name = format!("{scenario_family:?}").to_lowercase();
    let list = scenario(plant, scenario_family, shifts, seed);
    let a = run_all_on(plant, effects, nominal, rig, &list)?;
    let b = run_all_on(plant, effects, fitted, rig, &list)?;
    Ok(Comparison {
        scenario: name.clone(),
        shifts,
        seed,
        nominal: summarize(&a, algorithm, &name, rig, seed),
        fitted: summarize(&b, algorithm, &name, rig, seed),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testkit::{committed_lut, thesis};

    #[test]
    fn recorded_inputs_follow_the_closed_loop_on_one_running_clock() {
        let p = Params::thesis();
        let mut ctl = thesis(&p, &committed_lut(&p), Rig::Vehicle);
        let shifts = [launch(1, 3), scenario(&p, Scenario::Upshift, 1, 5)[0]];
        let rec = record_inputs(&p, &mut *ctl, &shifts).unwrap();
        assert_eq!(rec.len(), 2 * RECORD_CYCLES);
        for (k, (t, _)) in rec.iter().enumerate() {
            assert_eq!(*t, CYCLE * k as u32, "cycle {k} at {t:?}");
        }
        for (s, chunk) in shifts.iter().zip(rec.chunks(RECORD_CYCLES)) {
            let (before, after) = chunk.split_at(RECORD_REQUEST_AT);
            assert!(before.iter().all(|(_, i)| i.requested_gear == s.from));
            assert!(after.iter().all(|(_, i)| i.requested_gear == s.to));
            // the controller acted on the plant: the shift left its starting gear
            assert!(
                after.iter().any(|(_, i)| i.phase != ShiftPhase::InGear),
                "{s:?} never left the gear"
            );
        }
        // the upshift starts at its output shaft speed, the launch at standstill
        assert_eq!(rec[0].1.w_os_rad_s, 0.0);
        let w_os = rec[RECORD_CYCLES].1.w_os_rad_s;
        assert!((w_os - shifts[1].w_os_rad_s).abs() < 0.05 * shifts[1].w_os_rad_s);
    }

    /// The stuck-sensor detector on the closed loop's traces.
    mod stuck_sensor {
        use super::super::*;
        use crate::testkit::{committed_lut, thesis};
        use dogsync_sync::stuck::{StuckConfig, StuckInputs, StuckSensorDetector};
        use std::time::Duration;

        const RAD_S_TO_RPM: f64 = 60.0 / (2.0 * std::f64::consts::PI);

        fn ms(x: u64) -> Duration {
            Duration::from_millis(x)
        }

        fn det() -> StuckSensorDetector {
            StuckSensorDetector::new(&Params::thesis(), StuckConfig::default()).unwrap()
        }

        /// The closed loop (plant + thesis synchronizer), 40 mixed shifts, sensor quantised as on the
        /// wire: no false detection; the same traces with the speed frozen during a free, spinning
        /// stretch are detected.
        #[test]
        fn closed_loop_shifts_give_no_false_detection_and_a_freeze_is_found() {
            let p = Params::thesis();
            let rig = dogsync_physics::params::Rig::Vehicle;
            let mut ctl = thesis(&p, &committed_lut(&p), rig);
            let shifts = scenario(&p, Scenario::Mixed, 40, 7);
            let mut t0 = 0.0;
            let mut judged = 0u64;
            let mut found = 0u64;
            let mut frozen_runs = 0u64;
            for s in &shifts {
                let (r, t1) = run_shift(&p, ctl.as_mut(), rig, s, t0, true).unwrap();
                t0 = t1;
                let mut d = det();
                let q = |w: f64| (w * RAD_S_TO_RPM / 0.125).round() * 0.125;
                let inp = |x: &Sample, rpm: f64| StuckInputs {
                    input_rpm: Some(rpm),
                    // Phases 3–5 have the clutch open in the plant's sequencer.
                    clutch_pct: Some(if (3..=5).contains(&x.phase) {
                        100.0
                    } else {
                        0.0
                    }),
                    shift_phase: Some(x.phase),
                    // The split is shifting while it is between its end positions.
                    split_shifting: Some(x.split_pos.abs() < 1.0 - 1e-9),
                    p_est_pa: x.p_est_pa,
                };
                for (k, x) in r.trace.iter().enumerate() {
                    let v = d.step(ms(10 * k as u64), &inp(x, q(x.w_is_rad_s)));
                    assert!(
                        !v.is_stuck(),
                        "false detection at {:.2} s of {s:?}: {v:?} {x:?}",
                        x.t_s
                    );
                    judged += u64::from(d.is_judging());
                }
                // Freeze the speed from the first cycle that starts a free, spinning stretch of at
                // least 80 ms (the window is 50 ms), for 150 ms.
                let free =
                    |x: &Sample| (3..=5).contains(&x.phase) && x.split_pos.abs() >= 1.0 - 1e-9;
                let tr = &r.trace;
                let start = (0..tr.len().saturating_sub(8))
                    .find(|&i| q(tr[i].w_is_rad_s) > 100.0 && tr[i..i + 8].iter().all(free));
                if let Some(i) = start {
                    let held = q(r.trace[i].w_is_rad_s);
                    let mut d = det();
                    let end = (i + 15).min(r.trace.len());
                    let mut hit = false;
                    for (k, x) in r.trace[..end].iter().enumerate() {
                        let rpm = if k >= i { held } else { q(x.w_is_rad_s) };
                        let still_free = free(x);
                        hit |= d.step(ms(10 * k as u64), &inp(x, rpm)).is_stuck() && still_free;
                    }
                    frozen_runs += 1;
                    found += u64::from(hit);
                }
            }
            assert!(judged > 1000, "the detector judged only {judged} cycles");
            assert!(frozen_runs >= 30, "{frozen_runs}");
            assert_eq!(found, frozen_runs, "freezes found {found} of {frozen_runs}");
        }
    }
}
