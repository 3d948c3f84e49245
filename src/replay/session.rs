//! Closed-loop synchronization sessions recorded by dogsync itself: launches (not moving: the thesis
//! synchronizer's load/exhaust pulses with the output shaft at rest, the dog flying and contact) and
//! upshifts (moving), the plant with its hidden effects switched on in its config, the gateway's
//! controller deciding from what it decodes, everything through the contract codec, with sensor noise,
//! sampling and time-stamp jitter — as a candump log a recorder on the bus would write.
//!
//! Timing of one 10 ms cycle k (base = t0 + 10 ms·k): TC1 every 50 ms at +0.2 ms; the I/O unit samples
//! its sensors at +1 ms ± sample jitter and sends GBX_SENSORS / GBX_STATUS stamped +1 ms / +1.5 ms (±
//! stamp jitter); the gateway decides at +3 ms and the valve receives the new duty then (the plant is
//! advanced to +3 ms with the old one first). Pure: simulated time, nothing read from a clock.

use super::closed_loop::{Episode, Logged};
use super::offline::log_seconds;
use super::ReplayError;
use crate::daemon::config::{DaemonConfig, GatewayConfig};
use crate::daemon::gateway::{CoreSettings, GatewayCore, Outbox, Side};
use crate::daemon::plant_core::{io_unit_sensors, io_unit_status};
use dogsync_base::rng::Rng;
use dogsync_can::codec::Codec;
use dogsync_can::frame::Frame;
use dogsync_can::wire::{Wire, IO_UNIT_SA};
use dogsync_physics::params::{rpm_to_rad_s, Params, Rig};
use dogsync_plant::bench::{HiddenEffects, Sensors};
use dogsync_plant::{Initial, Plant, PlantConfig, PlantInputs, SensorNoise};
use dogsync_sync::Controller;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Duration;

/// A session file value out of its range (`key` is the dotted path, its unit the key's suffix).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SessionError {
    #[error("{key} = {value} must be in [{lo}, {hi}]")]
    OutOfRange {
        key: &'static str,
        value: f64,
        lo: f64,
        hi: f64,
    },
    #[error("session.engine_rpm = {rpm:?} must be increasing within [{lo}, {hi}]")]
    EngineRpm { rpm: [f64; 2], lo: f64, hi: f64 },
    #[error(transparent)]
    Effect(#[from] dogsync_plant::bench::EffectError),
}

/// The session schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyncSession {
    /// Seed of every random choice (episodes, ξ, noise, jitter).
    pub seed: u64,
    /// Length of the recording (episodes are appended until it is reached).
    pub duration_s: f64,
    /// Output side: "bench" (drive holds the output speed) or "vehicle".
    pub rig: Rig,
    /// Whether a chamber pressure sensor is fitted (else 0xFFFF is sent).
    pub pressure_sensor: bool,
    /// Share of upshifts (moving synchronizations); the rest are launches from standstill (not moving).
    pub moving_fraction: f64,
    /// Engine speed range before an upshift.
    pub engine_rpm: [f64; 2],
}

impl Default for SyncSession {
    fn default() -> Self {
        SyncSession {
            seed: 1,
            duration_s: 60.0,
            rig: Rig::Bench,
            pressure_sensor: true,
            moving_fraction: 0.5,
            engine_rpm: [1300.0, 1900.0],
        }
    }
}

/// A closed-loop session file: `[session]`, `[sensors]` (as the bench scenarios), `[effects]` (the
/// plant's hidden effects).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyncSessionConfig {
    pub session: SyncSession,
    pub sensors: Sensors,
    pub effects: HiddenEffects,
}

impl SyncSessionConfig {
    /// Parse from TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ReplayError> {
        let c: SyncSessionConfig = toml::from_str(text)
            .map_err(|e| ReplayError::Invalid(format!("invalid session {origin}: {e}")))?;
        c.validate().map_err(|problem| ReplayError::Session {
            origin: origin.to_string(),
            problem,
        })?;
        Ok(c)
    }

    /// Read a session file.
    pub fn load(path: &Path) -> Result<Self, ReplayError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ReplayError::Invalid(format!("cannot read {}: {e}", path.display())))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    pub fn validate(&self) -> Result<(), SessionError> {
        let s = &self.session;
        let range = |key, value: f64, lo, hi| {
            if value.is_finite() && (lo..=hi).contains(&value) {
                Ok(())
            } else {
                Err(SessionError::OutOfRange { key, value, lo, hi })
            }
        };
        range("session.duration_s", s.duration_s, 2.0, 3600.0)?;
        range("session.moving_fraction", s.moving_fraction, 0.0, 1.0)?;
        let (lo, hi) = (900.0, 2400.0);
        if !(s.engine_rpm[0] >= lo && s.engine_rpm[1] >= s.engine_rpm[0] && s.engine_rpm[1] <= hi) {
            return Err(SessionError::EngineRpm {
                rpm: s.engine_rpm,
                lo,
                hi,
            });
        }
        let n = &self.sensors;
        for (name, v, hi) in [
            ("sensors.speed_noise_rpm", n.speed_noise_rpm, 100.0),
            ("sensors.pressure_noise_kpa", n.pressure_noise_kpa, 100.0),
            ("sensors.sample_jitter_s", n.sample_jitter_s, 0.0009),
            ("sensors.stamp_jitter_s", n.stamp_jitter_s, 0.0004),
        ] {
            range(name, v, 0.0, hi)?;
        }
        Ok(self.effects.validate("effects")?)
    }

    /// The plant configuration of an episode (effects and noise from this file).
    pub fn plant_config(&self, seed: u64) -> PlantConfig {
        PlantConfig {
            rig: self.session.rig,
            pressure_sensor: self.session.pressure_sensor,
            seed,
            effects: self.effects.clone(),
            sensor_noise: SensorNoise {
                speed_noise_rpm: self.sensors.speed_noise_rpm,
                pressure_noise_kpa: self.sensors.pressure_noise_kpa,
            },
            ..PlantConfig::default()
        }
    }
}

/// Gears whose split is low (the odd ones): launches and upshifts that do not move the split, so every
/// synchronization of a session runs on the same input-side ratio.
fn odd_gears(p: &Params) -> Vec<u8> {
    let low = p.gear(1).map(|g| g.i_sp).unwrap_or(1.0);
    p.gears
        .iter()
        .filter(|g| (g.i_sp - low).abs() < 1e-12)
        .map(|g| g.gear)
        .collect()
}

/// Plan the episodes of a session: launches into gear 1 or 3 from standstill and upshifts two gears up
/// within the low split, at engine speeds drawn from `engine_rpm`.
pub fn plan(p: &Params, s: &SyncSession) -> Vec<Episode> {
    let mut rng = Rng::new(s.seed);
    let odd = odd_gears(p);
    let mut out = Vec::new();
    let mut t = 0.0;
    while t < s.duration_s {
        let seed = rng.next_u64();
        let moving = rng.uniform() < s.moving_fraction && odd.len() >= 2;
        let ep = if moving {
            let k = (rng.uniform() * (odd.len() - 1) as f64).floor() as usize;
            let (from, to) = (odd[k.min(odd.len() - 2)], odd[k.min(odd.len() - 2) + 1]);
            let g = p.gear(from).expect("gear in table");
            let w_e = rpm_to_rad_s(rng.range(s.engine_rpm[0], s.engine_rpm[1]));
            Episode {
                init: Initial::InGear {
                    gear: from,
                    w_os_rad_s: w_e / g.total(),
                },
                request: to,
                t_request_s: rng.range(0.15, 0.35),
                duration_s: 1.6,
                seed,
            }
        } else {
            let g = if rng.uniform() < 0.5 || odd.len() < 2 {
                odd[0]
            } else {
                odd[1]
            };
            Episode {
                init: Initial::Neutral {
                    gear_positions: g,
                    w_os_rad_s: 0.0,
                },
                request: g,
                t_request_s: rng.range(0.15, 0.35),
                duration_s: 1.8,
                seed,
            }
        };
        t += ep.duration_s + 0.01;
        out.push(ep);
    }
    out
}

fn enc(c: &mut Codec, m: &str, v: &[(&str, f64)]) -> Result<Frame, ReplayError> {
    c.encode(m, v).map_err(|e| enc_err(m, e))
}

fn enc_err(m: &str, e: dogsync_can::codec::CodecError) -> ReplayError {
    ReplayError::Invalid(format!("encoding {m}: {e}"))
}

/// Record a session: the planned episodes one after the other, 100 ms of I/O-unit silence between
/// them ([`super::closed_loop::EPISODE_GAP_CYCLES`]; the controller's clock keeps running), from
/// absolute time `t0`. Gearbox frames on `vcan1`, TC1 / ETC / the address claim on `vcan0`. The
/// gateway is the daemon's own [`GatewayCore`] (settings of the repository's `config/gateway.toml`)
/// driving `ctl`, as in [`super::closed_loop::run`]: one gateway path for live, replay and sessions.
pub fn record(
    p: &Params,
    ctl: Box<dyn Controller>,
    cfg: &SyncSessionConfig,
    t0: Duration,
) -> Result<Vec<Logged>, ReplayError> {
    let episodes = plan(p, &cfg.session);
    let mut rng = Rng::new(cfg.session.seed ^ 0x7177_e500_0000_0003);
    let (jit_sample, jit_stamp) = (cfg.sensors.sample_jitter_s, cfg.sensors.stamp_jitter_s);
    let mut io = Wire::contract();
    let mut console = Codec::contract();
    let settings = CoreSettings::from_config(&GatewayConfig::reference());
    let mut gw = GatewayCore::new(settings, Wire::contract(), ctl)
        .map_err(|e| ReplayError::Invalid(format!("gateway core: {e}")))?;
    let mut ob = Outbox::with_capacity(16);
    let iface = |side: Side| match side {
        Side::Vehicle => "vcan0",
        Side::Gearbox => "vcan1",
    };
    let mut out: Vec<Logged> = Vec::new();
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
    let mut inputs = PlantInputs::default();
    let us = |x: f64| Duration::from_nanos((x * 1e9).round().max(0.0) as u64);
    for (n, ep) in episodes.iter().enumerate() {
        if n > 0 {
            // between episodes the rig restarts: the I/O unit is silent while the gateway keeps
            // cycling (safe: stale inputs), so the next episode starts afresh
            for _ in 0..super::closed_loop::EPISODE_GAP_CYCLES {
                let t_cmd = t0 + Duration::from_millis(10 * k) + Duration::from_micros(3000);
                gw.cycle(t_cmd - t0, &mut ob);
                for (side, f) in ob.drain(..) {
                    out.push((t_cmd, iface(side), f));
                }
                k += 1;
            }
            inputs.duty = 0.0;
            inputs.dog_enable = false;
        }
        let mut plant = Plant::new(p, cfg.plant_config(ep.seed), ep.init)
            .map_err(|e| ReplayError::Invalid(format!("plant: {e}")))?;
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
            inputs.requested_gear = if te >= ep.t_request_s {
                ep.request
            } else {
                start_gear
            };
            if k.is_multiple_of(5) {
                let f = enc(
                    &mut console,
                    "TC1",
                    &[("TransRqedGear", inputs.requested_gear as f64)],
                )?;
                let t = base + Duration::from_micros(200);
                rx(&mut out, &mut gw, &mut ob, t, Side::Vehicle, f);
            }
            // the I/O unit samples its sensors
            let t_sample = base + us(0.001 + rng.range(-1.0, 1.0) * jit_sample);
            let po = plant.step(log_seconds(t_sample, t0), &inputs);
            let f = io
                .encode_sensors(IO_UNIT_SA, &io_unit_sensors(&po))
                .map_err(|e| enc_err("GBX_SENSORS", e))?;
            let t = base + us(0.001 + rng.range(-1.0, 1.0) * jit_stamp);
            rx(&mut out, &mut gw, &mut ob, t, Side::Gearbox, f);
            let f = io
                .encode_status(IO_UNIT_SA, &io_unit_status(&po))
                .map_err(|e| enc_err("GBX_STATUS", e))?;
            let t = base + us(0.0015 + rng.range(-1.0, 1.0) * jit_stamp);
            rx(&mut out, &mut gw, &mut ob, t, Side::Gearbox, f);
            // the gateway's cycle: GW_CSB_CMD stamped with jitter, GW_SYNC_STATUS 0.2 ms later
            let t_cmd = base + Duration::from_micros(3000);
            let t_cmd_stamp = t_cmd + us(rng.range(-1.0, 1.0) * jit_stamp);
            gw.cycle(t_cmd - t0, &mut ob);
            // the plant runs on the old command until the new one arrives
            plant.step(log_seconds(t_cmd, t0), &inputs);
            for (side, f) in ob.drain(..) {
                let name = match io.codec.decode(&f) {
                    Ok(d) => d.message.name.as_str(),
                    Err(_) => "",
                };
                let t = match (side, name) {
                    (Side::Gearbox, "GW_CSB_CMD") => {
                        // the I/O unit acts on the command as decoded from the wire
                        let d = io.codec.decode(&f).map_err(|e| {
                            ReplayError::Invalid(format!("decoding GW_CSB_CMD: {e}"))
                        })?;
                        inputs.duty = d.get("CsbSolenoidDuty").flatten().unwrap_or(0.0) / 100.0;
                        inputs.dog_enable = d.get("DogEnable").flatten() == Some(1.0);
                        t_cmd_stamp
                    }
                    (Side::Gearbox, "GW_SYNC_STATUS") => t_cmd + Duration::from_micros(200),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_mixes_launches_and_upshifts_within_the_low_split() {
        let p = Params::thesis();
        let s = SyncSession {
            duration_s: 60.0,
            ..Default::default()
        };
        let eps = plan(&p, &s);
        let total: f64 = eps.iter().map(|e| e.duration_s + 0.01).sum();
        assert!(total >= 60.0 && total < 62.0, "{total}");
        let moving = eps
            .iter()
            .filter(|e| matches!(e.init, Initial::InGear { .. }))
            .count();
        assert!(
            moving >= 8 && moving + 8 <= eps.len(),
            "{moving} of {}",
            eps.len()
        );
        let low = p.gear(1).unwrap().i_sp;
        for e in &eps {
            assert!((p.gear(e.request).unwrap().i_sp - low).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_session_values_are_named() {
        let e = SyncSessionConfig::from_toml_str("[session]\nmoving_fraction = 2.0\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("session.moving_fraction") && e.contains("x.toml"),
            "{e}"
        );
        let e =
            SyncSessionConfig::from_toml_str("[effects.chamber_leak]\narea_m2 = -1.0\n", "y.toml")
                .unwrap_err()
                .to_string();
        assert!(e.contains("effects.chamber_leak.area_m2"), "{e}");
        let e = SyncSessionConfig::from_toml_str("[session]\nrigg = \"bench\"\n", "z.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rigg"), "{e}");
    }

    #[test]
    fn session_problems_carry_key_value_and_range() {
        let e = SyncSessionConfig::from_toml_str("[sensors]\nsample_jitter_s = 0.002\n", "x.toml")
            .unwrap_err();
        match e {
            ReplayError::Session { origin, problem } => {
                assert_eq!(origin, "x.toml");
                assert_eq!(
                    problem,
                    SessionError::OutOfRange {
                        key: "sensors.sample_jitter_s",
                        value: 0.002,
                        lo: 0.0,
                        hi: 0.0009
                    }
                );
                assert_eq!(
                    problem.to_string(),
                    "sensors.sample_jitter_s = 0.002 must be in [0, 0.0009]"
                );
            }
            e => panic!("{e}"),
        }
        let c = SyncSessionConfig {
            effects: dogsync_plant::bench::HiddenEffects {
                chamber_leak: Some(dogsync_plant::bench::Leak { area_m2: -1.0 }),
                ..Default::default()
            },
            ..Default::default()
        };
        assert_eq!(
            c.validate(),
            Err(SessionError::Effect(
                dogsync_plant::bench::EffectError::Negative {
                    key: "effects.chamber_leak.area_m2".into(),
                    value: -1.0
                }
            ))
        );
    }
}
