//! Offline replay (`dogsync replay LOG --offline`): the recorded inputs drive the gateway's own
//! per-cycle core ([`crate::daemon::gateway::core::GatewayCore`], the very code `dogsync gateway` runs:
//! input checks, stale/implausible safe state, observer + synchronizer, TX gate) as fast as
//! possible with time taken from the log, and its GW_CSB_CMD / GW_SYNC_STATUS are compared with the
//! recorded ones.
//!
//! A control cycle is taken at every recorded GW_CSB_CMD (the gateway's own cycle instants), with
//! the inputs received before it; a log without commands is cycled every 10 ms of log time. The
//! gateway's own recorded outputs (ETC1/ETC2/address claim from its SA, the forwarded TC1 copy on
//! the gearbox interface) are not fed back as inputs. The core's time is the log time since the
//! first frame, so a recording of `dogsync gateway --record` (whose first frame is its address
//! claim at its time zero) replays with the live run's exact times.
//! Pure: frames and their log times in, a [`Report`] out.

use super::ReplayError;
use crate::daemon::config::{DaemonConfig, GatewayConfig};
use crate::daemon::gateway::core::GatewayCore;
use crate::daemon::gateway::settings::{CoreSettings, Drops};
use crate::daemon::side::{Outbox, Side};
use dogsync_can::codec::{Codec, MsgId, SigRef};
use dogsync_can::frame::Frame;
use dogsync_can::wire::Wire;
use dogsync_physics::params::Pneumatics;
use dogsync_sync::observer::PressureObserver;
use dogsync_sync::{Controller, SyncOutputs};
use serde::Serialize;
use std::time::Duration;

/// Cycle period for logs without recorded commands.
pub const CYCLE: Duration = Duration::from_millis(10);

/// Contract signals resolved once.
#[derive(Debug, Clone, Copy)]
struct Sigs {
    sensors: MsgId,
    status: MsgId,
    tc1: MsgId,
    cmd: MsgId,
    duty: SigRef,
    enable: SigRef,
    mode: SigRef,
    sphase: SigRef,
    sstat: MsgId,
    est: SigRef,
}

impl Sigs {
    fn new(c: &Codec) -> Result<Sigs, ReplayError> {
        let s = |m: &str, n: &str| {
            c.signal_ref(m, n).map_err(|source| ReplayError::DbcLacks {
                name: format!("{m}.{n}"),
                source,
            })
        };
        let m = |n: &str| {
            c.message_id(n).map_err(|source| ReplayError::DbcLacks {
                name: n.to_string(),
                source,
            })
        };
        Ok(Sigs {
            sensors: m("GBX_SENSORS")?,
            status: m("GBX_STATUS")?,
            tc1: m("TC1")?,
            cmd: m("GW_CSB_CMD")?,
            duty: s("GW_CSB_CMD", "CsbSolenoidDuty")?,
            enable: s("GW_CSB_CMD", "DogEnable")?,
            mode: s("GW_CSB_CMD", "SyncMode")?,
            sphase: s("GW_CSB_CMD", "SyncPhase")?,
            sstat: m("GW_SYNC_STATUS")?,
            est: s("GW_SYNC_STATUS", "EstChamberPressure")?,
        })
    }
}

/// One cycle's command as on the wire (GW_CSB_CMD raw values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Command {
    /// Duty in 0.4 % steps (0 … 250).
    pub duty_raw: u8,
    /// Dog enable (0 or 1).
    pub dog_enable: u8,
    /// Synchronization mode (SyncMode: 0 none, 1 not moving, 2 moving).
    pub sync_mode: u8,
    /// Synchronizer phase (SyncPhase).
    pub sync_phase: u8,
}

impl Command {
    /// The safe command: exhaust, dog enable off.
    pub const SAFE: Command = Command {
        duty_raw: 0,
        dog_enable: 0,
        sync_mode: 0,
        sync_phase: 0,
    };
    /// Duty in percent.
    pub fn duty_pct(&self) -> f64 {
        self.duty_raw as f64 * 0.4
    }
}

/// Seconds from `t0` to `t` as the gateway's clock: exact microseconds, then f64.
pub(crate) fn log_seconds(t: Duration, t0: Duration) -> f64 {
    t.saturating_sub(t0).as_micros() as f64 * 1e-6
}

/// Time of `t` after `t0` on the log's clock: whole microseconds, as a candump log stamps it
/// (zero before `t0`).
pub fn log_time(t: Duration, t0: Duration) -> Duration {
    Duration::from_micros(t.saturating_sub(t0).as_micros() as u64)
}

/// The first cycle where recorded and recomputed differ.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Divergence {
    /// Seconds after the log's first frame.
    pub t: f64,
    /// The signal, as `Message.Signal`.
    pub signal: String,
    /// Its recorded value.
    pub recorded: f64,
    /// Its recomputed value.
    pub recomputed: f64,
}

/// Pressure comparison (kPa).
#[derive(Debug, Clone, Default, Serialize)]
pub struct PressureCmp {
    /// Samples compared.
    pub samples: u64,
    /// Root mean square of the difference (kPa).
    pub rms_kpa: f64,
    /// Largest absolute difference (kPa).
    pub max_abs_kpa: f64,
}

/// Counts of cycles where each recorded decision equals the recomputed one.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Agreement {
    /// Cycles compared.
    pub compared: u64,
    /// Cycles with equal duty.
    pub duty: u64,
    /// Cycles with equal dog enable.
    pub dog_enable: u64,
    /// Cycles with equal sync mode.
    pub sync_mode: u64,
    /// Cycles with equal sync phase.
    pub sync_phase: u64,
    /// All four equal.
    pub all: u64,
}

/// The offline report (`--json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    /// Frames read from the log.
    pub frames: u64,
    /// Gateway cycles recomputed.
    pub cycles: u64,
    /// "GW_CSB_CMD" (recorded command instants) or "log clock" (every 10 ms).
    pub cycle_source: String,
    /// Time from the log's first to its last frame (s).
    pub log_span_s: f64,
    /// TC1 frames in the log.
    pub tc1_frames: u64,
    /// Input frames dropped by the gateway core (wrong length, bad checksum, repeated counter,
    /// wrong bus, n/a or implausible speeds, invalid status, foreign command, refused TC1).
    pub dropped_inputs: u64,
    /// The core's drops by reason (its TX side included).
    pub gateway_drops: Drops,
    /// Cycles in the safe state (stale, implausible or no inputs).
    pub safe_cycles: u64,
    /// How often the recorded decisions equal the recomputed ones.
    pub decisions: Agreement,
    /// Recomputed p̂ (the synchronizer's observer, driven by the recomputed duty) vs the chamber
    /// pressure sensor, where fitted (null: no sensor).
    pub estimate_vs_sensor: Option<PressureCmp>,
    /// The pressure observer alone driven by the recorded duty vs the sensor: the observer's own
    /// error on this recording, whatever the synchronizer decides.
    pub observer_on_recorded_duty_vs_sensor: Option<PressureCmp>,
    /// Recorded GW_SYNC_STATUS EstChamberPressure vs the sensor, where fitted.
    pub recorded_estimate_vs_sensor: Option<PressureCmp>,
    /// Recorded vs recomputed EstChamberPressure.
    pub estimate_recorded_vs_recomputed: Option<PressureCmp>,
    /// The first cycle where any signal differs (None: recorded and recomputed agree).
    pub first_divergence: Option<Divergence>,
    /// Per-signal: first divergence of each signal.
    pub divergences: Vec<Divergence>,
    /// The recomputed commands' load phases: [first, last] command time (s after the log's first
    /// frame) of each run of commands with CsbSolenoidDuty > 0.
    pub load_spans: Vec<[f64; 2]>,
    /// The same for DogEnable = 1.
    pub enable_spans: Vec<[f64; 2]>,
}

#[derive(Default)]
struct Acc {
    n: u64,
    sq: f64,
    max: f64,
}
impl Acc {
    fn add(&mut self, d_kpa: f64) {
        self.n += 1;
        self.sq += d_kpa * d_kpa;
        self.max = self.max.max(d_kpa.abs());
    }
    fn get(&self) -> Option<PressureCmp> {
        (self.n > 0).then(|| PressureCmp {
            samples: self.n,
            rms_kpa: (self.sq / self.n as f64).sqrt(),
            max_abs_kpa: self.max,
        })
    }
}

/// Runs the comparison over a stream of (log time, frame).
pub struct Offline<'a> {
    codec: &'a mut Codec,
    core: GatewayCore,
    out: Outbox,
    sigs: Sigs,
    gw_sa: u8,
    gearbox_iface: Option<String>,
    vehicle_iface: Option<String>,
    started: bool,
    t0: Option<Duration>,
    t_last: Duration,
    /// The last cycle's time on the log clock.
    last_cycle: Option<Duration>,
    saw_cmd: bool,
    /// Recomputed outputs of the last cycle (for GW_SYNC_STATUS that follows its command).
    last_out: Option<SyncOutputs>,
    tc1_frames: u64,
    r: Report,
    est_sensor: Acc,
    rec_sensor: Acc,
    est_rec: Acc,
    obs: PressureObserver,
    obs_u: f64,
    /// When the stand-alone observer last integrated.
    obs_t: Option<Duration>,
    obs_acc: Acc,
    /// Open load / enable spans (start, last) of the recomputed commands.
    load_open: Option<[f64; 2]>,
    enable_open: Option<[f64; 2]>,
}

/// Extend or close a span of commands where `on`.
fn span(open: &mut Option<[f64; 2]>, done: &mut Vec<[f64; 2]>, t: f64, on: bool) {
    match (open.as_mut(), on) {
        (Some(s), true) => s[1] = t,
        (None, true) => *open = Some([t, t]),
        (Some(_), false) => done.extend(open.take()),
        (None, false) => {}
    }
}

/// The J1939 source address of an extended frame.
fn source_address(f: &Frame) -> Option<u8> {
    f.is_extended()
        .then(|| dogsync_can::j1939::Id::from_raw(f.id()).sa())
}

impl<'a> Offline<'a> {
    /// `codec` decodes the recorded commands; the gateway core gets a copy of it (so its DBC files
    /// and pins) with the settings of the repository's `config/gateway.toml`.
    /// `pn`: pneumatics of the stand-alone observer driven by the recorded duty.
    pub fn new(
        codec: &'a mut Codec,
        ctl: Box<dyn Controller>,
        pn: &Pneumatics,
    ) -> Result<Self, ReplayError> {
        Self::with_config(codec, ctl, pn, &GatewayConfig::reference())
    }

    /// As [`Offline::new`] with the gateway settings (timing, plausibility, J1939) of `cfg`.
    pub(crate) fn with_config(
        codec: &'a mut Codec,
        ctl: Box<dyn Controller>,
        pn: &Pneumatics,
        cfg: &GatewayConfig,
    ) -> Result<Self, ReplayError> {
        let sigs = Sigs::new(codec)?;
        let wire = Wire::new(codec.clone()).map_err(ReplayError::GatewayWire)?;
        let s = CoreSettings::from_config(cfg);
        let gw_sa = s.address;
        let core =
            GatewayCore::new(s, wire, ctl).map_err(|e| ReplayError::GatewayCore(Box::new(e)))?;
        Ok(Offline {
            codec,
            core,
            out: Outbox::with_capacity(16),
            sigs,
            gw_sa,
            gearbox_iface: None,
            vehicle_iface: None,
            started: false,
            t0: None,
            t_last: Duration::ZERO,
            last_cycle: None,
            saw_cmd: false,
            last_out: None,
            tc1_frames: 0,
            r: Report::default(),
            est_sensor: Acc::default(),
            rec_sensor: Acc::default(),
            est_rec: Acc::default(),
            obs: PressureObserver::new(pn),
            obs_u: 0.0,
            obs_t: None,
            obs_acc: Acc::default(),
            load_open: None,
            enable_open: None,
        })
    }

    fn diverge(&mut self, t: f64, signal: &str, recorded: f64, recomputed: f64) {
        if !self.r.divergences.iter().any(|d| d.signal == signal) {
            let d = Divergence {
                t,
                signal: signal.into(),
                recorded,
                recomputed,
            };
            if self.r.first_divergence.is_none() {
                self.r.first_divergence = Some(d.clone());
            }
            self.r.divergences.push(d);
        }
    }

    /// The chamber pressure sensor (Pa) of the core's fresh, valid inputs at `now`.
    fn sensor_pa(&self, now: Duration) -> Option<f64> {
        self.core
            .fresh_sensors(now)
            .and_then(|s| s.chamber_kpa)
            .map(|kpa| kpa * 1e3)
    }

    /// One cycle of the core at `now`; its GW_CSB_CMD as on the wire.
    fn cycle(&mut self, now: Duration) -> Command {
        self.out.clear();
        self.core.cycle(now, &mut self.out);
        let out = *self.core.last_outputs();
        self.r.cycles += 1;
        if self.core.safe_reason().is_some() {
            self.r.safe_cycles += 1;
        }
        if let Some(p) = self.sensor_pa(now) {
            self.est_sensor.add((out.p_est_pa - p) * 1e-3);
        }
        self.last_cycle = Some(log_time(now, Duration::ZERO));
        self.last_out = Some(out);
        let s = self.sigs;
        let mut cmd = Command::SAFE;
        for (side, f) in &self.out {
            if *side != Side::Gearbox {
                continue;
            }
            if let Ok(d) = self.codec.decode(f) {
                if d.id == s.cmd {
                    let v = |r: SigRef| d.raw(r.sig as usize).unwrap_or(0) as u8;
                    cmd = Command {
                        duty_raw: v(s.duty),
                        dog_enable: v(s.enable),
                        sync_mode: v(s.mode),
                        sync_phase: v(s.sphase),
                    };
                }
            }
        }
        self.out.clear();
        cmd
    }

    /// Take one recorded frame (records in log order; untimed records are refused by the caller).
    pub fn feed(&mut self, t: Duration, frame: &Frame) {
        self.feed_on(t, None, frame)
    }

    /// Take one recorded frame with its interface (used to tell the gateway's forwarded TC1 copy
    /// from the console's original, and the gearbox bus from the vehicle bus).
    pub fn feed_on(&mut self, t: Duration, iface: Option<&str>, frame: &Frame) {
        self.r.frames += 1;
        let t0 = *self.t0.get_or_insert(t);
        self.t_last = self.t_last.max(t);
        let now = t.saturating_sub(t0);
        let now_s = log_seconds(t, t0);
        if !self.started {
            self.started = true;
            self.out.clear();
            self.core.start(now, &mut self.out);
            self.out.clear();
        }
        let s = self.sigs;
        let id = self.codec.lookup(frame.id(), frame.is_extended());
        if id == Some(s.cmd) && source_address(frame) != Some(self.gw_sa) {
            // another node's GW_CSB_CMD: an input of the core (a foreign sender), not a cycle
            self.out.clear();
            self.core.on_frame(now, Side::Gearbox, frame, &mut self.out);
            self.out.clear();
            return;
        }
        if id == Some(s.cmd) {
            self.saw_cmd = true;
            // The live loop checks for stale inputs before every cycle and at the stale deadline
            // between cycles; a safe frame from that check is this record, not a cycle.
            self.out.clear();
            if self.core.check_stale(now, &mut self.out) {
                self.out.clear();
                self.compare_cmd(now, now_s, &Command::SAFE, frame);
                return;
            }
            let cmd = self.cycle(now);
            self.compare_cmd(now, now_s, &cmd, frame);
            return;
        }
        if id == Some(s.sstat) {
            self.compare_status(now, now_s, frame);
            return;
        }
        let j = dogsync_can::j1939::Id::from_raw(frame.id());
        let own = frame.is_extended() && j.sa() == self.gw_sa;
        let is_gbx = id == Some(s.sensors) || id == Some(s.status);
        if is_gbx && self.gearbox_iface.is_none() {
            self.gearbox_iface = iface.map(str::to_string);
        }
        if id == Some(s.tc1) {
            if self.vehicle_iface.is_none() {
                self.vehicle_iface = iface.map(str::to_string);
            }
            if iface.is_some() && iface != self.vehicle_iface.as_deref() {
                return; // the gateway's forwarded copy
            }
            self.tc1_frames += 1;
        } else if own {
            return; // ETC1, ETC2, address claim sent by the gateway
        }
        if !self.saw_cmd {
            // No recorded commands (yet): cycle on the log clock.
            let now_us = log_time(t, t0);
            while self.last_cycle.is_none_or(|c| now_us >= c + CYCLE) {
                let at = self.last_cycle.map_or(now, |c| c + CYCLE);
                self.cycle(at);
            }
        }
        let side = match (iface, &self.gearbox_iface) {
            (Some(i), Some(g)) if i == g => Side::Gearbox,
            (Some(_), Some(_)) => Side::Vehicle,
            _ if is_gbx => Side::Gearbox,
            _ => Side::Vehicle,
        };
        self.out.clear();
        self.core.on_frame(now, side, frame, &mut self.out);
        self.out.clear();
    }

    fn compare_cmd(&mut self, now: Duration, now_s: f64, cmd: &Command, frame: &Frame) {
        let s = self.sigs;
        let Ok(d) = self.codec.decode(frame) else {
            return;
        };
        let v = |r: SigRef| d.raw(r.sig as usize).unwrap_or(u64::MAX);
        let rec = Command {
            duty_raw: v(s.duty) as u8,
            dog_enable: v(s.enable) as u8,
            sync_mode: v(s.mode) as u8,
            sync_phase: v(s.sphase) as u8,
        };
        let cmd = *cmd;
        span(
            &mut self.load_open,
            &mut self.r.load_spans,
            now_s,
            cmd.duty_raw > 0,
        );
        span(
            &mut self.enable_open,
            &mut self.r.enable_spans,
            now_s,
            cmd.dog_enable == 1,
        );
        // Stand-alone observer: integrate the duty in force since the last command, compare,
        // then apply this command's duty.
        if let Some(tp) = self.obs_t {
            let dt_s = now_s - log_seconds(tp, Duration::ZERO);
            self.obs.step(dt_s.clamp(0.0, 0.1), self.obs_u);
            if let Some(p) = self.sensor_pa(now) {
                self.obs_acc.add((self.obs.p_hat_pa() - p) * 1e-3);
            }
        }
        self.obs_t = Some(now);
        self.obs_u = rec.duty_raw as f64 * 0.004;
        let a = &mut self.r.decisions;
        a.compared += 1;
        a.duty += u64::from(rec.duty_raw == cmd.duty_raw);
        a.dog_enable += u64::from(rec.dog_enable == cmd.dog_enable);
        a.sync_mode += u64::from(rec.sync_mode == cmd.sync_mode);
        a.sync_phase += u64::from(rec.sync_phase == cmd.sync_phase);
        a.all += u64::from(rec == cmd);
        if rec.duty_raw != cmd.duty_raw {
            self.diverge(
                now_s,
                "GW_CSB_CMD.CsbSolenoidDuty",
                rec.duty_pct(),
                cmd.duty_pct(),
            );
        }
        for (name, x, y) in [
            ("GW_CSB_CMD.DogEnable", rec.dog_enable, cmd.dog_enable),
            ("GW_CSB_CMD.SyncMode", rec.sync_mode, cmd.sync_mode),
            ("GW_CSB_CMD.SyncPhase", rec.sync_phase, cmd.sync_phase),
        ] {
            if x != y {
                self.diverge(now_s, name, x as f64, y as f64);
            }
        }
    }

    fn compare_status(&mut self, now: Duration, now_s: f64, frame: &Frame) {
        let s = self.sigs;
        let Ok(d) = self.codec.decode(frame) else {
            return;
        };
        let Some(rec_kpa) = d.value(s.est.sig as usize) else {
            return;
        };
        if let Some(p) = self.sensor_pa(now) {
            self.rec_sensor.add(rec_kpa - p * 1e-3);
        }
        if let Some(o) = self.last_out {
            let mine = o.p_est_pa * 1e-3;
            self.est_rec.add(rec_kpa - mine);
            // Beyond one quantization step (0.05 kPa) is a divergence.
            if (rec_kpa - mine).abs() > 0.05 {
                self.diverge(now_s, "GW_SYNC_STATUS.EstChamberPressure", rec_kpa, mine);
            }
        }
    }

    /// The report of everything fed so far.
    pub fn finish(mut self) -> Report {
        self.r.load_spans.extend(self.load_open.take());
        self.r.enable_spans.extend(self.enable_open.take());
        self.r.cycle_source = if self.saw_cmd {
            "GW_CSB_CMD".into()
        } else {
            "log clock".into()
        };
        self.r.log_span_s = log_seconds(self.t_last, self.t0.unwrap_or(self.t_last));
        self.r.tc1_frames = self.tc1_frames;
        let d = self.core.counters().drops;
        self.r.dropped_inputs = d.rx_not_data
            + d.rx_wrong_length
            + d.rx_bad_checksum
            + d.rx_repeated_counter
            + d.rx_wrong_bus
            + d.rx_speed_not_available
            + d.rx_speed_too_high
            + d.rx_speed_step
            + d.tc1_foreign_source
            + d.tc1_wrong_destination
            + d.tc1_rate_limited
            + d.rx_status_invalid
            + d.rx_foreign_command;
        self.r.gateway_drops = d;
        self.r.estimate_vs_sensor = self.est_sensor.get();
        self.r.recorded_estimate_vs_sensor = self.rec_sensor.get();
        self.r.observer_on_recorded_duty_vs_sensor = self.obs_acc.get();
        self.r.estimate_recorded_vs_recomputed = self.est_rec.get();
        self.r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_can::codec::{CodecError, GEARBOX_DBC, VEHICLE_DBC};

    fn without(mut filter: impl FnMut(&str) -> bool) -> Codec {
        let gearbox: String = GEARBOX_DBC
            .lines()
            .filter(|l| !filter(l))
            .map(|l| format!("{l}\n"))
            .collect();
        Codec::from_strs(&[("vehicle.dbc", VEHICLE_DBC), ("gearbox.dbc", &gearbox)]).unwrap()
    }

    #[test]
    fn a_dbc_without_a_contract_signal_is_named_with_the_codec_error() {
        let c = without(|l| l.contains("SG_ DogEnable"));
        let e = Sigs::new(&c).unwrap_err();
        assert_eq!(e.to_string(), "the DBC lacks GW_CSB_CMD.DogEnable");
        let codec = std::error::Error::source(&e)
            .and_then(|s| s.downcast_ref::<CodecError>())
            .expect("the codec error is the source");
        assert!(
            matches!(codec, CodecError::UnknownSignal { message, signal } if message == "GW_CSB_CMD" && signal == "DogEnable"),
            "{codec:?}"
        );
        assert_eq!(
            dogsync_base::error::Chain(&e).to_string(),
            "the DBC lacks GW_CSB_CMD.DogEnable: message GW_CSB_CMD has no signal named DogEnable"
        );
        assert!(e.causes_on_its_line());
    }

    #[test]
    fn a_dbc_without_a_contract_message_is_named_with_the_codec_error() {
        // drop GW_SYNC_STATUS: its BO_ line, its signals and every attribute or comment naming it
        let mut in_msg = false;
        let c = without(|l| {
            if l.starts_with("BO_ ") {
                in_msg = l.contains("GW_SYNC_STATUS");
            } else if !l.starts_with(" SG_") {
                in_msg = false;
            }
            in_msg || l.contains("2566856963")
        });
        let e = Sigs::new(&c).unwrap_err();
        assert_eq!(e.to_string(), "the DBC lacks GW_SYNC_STATUS");
        let codec = std::error::Error::source(&e)
            .and_then(|s| s.downcast_ref::<CodecError>())
            .expect("the codec error is the source");
        assert!(
            matches!(codec, CodecError::UnknownMessage(m) if m == "GW_SYNC_STATUS"),
            "{codec:?}"
        );
    }
}
