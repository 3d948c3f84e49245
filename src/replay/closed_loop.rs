//! An in-process closed loop over the CAN contract, recorded as a candump log: the gearbox plant
//! (I/O unit side) sends GBX_SENSORS / GBX_STATUS every 10 ms, the console TC1 every 50 ms, the
//! gateway (the same [`gateway_step`] and [`InputState`] mapping as the offline replay) answers with
//! GW_CSB_CMD / GW_SYNC_STATUS, and the plant acts on the decoded command. Frames are encoded and
//! decoded through the codec (counters, checksums, quantization), so the log is what a recorder
//! on the bus would see. Pure: simulated time. Used to make golden fixtures and for the
//! live == replay determinism test.

use super::offline::{gateway_step, log_seconds, InputState};
use super::ReplayError;
use crate::can::codec::Codec;
use crate::can::frame::Frame;
use crate::params::{rad_s_to_rpm, Params, Rig};
use crate::plant::{Initial, Plant, PlantConfig, PlantInputs};
use crate::sync::Controller;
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

/// A recorded frame: (absolute time, interface, frame).
pub type Logged = (Duration, &'static str, Frame);

fn enc(c: &mut Codec, m: &str, v: &[(&str, f64)]) -> Result<Frame, ReplayError> {
    c.encode(m, v)
        .map_err(|e| ReplayError::Invalid(format!("encoding {m}: {e}")))
}

/// Run the episodes back to back (the controller's clock keeps running) from absolute time `t0`.
/// Gearbox frames are on `vcan1`, TC1 on `vcan0`. `pressure_sensor`: fit the bench sensor.
pub fn run(
    p: &Params,
    ctl: &mut dyn Controller,
    rig: Rig,
    pressure_sensor: bool,
    episodes: &[Episode],
    t0: Duration,
) -> Result<Vec<Logged>, ReplayError> {
    let mut io = Codec::contract();
    let mut console = Codec::contract();
    let mut gw = Codec::contract();
    let mut st = InputState::new(&gw)?;
    let mut out: Vec<Logged> = Vec::new();
    let mut k: u64 = 0;
    let (mut duty, mut enable) = (0.0, false);
    for ep in episodes {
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
            let mut rx = |out: &mut Vec<Logged>, st: &mut InputState, dt_us, iface, f: Frame| {
                let t = base + Duration::from_micros(dt_us);
                st.receive(&mut gw, log_seconds(t, t0), &f);
                out.push((t, iface, f));
            };
            if k.is_multiple_of(5) {
                let f = enc(&mut console, "TC1", &[("TransRqedGear", req as f64)])?;
                rx(&mut out, &mut st, 200, "vcan0", f);
            }
            let mut sv = vec![
                (
                    "InputShaftSpeed",
                    rad_s_to_rpm(po.w_is_rad_s).clamp(0.0, 8000.0),
                ),
                (
                    "OutputShaftSpeed",
                    rad_s_to_rpm(po.w_os_rad_s).clamp(0.0, 8000.0),
                ),
                ("ClutchPosition", po.clutch_pos_pct.clamp(0.0, 100.0)),
            ];
            if let Some(pa) = po.p_sensor_pa {
                sv.push(("CsbChamberPressure", (pa * 1e-3).clamp(0.0, 3000.0)));
            }
            let f = enc(&mut io, "GBX_SENSORS", &sv)?;
            rx(&mut out, &mut st, 1000, "vcan1", f);
            let b = |x: bool| if x { 1.0 } else { 0.0 };
            let f = enc(
                &mut io,
                "GBX_STATUS",
                &[
                    ("RequestedGear", po.requested_gear as f64),
                    ("CurrentGear", po.current_gear as f64),
                    ("ShiftPhase", po.phase.code() as f64),
                    ("SplitShifting", b(po.split_shifting)),
                    ("RangeShifting", b(po.range_shifting)),
                    ("MainShiftPosition", po.main_pos.clamp(-1.0, 1.0)),
                    ("SplitPosition", po.split_pos.clamp(-1.0, 1.0)),
                    ("RangePosition", po.range_pos.clamp(-1.0, 1.0)),
                ],
            )?;
            rx(&mut out, &mut st, 1500, "vcan1", f);
            // The gateway's cycle.
            let t_cmd = base + Duration::from_micros(3000);
            let (o, cmd) = gateway_step(ctl, &st, log_seconds(t_cmd, t0));
            let f = enc(
                &mut gw,
                "GW_CSB_CMD",
                &[
                    ("CsbSolenoidDuty", cmd.duty_pct()),
                    ("DogEnable", cmd.dog_enable as f64),
                    ("SyncMode", cmd.sync_mode as f64),
                    ("SyncPhase", cmd.sync_phase as f64),
                ],
            )?;
            out.push((t_cmd, "vcan1", f));
            // The I/O unit acts on the command as decoded from the wire.
            let d = io
                .decode(&f)
                .map_err(|e| ReplayError::Invalid(format!("decoding GW_CSB_CMD: {e}")))?;
            duty = d.get("CsbSolenoidDuty").flatten().unwrap_or(0.0) / 100.0;
            enable = d.get("DogEnable").flatten() == Some(1.0);
            let mut ss = vec![
                ("EstChamberPressure", (o.p_est_pa * 1e-3).clamp(0.0, 3000.0)),
                ("MismatchSpeed", o.dw_rad_s.clamp(-255.0, 255.0)),
            ];
            if let Some(ts) = o.t_sync_s {
                ss.push(("SyncTimeCurve", (ts * 1e3).clamp(0.0, 65000.0)));
            }
            let f = enc(&mut gw, "GW_SYNC_STATUS", &ss)?;
            out.push((t_cmd + Duration::from_micros(200), "vcan1", f));
            k += 1;
        }
    }
    Ok(out)
}

/// The log in `candump -l` form.
pub fn to_candump(frames: &[Logged]) -> Vec<u8> {
    let mut v = Vec::with_capacity(frames.len() * 50);
    for (t, iface, f) in frames {
        crate::can::candump::format_line(*t, iface, f, &mut v);
    }
    v
}
