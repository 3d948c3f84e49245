//! Recordings: a bench session (neutral, spin-ups with the clutch closed, clutch drive, coast-downs and
//! brake pulses) or vehicle closed-loop synchronizations (launches and upshifts with the generator's own
//! sequencer and synchronizer), sampled by an I/O unit with jitter, noise and quantisation, framed per
//! the wire contract, with frames lost on the bus.

use crate::plant::{k, output_inertia, Drive, Input, Output, Physics, Plant, State};
use crate::rng::Rand;
use crate::wire::{self, Frame, Status};

/// Which recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Bench session in neutral (the project's `bench-session` form).
    Bench,
    /// Closed-loop synchronizations in a vehicle (the project's `sync-session` form, rig vehicle).
    Vehicle,
}

impl Kind {
    /// The recording form's name: `bench_session` or `vehicle_sync_session`.
    pub fn name(&self) -> &'static str {
        match self {
            Kind::Bench => "bench_session",
            Kind::Vehicle => "vehicle_sync_session",
        }
    }
}

/// Conditions of a recording that are not physics under test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setup {
    /// Bench session or vehicle synchronizations.
    pub kind: Kind,
    /// Whether the bench chamber pressure sensor is fitted.
    pub pressure_sensor: bool,
    /// High split (even gears) instead of low.
    pub split_high: bool,
    /// Speed sensor noise, standard deviation (rpm).
    pub speed_noise_rpm: f64,
    /// Pressure sensor noise, standard deviation (kPa).
    pub pressure_noise_kpa: f64,
    /// Sampling instant scatter, uniform ± (s).
    pub sample_jitter_s: f64,
    /// Time-stamp scatter, uniform ± (s).
    pub stamp_jitter_s: f64,
    /// Probability that a frame is lost on the bus.
    pub loss: f64,
    /// Length of the recording (s).
    pub length_s: f64,
    /// Bench: output shaft turning freely at this speed (rpm) (0 = held at rest).
    pub output_rpm: f64,
    /// Clutch drive: time from engaged to fully open (s).
    pub clutch_travel_s: f64,
    /// Clutch position (%) where it stops transmitting torque.
    pub clutch_kiss_pct: f64,
    /// Engine speed response time constant (s).
    pub engine_tau_s: f64,
    /// Engine idle (rpm).
    pub idle_rpm: f64,
    /// Seed of the schedule, jitter, noise and loss.
    pub seed: u64,
}

/// One sensor sample as the physics had it (noise-free, unquantised) and whether a diagnosis models it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Sampling instant (s).
    pub t: f64,
    /// Input shaft speed (rad/s).
    pub w_is: f64,
    /// Output shaft speed (rad/s).
    pub w_os: f64,
    /// Chamber pressure [Pa, absolute].
    pub p: f64,
    /// Whether the thesis model covers the sample (clutch fully open).
    pub modelled: bool,
}

/// The controller's decision in each cycle, so that a replay applies the same commands.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Script {
    /// Commanded duty per cycle (1 = load).
    pub duty: Vec<f64>,
    /// Commanded dog enable per cycle.
    pub dog: Vec<bool>,
}

/// A recording.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The frames on both buses, time ordered.
    pub frames: Vec<Frame>,
    /// The noise-free samples behind the sensor frames.
    pub samples: Vec<Sample>,
    /// The commands of each cycle.
    pub script: Script,
    /// Frames transmitted and frames lost on the bus.
    pub sent: u64,
    /// Frames lost on the bus.
    pub lost: u64,
    /// Newton failures of the plant that needed a smaller step.
    pub refinements: u64,
}

/// Ratios of a gear (model.md table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gear {
    /// Gear number, 1..=12.
    pub n: i32,
    /// Split stage ratio.
    pub i_sp: f64,
    /// Main stage ratio.
    pub i_ma: f64,
    /// Range stage ratio.
    pub i_ra: f64,
}

/// Stage ratios of gear `n` (1..=12), from the model.md gear table.
pub fn gear(n: i32) -> Gear {
    let i_sp = if n % 2 == 1 { 0.95 } else { 0.741 };
    let m = ((n - 1) % 6) / 2;
    let i_ma = [2.842, 1.7144, 1.0526][m as usize];
    let i_ra = if n <= 6 { 4.65 } else { 1.0 };
    Gear {
        n,
        i_sp,
        i_ma,
        i_ra,
    }
}

fn total(g: &Gear) -> f64 {
    g.i_sp * g.i_ma * g.i_ra
}

const RPM: f64 = std::f64::consts::PI / 30.0;

/// Clutch position over time: ramps between engaged (0 %) and open (100 %).
#[derive(Debug, Clone, Default)]
struct Clutch {
    /// (start time, towards open) of each movement, time ordered.
    moves: Vec<(f64, bool)>,
    travel: f64,
    start_open: bool,
}

impl Clutch {
    fn pos(&self, t: f64) -> f64 {
        let mut pos = if self.start_open { 100.0 } else { 0.0 };
        for &(ts, open) in &self.moves {
            if t < ts {
                break;
            }
            let f = ((t - ts) / self.travel).min(1.0);
            let target = if open { 100.0 } else { 0.0 };
            pos += (target - pos) * f;
            let _ = f;
        }
        pos
    }
}

/// Torque capacity of the clutch at a position (N m).
fn capacity(pos: f64, kiss: f64) -> f64 {
    if pos >= kiss {
        0.0
    } else {
        800.0 * (1.0 - pos / kiss).powi(2)
    }
}

/// Engine speed: first order towards a target that changes at given times.
#[derive(Debug, Clone, Default)]
struct Engine {
    w: f64,
    t: f64,
    tau: f64,
    targets: Vec<(f64, f64)>,
}

impl Engine {
    fn target(&self, t: f64) -> f64 {
        let mut w = self.targets.first().map_or(0.0, |x| x.1);
        for &(ts, v) in &self.targets {
            if ts <= t {
                w = v;
            } else {
                break;
            }
        }
        w
    }
    fn advance(&mut self, t: f64) {
        if t > self.t {
            let tg = self.target(0.5 * (t + self.t));
            self.w = tg + (self.w - tg) * (-(t - self.t) / self.tau).exp();
            self.t = t;
        }
    }
}

/// Bench session plan: clutch moves, engine targets, brake pulses.
#[derive(Debug, Clone)]
struct BenchPlan {
    clutch: Clutch,
    engine: Engine,
    pulses: Vec<(f64, f64)>,
}

fn plan_bench(s: &Setup, rng: &mut Rand) -> BenchPlan {
    let idle = s.idle_rpm * RPM;
    let mut clutch = Clutch {
        moves: vec![],
        travel: s.clutch_travel_s,
        start_open: true,
    };
    let mut engine = Engine {
        w: idle,
        t: 0.0,
        tau: s.engine_tau_s,
        targets: vec![(0.0, idle)],
    };
    let mut pulses = Vec::new();
    let mut t = rng.between(0.2, 0.5);
    // a pulse at rest first: the chamber seen without the shaft
    if rng.chance(0.5) {
        let len = rng.between(0.05, 0.3);
        pulses.push((t, t + len));
        t += len + rng.between(0.6, 1.0);
    }
    let end = s.length_s - 0.3;
    while t < end - 2.0 {
        // spin-up with the clutch closed
        clutch.moves.push((t, false));
        engine.targets.push((t, rng.between(900.0, 1800.0) * RPM));
        t += s.clutch_travel_s + rng.between(1.0, 1.8);
        // clutch drive to open, engine back to idle
        clutch.moves.push((t, true));
        engine.targets.push((t + s.clutch_travel_s, idle));
        t += s.clutch_travel_s + rng.between(0.3, 1.2);
        let n = rng.index(4);
        for _ in 0..n {
            let len = (rng.between(0.04, 0.4) * 100.0).round() / 100.0;
            if t + len > end {
                break;
            }
            pulses.push((t, t + len));
            t += len + rng.between(0.4, 1.4);
        }
        t += rng.between(0.5, 4.0);
        if rng.chance(0.35) && t + 0.5 < end {
            let len = rng.between(0.05, 0.3);
            pulses.push((t, t + len));
            t += len + rng.between(0.5, 1.0);
        }
    }
    BenchPlan {
        clutch,
        engine,
        pulses,
    }
}

/// One synchronization of a vehicle session.
#[derive(Debug, Clone, Copy)]
struct Episode {
    start: f64,
    length: f64,
    launch: bool,
    from: i32,
    to: i32,
    t_req: f64,
    w_engine: f64,
    /// Synchronizer choices: exhaust margin above the target (rad/s), target mismatch at contact,
    /// lead time, initial wait.
    dw_exh: f64,
    dw_target: f64,
    lead_s: f64,
    wait_s: f64,
    neutral_s: f64,
    close_s: f64,
}

fn plan_vehicle(s: &Setup, rng: &mut Rand) -> Vec<Episode> {
    let base = if s.split_high { 2 } else { 1 };
    let ups = [
        (base, base + 2),
        (base + 2, base + 4),
        (base + 6, base + 8),
        (base + 8, base + 10),
    ];
    let mut out = Vec::new();
    let mut t = 0.0;
    while t + 1.9 < s.length_s {
        let launch = rng.chance(0.45);
        let (from, to) = if launch {
            (0, if rng.chance(0.5) { base } else { base + 2 })
        } else {
            ups[rng.index(4)]
        };
        let length = if launch { 1.8 } else { 1.6 };
        let ep = Episode {
            start: t,
            length,
            launch,
            from,
            to,
            t_req: t + rng.between(0.15, 0.35),
            w_engine: if launch {
                s.idle_rpm * RPM
            } else {
                rng.between(1300.0, 1900.0) * RPM
            },
            dw_exh: rng.between(0.5, 3.0),
            dw_target: if launch {
                rng.between(2.0, 5.0)
            } else {
                rng.between(-3.0, 0.0)
            },
            lead_s: rng.between(0.03, 0.07),
            wait_s: rng.between(0.0, 0.04),
            neutral_s: rng.between(0.08, 0.12),
            close_s: rng.between(0.12, 0.2),
        };
        t += length + 0.01;
        out.push(ep);
    }
    out
}

/// The synchronizer's own prediction with the configured (not the true) values: the mismatch speed after
/// `horizon_s` with the valve exhausting from now, from the measured speeds and its pressure estimate
/// (isothermal chamber, explicit 1 ms steps).
fn predict_mismatch(g: &Gear, w_is: f64, w_os: f64, p_est: f64, horizon_s: f64) -> f64 {
    let n = crate::plant::Nominal::CONFIG;
    let j = k::J_CS + (k::J_CL + k::J_IS) * g.i_sp * g.i_sp;
    let (mut w, mut p) = (w_is / g.i_sp, p_est);
    let steps = (horizon_s / 1e-3).round() as usize;
    for _ in 0..steps {
        let (m_e, _) = crate::plant::orifice(n.a_exh_m2, p, k::T_SUP, k::P_AMB);
        p += 1e-3 * k::R_GAS * k::T_SUP / k::V_CSB * m_e;
        let torque = n.a_nm + n.b_nms * w + n.c_csb * (p - k::P_AMB).max(0.0);
        w = (w - 1e-3 * torque / j).max(0.0);
    }
    w / g.i_ma - g.i_ra * w_os
}

/// The synchronizer's memory within an episode.
#[derive(Debug, Clone, Default)]
struct Sync {
    /// 0 idle, 1 waiting, 2 loading, 3 exhausting, 4 dog enabled, 5 done.
    phase: u8,
    t_phase4: Option<f64>,
    duty: f64,
    dog: bool,
}

impl Sync {
    /// One decision at time t from the last received sensor values and shift phase.
    fn decide(&mut self, t: f64, ep: &Episode, w_is: f64, w_os: f64, p_est: f64, shift_phase: u8) {
        let g = gear(ep.to);
        let dw = w_is / (g.i_sp * g.i_ma) - g.i_ra * w_os;
        match self.phase {
            0 | 1 => {
                if shift_phase == 4 {
                    let t4 = *self.t_phase4.get_or_insert(t);
                    self.phase = 1;
                    if ep.launch || t - t4 >= ep.wait_s {
                        self.phase = 2;
                        self.duty = 1.0;
                    }
                } else if shift_phase >= 1 {
                    self.phase = 1;
                }
            }
            2 => {
                if ep.launch {
                    // exhaust when the exhaust alone brings the mismatch to the target plus a margin
                    let after = predict_mismatch(&g, w_is, w_os, p_est, 0.15);
                    if after <= ep.dw_target + ep.dw_exh || dw <= ep.dw_target {
                        self.phase = 3;
                        self.duty = 0.0;
                    }
                } else {
                    // moving: exhaust and enable the dog together, aiming at contact after the lead time
                    let at_contact =
                        predict_mismatch(&g, w_is, w_os, p_est, k::T_FLY + ep.lead_s - 0.05);
                    if at_contact <= ep.dw_target || dw <= ep.dw_target {
                        self.phase = 4;
                        self.duty = 0.0;
                        self.dog = true;
                    }
                }
            }
            3 => {
                let at_contact = predict_mismatch(&g, w_is, w_os, p_est, k::T_FLY);
                if at_contact <= ep.dw_target || dw <= ep.dw_target {
                    self.phase = 4;
                    self.dog = true;
                }
            }
            4 if shift_phase >= 6 => {
                self.phase = 5;
                self.dog = false;
            }
            _ => {}
        }
        if let Some(t4) = self.t_phase4 {
            if self.phase >= 1 && self.phase < 4 && t - t4 > 1.0 {
                self.phase = 4;
                self.duty = 0.0;
                self.dog = true;
            }
        }
    }
}

/// The I/O unit's sequencer within an episode.
#[derive(Debug, Clone)]
struct Seq {
    phase: u8,
    current: i32,
    main_pos: f64,
    t_phase: f64,
    dog_at: Option<f64>,
    contact_at: Option<f64>,
    contact_sign: f64,
    engaged_at: Option<f64>,
    clutch: Clutch,
    done_at: Option<f64>,
}

/// Run a recording. With `replay` the controller's decisions are taken from the script and the samples
/// are the same instants, noise-free; the physics may differ.
pub fn run(s: &Setup, phys: &Physics, replay: Option<&Script>) -> Recorded {
    let mut plan_rng = Rand::new(s.seed ^ 0x51ab_0000_0000_0001);
    let mut rng = Rand::new(s.seed ^ 0x51ab_0000_0000_0002);
    let noisy = replay.is_none();
    let split = if s.split_high { 0.741 } else { 0.95 };
    let mut frames: Vec<Frame> = Vec::new();
    let mut samples = Vec::new();
    let mut script = Script::default();
    let (mut sent, mut lost) = (0u64, 0u64);
    let mut counters = [0u8; 3];
    let n_cycles = (s.length_s / 0.01).round() as usize;
    let quant = |x: f64, q: f64| if noisy { (x / q).round() * q } else { x };
    let mut emit =
        |frames: &mut Vec<Frame>, t: f64, bus: u8, id: u32, data: [u8; 8], u: f64| -> bool {
            sent += 1;
            if u < s.loss {
                lost += 1;
                false
            } else {
                frames.push(Frame { t, bus, id, data });
                true
            }
        };
    let idle = s.idle_rpm * RPM;
    let neutral = |g: &Gear, out: Output| Drive {
        i_sp: g.i_sp,
        i_ma: g.i_ma,
        i_ra: g.i_ra,
        input: Input::Free {
            cap_nm: 0.0,
            w_engine: idle,
        },
        output: out,
        faces: false,
    };
    let mut refinements = 0;

    match s.kind {
        Kind::Bench => {
            let mut plan = plan_bench(s, &mut plan_rng);
            let g = Gear {
                n: 0,
                i_sp: split,
                i_ma: 1.0,
                i_ra: 4.65,
            };
            let out = if s.output_rpm > 0.0 {
                Output::Free {
                    j_out: output_inertia(false, 4.65),
                }
            } else {
                Output::Held
            };
            let x0 = State {
                w_cs: 0.0,
                p: k::P_AMB,
                temp: k::T_SUP,
                w_os: s.output_rpm * RPM,
                th: 0.0,
                lag_p: k::P_AMB,
                lag_wis: 0.0,
                lag_wos: s.output_rpm * RPM,
            };
            let mut pl = Plant::new(*phys, x0, neutral(&g, out));
            pl.reset(0.0, x0, neutral(&g, out));
            let kiss = s.clutch_kiss_pct;
            let adv = |pl: &mut Plant, plan: &mut BenchPlan, t_end: f64| {
                while pl.t < t_end - 1e-12 {
                    let t1 = (pl.t + 1e-3).min(t_end);
                    let tm = 0.5 * (pl.t + t1);
                    plan.engine.advance(tm);
                    let cap = capacity(plan.clutch.pos(tm), kiss);
                    pl.drive.input = Input::Free {
                        cap_nm: cap,
                        w_engine: plan.engine.w,
                    };
                    pl.advance(t1);
                }
            };
            let status = Status {
                requested_gear: 0,
                current_gear: 0,
                phase: 3,
                main_pos: 0.0,
                split_pos: if s.split_high { 1.0 } else { -1.0 },
                range_pos: -1.0,
            };
            for c in 0..n_cycles {
                let base = c as f64 * 0.01;
                let u: [f64; 8] = std::array::from_fn(|_| rng.unit() * 2.0 - 1.0);
                let l: [f64; 3] = std::array::from_fn(|_| rng.unit());
                let z: [f64; 3] = std::array::from_fn(|_| rng.gauss());
                let ts = base + 0.001 + u[0] * s.sample_jitter_s;
                adv(&mut pl, &mut plan, ts);
                let (wis, wos, p) = pl.sensed();
                let pos = plan.clutch.pos(ts);
                samples.push(Sample {
                    t: ts,
                    w_is: wis,
                    w_os: wos,
                    p,
                    modelled: pos >= 100.0 - 1e-9,
                });
                let nz = if noisy { 1.0 } else { 0.0 };
                let in_rpm = quant((wis / RPM + nz * z[0] * s.speed_noise_rpm).max(0.0), 0.125);
                let out_rpm = quant((wos / RPM + nz * z[1] * s.speed_noise_rpm).max(0.0), 0.125);
                let p_kpa = s
                    .pressure_sensor
                    .then(|| quant(p / 1000.0 + nz * z[2] * s.pressure_noise_kpa, 0.05));
                let d = wire::sensors(in_rpm, out_rpm, p_kpa, quant(pos, 0.4), counters[0]);
                counters[0] = (counters[0] + 1) & 15;
                emit(
                    &mut frames,
                    base + 0.001 + u[1] * s.stamp_jitter_s,
                    1,
                    wire::ID_SENSORS,
                    d,
                    l[0],
                );
                let d = wire::status(&status, counters[1]);
                counters[1] = (counters[1] + 1) & 15;
                emit(
                    &mut frames,
                    base + 0.0015 + u[2] * s.stamp_jitter_s,
                    1,
                    wire::ID_STATUS,
                    d,
                    l[1],
                );
                // the bench command, sent at +3 ms
                let tc = base + 0.003 + u[3] * s.stamp_jitter_s;
                let duty = match replay {
                    Some(sc) => sc.duty[c],
                    None => {
                        if plan.pulses.iter().any(|&(a, b)| tc >= a && tc < b) {
                            1.0
                        } else {
                            0.0
                        }
                    }
                };
                script.duty.push(duty);
                script.dog.push(false);
                adv(&mut pl, &mut plan, tc);
                let d = wire::command(duty * 100.0, false, 0, 0, counters[2]);
                counters[2] = (counters[2] + 1) & 15;
                if emit(&mut frames, tc, 1, wire::ID_CMD, d, l[2]) {
                    pl.command(tc, duty);
                }
            }
            refinements += pl.refinements;
        }
        Kind::Vehicle => {
            let eps = plan_vehicle(s, &mut plan_rng);
            let x0 = State {
                w_cs: 0.0,
                p: k::P_AMB,
                temp: k::T_SUP,
                w_os: 0.0,
                th: 0.0,
                lag_p: k::P_AMB,
                lag_wis: 0.0,
                lag_wos: 0.0,
            };
            let g0 = gear(if s.split_high { 2 } else { 1 });
            let mut pl = Plant::new(*phys, x0, neutral(&g0, Output::Held));
            let mut c = 0usize;
            let mut last_rx: (f64, f64) = (0.0, 0.0);
            let mut last_phase: u8 = 0;
            let mut requested = 0;
            let mut p_est = k::P_AMB;
            let mut cmd_in_force = (0.0, false);
            for (ie, ep) in eps.iter().enumerate() {
                let gf = if ep.launch {
                    gear(ep.to)
                } else {
                    gear(ep.from)
                };
                let gt = gear(ep.to);
                let w_os0 = if ep.launch {
                    0.0
                } else {
                    ep.w_engine / total(&gf)
                };
                let x = State {
                    w_cs: if ep.launch {
                        ep.w_engine / gf.i_sp
                    } else {
                        w_os0 * gf.i_ra * gf.i_ma
                    },
                    p: k::P_AMB,
                    temp: k::T_SUP,
                    w_os: w_os0,
                    th: pl.x.th,
                    lag_p: 0.0,
                    lag_wis: 0.0,
                    lag_wos: 0.0,
                };
                let drive0 = if ep.launch {
                    Drive {
                        input: Input::Free {
                            cap_nm: capacity(0.0, s.clutch_kiss_pct),
                            w_engine: ep.w_engine,
                        },
                        ..neutral(&gt, Output::Held)
                    }
                } else {
                    Drive {
                        i_sp: gf.i_sp,
                        i_ma: gf.i_ma,
                        i_ra: gf.i_ra,
                        input: Input::Tied,
                        output: Output::Held,
                        faces: false,
                    }
                };
                pl.reset(pl.t, x, drive0);
                let mut seq = Seq {
                    phase: 0,
                    current: ep.from,
                    main_pos: if ep.launch { 0.0 } else { 1.0 },
                    t_phase: ep.start,
                    dog_at: None,
                    contact_at: None,
                    contact_sign: 1.0,
                    engaged_at: None,
                    clutch: Clutch {
                        moves: vec![],
                        travel: s.clutch_travel_s,
                        start_open: false,
                    },
                    done_at: None,
                };
                let mut sync = Sync::default();
                let mut engine = Engine {
                    w: ep.w_engine,
                    t: ep.start,
                    tau: s.engine_tau_s,
                    targets: vec![(0.0, ep.w_engine)],
                };
                let launch_w_after = idle / total(&gt);
                let mut t8: Option<f64> = None;
                let hard_end = ep.start + ep.length + 1.5;
                let last_ep = ie + 1 == eps.len();
                loop {
                    let base = c as f64 * 0.01;
                    if base >= ep.start + ep.length && (seq.done_at.is_some() || base >= hard_end) {
                        break;
                    }
                    if c >= n_cycles && last_ep {
                        break;
                    }
                    let u: [f64; 8] = std::array::from_fn(|_| rng.unit() * 2.0 - 1.0);
                    let l: [f64; 6] = std::array::from_fn(|_| rng.unit());
                    let z: [f64; 3] = std::array::from_fn(|_| rng.gauss());
                    // the sequencer at the start of the cycle
                    let tb = base;
                    match seq.phase {
                        0 if seq.done_at.is_none() && tb >= ep.t_req => {
                            seq.phase = 1;
                            seq.t_phase = tb;
                            seq.clutch.moves.push((tb, true));
                            requested = ep.to;
                        }
                        1 if tb >= seq.t_phase + s.clutch_travel_s => {
                            seq.t_phase = tb;
                            seq.phase = if ep.launch { 3 } else { 2 };
                        }
                        2 => {
                            seq.main_pos = (1.0 - (tb - seq.t_phase) / ep.neutral_s).max(0.0);
                            if seq.main_pos <= 0.0 {
                                seq.phase = 3;
                                seq.current = 0;
                                seq.t_phase = tb;
                                pl.drive = Drive {
                                    i_sp: gt.i_sp,
                                    i_ma: gt.i_ma,
                                    i_ra: gt.i_ra,
                                    input: Input::Free {
                                        cap_nm: 0.0,
                                        w_engine: engine.w,
                                    },
                                    output: Output::Free {
                                        j_out: output_inertia(true, gt.i_ra),
                                    },
                                    faces: false,
                                };
                            }
                        }
                        3 => {
                            seq.phase = 4;
                            seq.t_phase = tb;
                        }
                        4 if seq.dog_at.is_some() => {
                            seq.phase = 5;
                            seq.t_phase = tb;
                        }
                        5 => {
                            if let Some(te) = seq.engaged_at {
                                if tb >= te {
                                    seq.phase = 6;
                                    seq.t_phase = tb;
                                    seq.current = ep.to;
                                    seq.main_pos = 1.0;
                                }
                            } else if let Some(tc) = seq.dog_at {
                                seq.main_pos = ((tb - tc) / k::T_FLY).clamp(0.0, 0.4);
                            }
                        }
                        6 if tb >= seq.t_phase + 0.02 => {
                            seq.phase = 8;
                            seq.t_phase = tb;
                            seq.clutch.moves.push((tb, false));
                            t8 = Some(tb);
                        }
                        8 if tb >= seq.t_phase + ep.close_s => {
                            seq.phase = 0;
                            seq.done_at = Some(tb);
                        }
                        _ => {}
                    }
                    let engaged = seq.engaged_at.is_some();
                    // physics advanced to a time in 1 ms chunks (clutch, engine, faces, engagement)
                    let adv = |pl: &mut Plant, seq: &mut Seq, engine: &mut Engine, t_end: f64| {
                        while pl.t < t_end - 1e-12 {
                            let mut t1 = (pl.t + 1e-3).min(t_end);
                            if let Some(tc) = seq.contact_at {
                                if pl.t < tc - 1e-9 && t1 > tc {
                                    t1 = tc;
                                }
                            }
                            let tm = 0.5 * (pl.t + t1);
                            engine.advance(tm);
                            if seq.engaged_at.is_some() {
                                // in gear: the output (vehicle or bench) carries the input
                                let w = match t8 {
                                    Some(t8) if ep.launch => {
                                        launch_w_after * (1.0 - (-(tm - t8) / 0.4).exp())
                                    }
                                    _ => pl.x.w_os,
                                };
                                pl.x.w_os = w;
                                pl.drive.input = Input::Tied;
                                pl.drive.output = Output::Held;
                                pl.drive.faces = false;
                            } else if let Input::Free { .. } = pl.drive.input {
                                let cap = capacity(seq.clutch.pos(tm), s.clutch_kiss_pct);
                                pl.drive.input = Input::Free {
                                    cap_nm: cap,
                                    w_engine: engine.w,
                                };
                            } else {
                                engine.w = pl.x.w_cs * pl.drive.i_sp;
                            }
                            if let Some(tc) = seq.contact_at {
                                if pl.t >= tc - 1e-12 && seq.engaged_at.is_none() {
                                    pl.drive.faces = true;
                                }
                            }
                            pl.advance(t1);
                            if pl.drive.faces && seq.engaged_at.is_none() {
                                let w1 = pl.drive.mismatch(pl.x.w_cs, pl.x.w_os);
                                let tc = seq.contact_at.unwrap_or(t1);
                                if w1 * seq.contact_sign <= 0.0 || w1.abs() < 0.02 || t1 - tc > 0.5
                                {
                                    seq.engaged_at = Some(t1);
                                }
                            }
                        }
                    };
                    // TC1 every 50 ms, EEC1 every 10 ms on the vehicle bus
                    if c.is_multiple_of(5) {
                        emit(
                            &mut frames,
                            base + 0.0002,
                            0,
                            wire::ID_TC1,
                            wire::tc1(requested),
                            l[0],
                        );
                    } else {
                        let _ = l[0];
                    }
                    adv(&mut pl, &mut seq, &mut engine, base + 0.0004);
                    let eng_rpm = engine.w / RPM;
                    emit(
                        &mut frames,
                        base + 0.0004 + u[4] * s.stamp_jitter_s,
                        0,
                        wire::ID_EEC1,
                        wire::eec1(quant(eng_rpm, 0.125)),
                        l[1],
                    );
                    // the I/O unit samples
                    let ts = base + 0.001 + u[0] * s.sample_jitter_s;
                    adv(&mut pl, &mut seq, &mut engine, ts);
                    let (wis, wos, p) = pl.sensed();
                    let pos = seq.clutch.pos(ts);
                    let fly_ok = match seq.dog_at {
                        None => true,
                        Some(td) => ts <= td + k::T_FLY - 0.02,
                    };
                    let modelled = pos >= 100.0 - 1e-9
                        && matches!(seq.phase, 3..=5)
                        && fly_ok
                        && !engaged
                        && matches!(pl.drive.input, Input::Free { .. });
                    samples.push(Sample {
                        t: ts,
                        w_is: wis,
                        w_os: wos,
                        p,
                        modelled,
                    });
                    let nz = if noisy { 1.0 } else { 0.0 };
                    let in_rpm = quant((wis / RPM + nz * z[0] * s.speed_noise_rpm).max(0.0), 0.125);
                    let out_rpm =
                        quant((wos / RPM + nz * z[1] * s.speed_noise_rpm).max(0.0), 0.125);
                    let p_kpa = s
                        .pressure_sensor
                        .then(|| quant(p / 1000.0 + nz * z[2] * s.pressure_noise_kpa, 0.05));
                    let d = wire::sensors(in_rpm, out_rpm, p_kpa, quant(pos, 0.4), counters[0]);
                    counters[0] = (counters[0] + 1) & 15;
                    if emit(
                        &mut frames,
                        base + 0.001 + u[1] * s.stamp_jitter_s,
                        1,
                        wire::ID_SENSORS,
                        d,
                        l[2],
                    ) {
                        last_rx = (in_rpm * RPM, out_rpm * RPM);
                    }
                    let st = Status {
                        requested_gear: requested,
                        current_gear: seq.current,
                        phase: seq.phase,
                        main_pos: seq.main_pos,
                        split_pos: if s.split_high { 1.0 } else { -1.0 },
                        range_pos: if gt.i_ra > 1.0 { -1.0 } else { 1.0 },
                    };
                    let d = wire::status(&st, counters[1]);
                    counters[1] = (counters[1] + 1) & 15;
                    if emit(
                        &mut frames,
                        base + 0.0015 + u[2] * s.stamp_jitter_s,
                        1,
                        wire::ID_STATUS,
                        d,
                        l[3],
                    ) {
                        last_phase = seq.phase;
                    }
                    // the gateway decides at +3 ms
                    let tc = base + 0.003 + u[3] * s.stamp_jitter_s;
                    let (duty, dog) = match replay {
                        Some(sc) => (
                            sc.duty.get(c).copied().unwrap_or(0.0),
                            sc.dog.get(c).copied().unwrap_or(false),
                        ),
                        None => {
                            sync.decide(tc, ep, last_rx.0, last_rx.1, p_est, last_phase);
                            (sync.duty, sync.dog)
                        }
                    };
                    script.duty.push(duty);
                    script.dog.push(dog);
                    adv(&mut pl, &mut seq, &mut engine, tc);
                    let mode = if ep.launch { 1 } else { 2 };
                    let d = wire::command(duty * 100.0, dog, mode, sync.phase, counters[2]);
                    counters[2] = (counters[2] + 1) & 15;
                    if emit(&mut frames, tc, 1, wire::ID_CMD, d, l[4]) {
                        pl.command(tc, duty);
                        cmd_in_force = (duty, dog);
                    }
                    if cmd_in_force.1 && seq.dog_at.is_none() && seq.phase == 4 {
                        seq.dog_at = Some(tc);
                        seq.contact_at = Some(tc + k::T_FLY);
                        let dw = pl.drive.mismatch(pl.x.w_cs, pl.x.w_os);
                        seq.contact_sign = if dw >= 0.0 { 1.0 } else { -1.0 };
                    }
                    // the gateway's own pressure estimate (isothermal, configured values), 1 ms steps
                    for _ in 0..10 {
                        let v = cmd_in_force.0;
                        let (m_l, _) =
                            crate::plant::orifice(v * 4.6814e-4, p_est, k::T_SUP, k::P_SUP);
                        let (m_e, _) =
                            crate::plant::orifice((1.0 - v) * 3.5053e-4, p_est, k::T_SUP, k::P_AMB);
                        p_est += 1e-3 * k::R_GAS * k::T_SUP / k::V_CSB * (m_l + m_e);
                    }
                    let dw_meas = last_rx.0 / (gt.i_sp * gt.i_ma) - gt.i_ra * last_rx.1;
                    emit(
                        &mut frames,
                        tc + 0.0002,
                        1,
                        wire::ID_SYNC,
                        wire::sync_status(p_est / 1000.0, dw_meas),
                        l[5],
                    );
                    c += 1;
                }
                refinements += 0;
                if c >= n_cycles {
                    break;
                }
            }
            refinements += pl.refinements;
        }
    }
    frames.sort_by(|a, b| a.t.partial_cmp(&b.t).unwrap());
    Recorded {
        frames,
        samples,
        script,
        sent,
        lost,
        refinements,
    }
}
