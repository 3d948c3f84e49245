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

use super::closed_loop::{run_episodes, CycleTiming, Episode, Logged};
use super::ReplayError;
use dogsync_base::rng::Rng;
use dogsync_physics::params::{rpm_to_rad_s, Params, Rig};
use dogsync_plant::bench::{HiddenEffects, Sensors};
use dogsync_plant::{PlantConfig, SensorNoise};
use dogsync_sync::Controller;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Duration;

/// A session file value out of its range (`key` is the dotted path, its unit the key's suffix).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SessionError {
    /// A value outside its range.
    #[error("{key} = {value} must be in [{lo}, {hi}]")]
    OutOfRange {
        /// The dotted key path.
        key: &'static str,
        /// The value given.
        value: f64,
        /// Lowest valid value.
        lo: f64,
        /// Highest valid value.
        hi: f64,
    },
    /// `session.engine_rpm` is not an increasing pair within the gearbox's usable range.
    #[error("session.engine_rpm = {rpm:?} must be increasing within [{lo}, {hi}]")]
    EngineRpm {
        /// The pair given (rpm).
        rpm: [f64; 2],
        /// Lowest valid speed (rpm).
        lo: f64,
        /// Highest valid speed (rpm).
        hi: f64,
    },
    /// An effect of `[effects]` is out of its range.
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
    /// `[session]`: the schedule.
    pub session: SyncSession,
    /// `[sensors]`: sensor imperfections, as in the bench scenarios.
    pub sensors: Sensors,
    /// `[effects]`: the plant's hidden effects.
    pub effects: HiddenEffects,
}

impl SyncSessionConfig {
    /// Parse from TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ReplayError> {
        let c: SyncSessionConfig =
            toml::from_str(text).map_err(|source| ReplayError::SessionParse {
                origin: origin.to_string(),
                source,
            })?;
        c.validate().map_err(|problem| ReplayError::Session {
            origin: origin.to_string(),
            problem,
        })?;
        Ok(c)
    }

    /// Read a session file.
    pub fn load(path: &Path) -> Result<Self, ReplayError> {
        let text = std::fs::read_to_string(path).map_err(|source| ReplayError::SessionRead {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Check every value's range, the effects' included.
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
            Episode::upshift(from, to, w_e / g.total(), rng.range(0.15, 0.35), 1.6, seed)
        } else {
            let g = if rng.uniform() < 0.5 || odd.len() < 2 {
                odd[0]
            } else {
                odd[1]
            };
            Episode::launch(g, rng.range(0.15, 0.35), 1.8, seed)
        };
        t += ep.duration_s + 0.01;
        out.push(ep);
    }
    out
}

/// Record a session: the planned episodes one after the other, 100 ms of I/O-unit silence between
/// them (`super::closed_loop::EPISODE_GAP_CYCLES`; the controller's clock keeps running), from
/// absolute time `t0`. Gearbox frames on `vcan1`, TC1 / ETC / the address claim on `vcan0`. The
/// loop is `super::closed_loop::run_episodes` (the daemon's own [`GatewayCore`] driving `ctl`,
/// as in [`super::closed_loop::run`]: one gateway path for live, replay and sessions), with the
/// plant configured by this file and the I/O unit's sampling and stamp jitter
/// (`CycleTiming::Jittered`).
///
/// [`GatewayCore`]: crate::daemon::gateway::core::GatewayCore
pub fn record(
    p: &Params,
    ctl: Box<dyn Controller>,
    cfg: &SyncSessionConfig,
    t0: Duration,
) -> Result<Vec<Logged>, ReplayError> {
    let episodes = plan(p, &cfg.session);
    let mut rng = Rng::new(cfg.session.seed ^ 0x7177_e500_0000_0003);
    let timing = CycleTiming::Jittered {
        rng: &mut rng,
        sample_s: cfg.sensors.sample_jitter_s,
        stamp_s: cfg.sensors.stamp_jitter_s,
    };
    run_episodes(
        p,
        ctl,
        &episodes,
        t0,
        |ep| cfg.plant_config(ep.seed),
        timing,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_plant::Initial;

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
            .unwrap_err();
        assert_eq!(e.to_string(), "invalid session z.toml");
        let toml = std::error::Error::source(&e)
            .and_then(|c| c.downcast_ref::<toml::de::Error>())
            .expect("the TOML error is the source");
        assert!(toml.to_string().contains("rigg"), "{toml}");
        let line = dogsync_base::error::Chain(&e).to_string();
        assert_eq!(line, format!("invalid session z.toml: {toml}"));
    }

    #[test]
    fn a_missing_session_file_carries_the_os_error() {
        let path = Path::new("no-such-session.toml");
        let e = SyncSessionConfig::load(path).unwrap_err();
        assert!(e.causes_on_its_line());
        assert_eq!(e.to_string(), "cannot read no-such-session.toml");
        let io = std::error::Error::source(&e)
            .and_then(|c| c.downcast_ref::<std::io::Error>())
            .expect("the OS error is the source");
        assert_eq!(io.kind(), std::io::ErrorKind::NotFound);
        assert_eq!(
            dogsync_base::error::Chain(&e).to_string(),
            format!("cannot read no-such-session.toml: {io}")
        );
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
