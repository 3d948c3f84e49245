//! An in-process closed loop over the CAN contract, recorded as a candump log: the gearbox plant
//! (I/O unit side) sends GBX_SENSORS / GBX_STATUS every 10 ms, the console TC1 every 50 ms, the
//! gateway (the daemon's own [`GatewayCore`], as the offline replay) claims its address, forwards
//! TC1, answers with GW_CSB_CMD / GW_SYNC_STATUS / ETC1 (ETC2) 3 ms after the plant's frames, and the
//! plant acts on the decoded command. Frames are encoded and
//! decoded through the codec (counters, checksums, quantization), so the log is what a recorder
//! on the bus would see. Pure: simulated time. Used to make golden fixtures and for the
//! live == replay determinism test.

use super::offline::log_seconds;
use super::ReplayError;
use crate::daemon::config::{DaemonConfig, GatewayConfig};
use crate::daemon::gateway::core::GatewayCore;
use crate::daemon::gateway::settings::CoreSettings;
use crate::daemon::plant::io_unit::{io_unit_sensors, io_unit_status, IoUnit};
use crate::daemon::side::{Outbox, Side};
use dogsync_base::rng::Rng;
use dogsync_can::codec::Codec;
use dogsync_can::frame::Frame;
use dogsync_can::wire::{Msg, Wire, IO_UNIT_SA};
use dogsync_physics::params::{Params, Rig};
use dogsync_plant::{Initial, Plant, PlantConfig, PlantInputs};
use dogsync_sync::Controller;
use std::time::Duration;

/// One episode of the loop: an initial state and a gear request from `t_request_s` on.
#[derive(Debug, Clone, Copy)]
pub struct Episode {
    /// The plant's state at the episode's start.
    pub init: Initial,
    /// Gear requested from `t_request_s` on.
    pub request: u8,
    /// Episode time of the gear request (s).
    pub t_request_s: f64,
    /// Length of the episode (s).
    pub duration_s: f64,
    /// Seed of the plant's random draws in this episode.
    pub seed: u64,
}

impl Episode {
    /// A launch: in neutral at standstill with split and range already in `gear`'s positions,
    /// `gear` requested from `t_request_s` on.
    pub fn launch(gear: u8, t_request_s: f64, duration_s: f64, seed: u64) -> Self {
        Episode {
            init: Initial::Neutral {
                gear_positions: gear,
                w_os_rad_s: 0.0,
            },
            request: gear,
            t_request_s,
            duration_s,
            seed,
        }
    }

    /// An upshift: in gear `from` with the output shaft at `w_os_rad_s`, `to` requested from
    /// `t_request_s` on.
    pub fn upshift(
        from: u8,
        to: u8,
        w_os_rad_s: f64,
        t_request_s: f64,
        duration_s: f64,
        seed: u64,
    ) -> Self {
        Episode {
            init: Initial::InGear {
                gear: from,
                w_os_rad_s,
            },
            request: to,
            t_request_s,
            duration_s,
            seed,
        }
    }
}

/// Cycles (10 ms each) between two episodes in which the I/O unit sends nothing.
pub(crate) const EPISODE_GAP_CYCLES: u64 = 10;

/// A recorded frame: (absolute time, interface, frame).
pub(crate) type Logged = (Duration, &'static str, Frame);

fn enc(c: &mut Codec, message: &'static str, v: &[(&str, f64)]) -> Result<Frame, ReplayError> {
    c.encode(message, v).map_err(|e| enc_err(message, e))
}

fn enc_err(message: &'static str, source: dogsync_can::codec::CodecError) -> ReplayError {
    ReplayError::Encode { message, source }
}

/// When the frames of one 10 ms cycle are on the bus (base = t0 + 10 ms·k) and when the plant is
/// sampled. TC1 is at +0.2 ms and the gateway decides at +3 ms in both.
pub(crate) enum CycleTiming<'a> {
    /// Fixed instants: the plant sampled at the cycle's start, GBX_SENSORS at +1 ms, GBX_STATUS at
    /// +1.5 ms, the gateway's frames at +3 ms; the plant runs on the new command from the next
    /// sample on (golden fixtures, the live == replay determinism test).
    Exact,
    /// A recorder on a real bus: the I/O unit samples at +1 ms ± `sample_s` and stamps GBX_SENSORS /
    /// GBX_STATUS at +1 ms / +1.5 ms ± `stamp_s`, GW_CSB_CMD is stamped +3 ms ± `stamp_s` and
    /// GW_SYNC_STATUS 0.2 ms after the decision; the plant is advanced to +3 ms with the old command
    /// before the new one applies. The draws come from `rng` in that order, every cycle.
    Jittered {
        rng: &'a mut Rng,
        sample_s: f64,
        stamp_s: f64,
    },
}

/// A duration of `x` seconds, rounded to the nanosecond (negative: zero).
fn secs(x: f64) -> Duration {
    Duration::from_nanos((x * 1e9).round().max(0.0) as u64)
}

impl CycleTiming<'_> {
    fn jitter(&mut self, pick: fn(f64, f64) -> f64) -> f64 {
        match self {
            CycleTiming::Exact => 0.0,
            CycleTiming::Jittered {
                rng,
                sample_s,
                stamp_s,
            } => rng.range(-1.0, 1.0) * pick(*sample_s, *stamp_s),
        }
    }
    fn sample(&mut self, base: Duration) -> Duration {
        match self {
            CycleTiming::Exact => base,
            _ => base + secs(0.001 + self.jitter(|sample, _| sample)),
        }
    }
    fn sensors_stamp(&mut self, base: Duration) -> Duration {
        match self {
            CycleTiming::Exact => base + Duration::from_micros(1000),
            _ => base + secs(0.001 + self.jitter(|_, stamp| stamp)),
        }
    }
    fn status_stamp(&mut self, base: Duration) -> Duration {
        match self {
            CycleTiming::Exact => base + Duration::from_micros(1500),
            _ => base + secs(0.0015 + self.jitter(|_, stamp| stamp)),
        }
    }
    fn command_stamp(&mut self, t_cmd: Duration) -> Duration {
        match self {
            CycleTiming::Exact => t_cmd,
            _ => t_cmd + secs(self.jitter(|_, stamp| stamp)),
        }
    }
    fn sync_status_stamp(&self, t_cmd: Duration) -> Duration {
        match self {
            CycleTiming::Exact => t_cmd,
            CycleTiming::Jittered { .. } => t_cmd + Duration::from_micros(200),
        }
    }
    /// Whether the plant is advanced to the decision instant on the old command.
    fn plant_to_decision(&self) -> bool {
        matches!(self, CycleTiming::Jittered { .. })
    }
}

/// Run the episodes one after the other, `EPISODE_GAP_CYCLES` of I/O-unit silence between them
/// (the controller's clock keeps running), from absolute time `t0`.
/// Gearbox frames are on `vcan1`, TC1 / ETC on `vcan0`. `pressure_sensor`: fit the bench sensor.
/// The gateway core runs with the settings of the repository's `config/gateway.toml`.
pub fn run(
    p: &Params,
    ctl: Box<dyn Controller>,
    rig: Rig,
    pressure_sensor: bool,
    episodes: &[Episode],
    t0: Duration,
) -> Result<Vec<Logged>, ReplayError> {
    let plant_config = |ep: &Episode| PlantConfig {
        rig,
        seed: ep.seed,
        pressure_sensor,
        ..PlantConfig::default()
    };
    run_episodes(p, ctl, episodes, t0, plant_config, CycleTiming::Exact)
}

/// The one closed loop of plant, I/O unit, shift console and gateway over the CAN contract: the
/// episodes one after the other from absolute time `t0`, [`EPISODE_GAP_CYCLES`] of I/O-unit silence
/// between them (the gateway keeps cycling: safe, stale inputs), each episode's plant configured by
/// `plant_config`, the frames stamped by `timing`. The gateway is the daemon's own [`GatewayCore`]
/// (settings of the repository's `config/gateway.toml`) driving `ctl`; the I/O unit acts on
/// GW_CSB_CMD as decoded from the wire. The log is in time order (frames of the same instant in the
/// order they were sent).
pub(crate) fn run_episodes(
    p: &Params,
    ctl: Box<dyn Controller>,
    episodes: &[Episode],
    t0: Duration,
    plant_config: impl Fn(&Episode) -> PlantConfig,
    mut timing: CycleTiming<'_>,
) -> Result<Vec<Logged>, ReplayError> {
    let mut io = Wire::contract();
    let mut console = Codec::contract();
    let settings = CoreSettings::from_config(&GatewayConfig::reference());
    let mut gw = GatewayCore::new(settings, Wire::contract(), ctl)
        .map_err(|e| ReplayError::GatewayCore(Box::new(e)))?;
    let mut ob = Outbox::with_capacity(16);
    let mut out: Vec<Logged> = Vec::new();
    let iface = |side: Side| match side {
        Side::Vehicle => "vcan0",
        Side::Gearbox => "vcan1",
    };
    gw.start(Duration::ZERO, &mut ob);
    for (side, f) in ob.drain(..) {
        out.push((t0, iface(side), f));
    }
    // A frame on the bus at `t`: logged, received by the gateway, its answers (the forwarded TC1)
    // logged at the same time.
    let rx = |out: &mut Vec<Logged>, gw: &mut GatewayCore, ob: &mut Outbox, t, side, f: Frame| {
        out.push((t, iface(side), f));
        gw.on_frame(t - t0, side, &f, ob);
        for (s, f) in ob.drain(..) {
            out.push((t, iface(s), f));
        }
    };
    let mut k: u64 = 0;
    for (n, ep) in episodes.iter().enumerate() {
        if n > 0 {
            // Between episodes the rig restarts: the I/O unit is silent for EPISODE_GAP_CYCLES
            // while the gateway keeps cycling (safe: stale inputs), so the next episode starts
            // afresh (a jump of the speeds from one episode's end to the next one's start is then
            // no implausible step).
            for _ in 0..EPISODE_GAP_CYCLES {
                let t_cmd = t0 + Duration::from_millis(10 * k) + Duration::from_micros(3000);
                gw.cycle(t_cmd - t0, &mut ob);
                for (side, f) in ob.drain(..) {
                    out.push((t_cmd, iface(side), f));
                }
                k += 1;
            }
        }
        // Every episode starts exhausted with the dog enable off.
        let plant = Plant::new(p, plant_config(ep), ep.init).map_err(ReplayError::Plant)?;
        let mut unit = IoUnit::new(plant, PlantInputs::default());
        let start_gear = match ep.init {
            Initial::InGear { gear, .. } => gear,
            Initial::Neutral { .. } => 0,
        };
        let k_ep = k;
        loop {
            let te = (k - k_ep) as f64 * 0.01;
            if te > ep.duration_s {
                break;
            }
            let base = t0 + Duration::from_millis(10 * k);
            let requested_gear = if te >= ep.t_request_s {
                ep.request
            } else {
                start_gear
            };
            unit.request_gear(requested_gear);
            if k.is_multiple_of(5) {
                let f = enc(
                    &mut console,
                    "TC1",
                    &[("TransRqedGear", requested_gear as f64)],
                )?;
                let t = base + Duration::from_micros(200);
                rx(&mut out, &mut gw, &mut ob, t, Side::Vehicle, f);
            }
            // the I/O unit samples its sensors; the plant runs on the log's clock in seconds
            // (`log_seconds`, the clock the recorded sessions were computed with)
            let t_sample = timing.sample(base);
            let po = unit
                .advance(log_seconds(t_sample, t0))
                .ok_or(ReplayError::SampleOrder { at: t_sample })?
                .clone();
            let f = io
                .encode_sensors(IO_UNIT_SA, &io_unit_sensors(&po))
                .map_err(|e| enc_err("GBX_SENSORS", e))?;
            let t = timing.sensors_stamp(base);
            rx(&mut out, &mut gw, &mut ob, t, Side::Gearbox, f);
            let f = io
                .encode_status(IO_UNIT_SA, &io_unit_status(&po))
                .map_err(|e| enc_err("GBX_STATUS", e))?;
            let t = timing.status_stamp(base);
            rx(&mut out, &mut gw, &mut ob, t, Side::Gearbox, f);
            // the gateway's cycle
            let t_cmd = base + Duration::from_micros(3000);
            let t_cmd_stamp = timing.command_stamp(t_cmd);
            gw.cycle(t_cmd - t0, &mut ob);
            if timing.plant_to_decision() {
                // the plant runs on the old command until the new one arrives
                unit.advance(log_seconds(t_cmd, t0));
            }
            for (side, f) in ob.drain(..) {
                let t = match (side, io.decode(&f)) {
                    (Side::Gearbox, Ok(Some(Msg::Cmd(c)))) => {
                        // the I/O unit acts on the command as decoded from the wire
                        unit.apply(unit.command_inputs(&c));
                        t_cmd_stamp
                    }
                    (Side::Gearbox, Ok(Some(Msg::SyncStatus(_)))) => {
                        timing.sync_status_stamp(t_cmd)
                    }
                    _ => t_cmd,
                };
                out.push((t, iface(side), f));
            }
            k += 1;
        }
    }
    out.sort_by_key(|x| x.0);
    Ok(out)
}

/// The log in `candump -l` form.
pub fn to_candump(frames: &[Logged]) -> Vec<u8> {
    let mut v = Vec::with_capacity(frames.len() * 50);
    for (t, iface, f) in frames {
        dogsync_can::candump::format_line(*t, iface, f, &mut v);
    }
    v
}
