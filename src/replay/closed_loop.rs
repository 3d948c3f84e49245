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
use crate::daemon::gateway::{CoreSettings, GatewayCore, Outbox, Side};
use crate::daemon::plant_core::{io_unit_sensors, io_unit_status};
use dogsync_can::codec::Codec;
use dogsync_can::frame::Frame;
use dogsync_can::wire::{Wire, IO_UNIT_SA};
use dogsync_physics::params::{Params, Rig};
use dogsync_plant::{Initial, Plant, PlantConfig, PlantInputs};
use dogsync_sync::Controller;
use std::time::Duration;

/// One episode of the loop: an initial state and a gear request from `t_request_s` on.
#[derive(Debug, Clone, Copy)]
pub struct Episode {
    pub init: Initial,
    pub request: u8,
    pub t_request_s: f64,
    pub duration_s: f64,
    pub seed: u64,
}

/// Cycles (10 ms each) between two episodes in which the I/O unit sends nothing.
pub const EPISODE_GAP_CYCLES: u64 = 10;

/// A recorded frame: (absolute time, interface, frame).
pub type Logged = (Duration, &'static str, Frame);

fn enc(c: &mut Codec, m: &str, v: &[(&str, f64)]) -> Result<Frame, ReplayError> {
    c.encode(m, v).map_err(|e| enc_err(m, e))
}

fn enc_err(m: &str, e: dogsync_can::codec::CodecError) -> ReplayError {
    ReplayError::Invalid(format!("encoding {m}: {e}"))
}

/// Run the episodes one after the other, [`EPISODE_GAP_CYCLES`] of I/O-unit silence between them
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
    let mut io = Wire::contract();
    let mut console = Codec::contract();
    let settings = CoreSettings::from_config(&GatewayConfig::reference());
    let mut gw = GatewayCore::new(settings, Wire::contract(), ctl)
        .map_err(|e| ReplayError::Invalid(format!("gateway core: {e}")))?;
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
    let mut k: u64 = 0;
    let (mut duty, mut enable) = (0.0, false);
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
            (duty, enable) = (0.0, false);
        }
        let cfg = PlantConfig {
            rig,
            seed: ep.seed,
            pressure_sensor,
            ..PlantConfig::default()
        };
        let mut plant =
            Plant::new(p, cfg, ep.init).map_err(|e| ReplayError::Invalid(format!("plant: {e}")))?;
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
            let req = if te >= ep.t_request_s {
                ep.request
            } else {
                start_gear
            };
            let po = plant.step(
                log_seconds(base, t0),
                &PlantInputs {
                    duty,
                    dog_enable: enable,
                    requested_gear: req,
                },
            );
            let mut rx =
                |out: &mut Vec<Logged>, gw: &mut GatewayCore, dt_us, side: Side, f: Frame| {
                    let t = base + Duration::from_micros(dt_us);
                    out.push((t, iface(side), f));
                    gw.on_frame(t - t0, side, &f, &mut ob);
                    for (s, f) in ob.drain(..) {
                        out.push((t, iface(s), f));
                    }
                };
            if k.is_multiple_of(5) {
                let f = enc(&mut console, "TC1", &[("TransRqedGear", req as f64)])?;
                rx(&mut out, &mut gw, 200, Side::Vehicle, f);
            }
            let f = io
                .encode_sensors(IO_UNIT_SA, &io_unit_sensors(&po))
                .map_err(|e| enc_err("GBX_SENSORS", e))?;
            rx(&mut out, &mut gw, 1000, Side::Gearbox, f);
            let f = io
                .encode_status(IO_UNIT_SA, &io_unit_status(&po))
                .map_err(|e| enc_err("GBX_STATUS", e))?;
            rx(&mut out, &mut gw, 1500, Side::Gearbox, f);
            // The gateway's cycle.
            let t_cmd = base + Duration::from_micros(3000);
            gw.cycle(t_cmd - t0, &mut ob);
            for (side, f) in ob.drain(..) {
                out.push((t_cmd, iface(side), f));
                // The I/O unit acts on the command as decoded from the wire.
                if side == Side::Gearbox {
                    if let Ok(d) = io.codec.decode(&f) {
                        if d.message.name == "GW_CSB_CMD" {
                            duty = d.get("CsbSolenoidDuty").flatten().unwrap_or(0.0) / 100.0;
                            enable = d.get("DogEnable").flatten() == Some(1.0);
                        }
                    }
                }
            }
            k += 1;
        }
    }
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
