//! Scripted plant scenarios (TOML): timed shift-console requests and fault injections.
//!
//! ```toml
//! name = "launch and two upshifts"
//! end_s = 6.0
//! [[step]]
//! at_s = 0.2
//! gear = 1                 # TC1 TransRqedGear from now on (0 = neutral)
//! [[step]]
//! at_s = 4.0
//! silence_sensors_s = 0.2  # the I/O unit stops sending GBX_SENSORS for this long
//! ```

use serde::{Deserialize, Serialize};
use std::path::Path;

use super::DaemonError;

/// One timed step: exactly one action.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Scenario time of the step.
    pub at_s: f64,
    /// The shift console requests this gear (0 = neutral) from now on.
    #[serde(default)]
    pub gear: Option<u8>,
    /// The plant sends no GBX_SENSORS for this long (stale-input test of the gateway).
    #[serde(default)]
    pub silence_sensors_s: Option<f64>,
    /// The plant sends no GBX_STATUS for this long.
    #[serde(default)]
    pub silence_status_s: Option<f64>,
}

/// The initial state of the plant.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    /// Vehicle speed at the start.
    #[serde(default)]
    pub vehicle_speed_kmh: f64,
    /// Engaged gear at the start (0 = neutral).
    #[serde(default)]
    pub gear: u8,
}

impl Default for Initial {
    fn default() -> Self {
        Self {
            vehicle_speed_kmh: 0.0,
            gear: 0,
        }
    }
}

/// A scenario value that breaks its rule: the step it is in (1 = first `[[step]]`; none for the
/// top-level keys) and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{fault}", step.map_or(String::new(), |n| format!("step {n}: ")))]
pub struct ScenarioProblem {
    /// Number of the `[[step]]` table (1 = first), or `None` for a top-level key.
    pub step: Option<usize>,
    /// The key, its value and the rule it breaks.
    pub fault: ScenarioFault,
}

/// What is wrong with a scenario value: the key, the value as read and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioFault {
    /// A time that must be positive (s).
    #[error("{key} = {value} must be a positive time")]
    NotPositiveTime {
        /// The key (`end_s`).
        key: &'static str,
        /// The value read (s).
        value: f64,
    },
    /// A value that must be finite and not negative.
    #[error("{key} = {value} must be >= 0")]
    Negative {
        /// The key (`initial.vehicle_speed_kmh`, `at_s`).
        key: &'static str,
        /// The value read, in the key's unit.
        value: f64,
    },
    /// A gear above the largest a scenario may request.
    #[error("{key} = {value} must be 0..={MAX_GEAR}")]
    Gear {
        /// The key (`initial.gear`, `gear`).
        key: &'static str,
        /// The gear read.
        value: u8,
    },
    /// A step earlier than the one before it.
    #[error("at_s = {at_s} is earlier than the previous step ({previous_s}); steps must be in time order")]
    Earlier {
        /// The step's time (s).
        at_s: f64,
        /// The previous step's time (s).
        previous_s: f64,
    },
    /// A step after the scenario's end.
    #[error("at_s = {at_s} is after end_s = {end_s}")]
    AfterEnd {
        /// The step's time (s).
        at_s: f64,
        /// The scenario's end (s).
        end_s: f64,
    },
    /// A step with no action or several.
    #[error(
        "needs exactly one action (gear, silence_sensors_s or silence_status_s), found {found}"
    )]
    Actions {
        /// Number of actions the step has.
        found: u8,
    },
    /// A silence duration that must be positive (s).
    #[error("{key} = {value} must be a positive duration")]
    NotPositiveDuration {
        /// The key (`silence_sensors_s`, `silence_status_s`).
        key: &'static str,
        /// The value read (s).
        value: f64,
    },
}

/// A scenario file.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name of the scenario (in logs and the summary).
    pub name: String,
    /// The plant exits (with its summary) at this scenario time.
    pub end_s: f64,
    /// The plant's state at scenario time 0 (defaults when absent).
    #[serde(default)]
    pub initial: Initial,
    /// What happens when, in time order (`[[step]]` tables).
    #[serde(default, rename = "step")]
    pub steps: Vec<Step>,
}

/// Largest gear number a scenario may request.
pub(crate) const MAX_GEAR: u8 = 12;

impl Scenario {
    /// Load and validate a scenario file.
    pub fn load(path: &Path) -> Result<Self, DaemonError> {
        let text = std::fs::read_to_string(path).map_err(|source| DaemonError::ScenarioRead {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parse and validate scenario text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, DaemonError> {
        let s: Scenario = toml::from_str(text).map_err(|source| DaemonError::ScenarioParse {
            path: origin.to_string(),
            source,
        })?;
        let problems = s.problems();
        if problems.is_empty() {
            Ok(s)
        } else {
            Err(DaemonError::ScenarioInvalid {
                path: origin.to_string(),
                problems,
            })
        }
    }

    /// Every problem, naming the step.
    pub fn problems(&self) -> Vec<ScenarioProblem> {
        let mut v = Vec::new();
        let top = |fault| ScenarioProblem { step: None, fault };
        if !(self.end_s.is_finite() && self.end_s > 0.0) {
            v.push(top(ScenarioFault::NotPositiveTime {
                key: "end_s",
                value: self.end_s,
            }));
        }
        if !(self.initial.vehicle_speed_kmh.is_finite() && self.initial.vehicle_speed_kmh >= 0.0) {
            v.push(top(ScenarioFault::Negative {
                key: "initial.vehicle_speed_kmh",
                value: self.initial.vehicle_speed_kmh,
            }));
        }
        if self.initial.gear > MAX_GEAR {
            v.push(top(ScenarioFault::Gear {
                key: "initial.gear",
                value: self.initial.gear,
            }));
        }
        let mut last = f64::NEG_INFINITY;
        for (k, s) in self.steps.iter().enumerate() {
            let at = |fault| ScenarioProblem {
                step: Some(k + 1),
                fault,
            };
            if !(s.at_s.is_finite() && s.at_s >= 0.0) {
                v.push(at(ScenarioFault::Negative {
                    key: "at_s",
                    value: s.at_s,
                }));
            } else {
                if s.at_s < last {
                    v.push(at(ScenarioFault::Earlier {
                        at_s: s.at_s,
                        previous_s: last,
                    }));
                }
                if s.at_s > self.end_s {
                    v.push(at(ScenarioFault::AfterEnd {
                        at_s: s.at_s,
                        end_s: self.end_s,
                    }));
                }
                last = s.at_s;
            }
            let actions = s.gear.is_some() as u8
                + s.silence_sensors_s.is_some() as u8
                + s.silence_status_s.is_some() as u8;
            if actions != 1 {
                v.push(at(ScenarioFault::Actions { found: actions }));
            }
            if let Some(g) = s.gear {
                if g > MAX_GEAR {
                    v.push(at(ScenarioFault::Gear {
                        key: "gear",
                        value: g,
                    }));
                }
            }
            for (key, d) in [
                ("silence_sensors_s", s.silence_sensors_s),
                ("silence_status_s", s.silence_status_s),
            ] {
                if let Some(d) = d {
                    if !(d.is_finite() && d > 0.0) {
                        v.push(at(ScenarioFault::NotPositiveDuration { key, value: d }));
                    }
                }
            }
        }
        v
    }

    /// Requested gear at scenario time `t_s` (the last `gear` step at or before it).
    pub fn requested_gear(&self, t_s: f64) -> u8 {
        self.steps
            .iter()
            .filter(|s| s.at_s <= t_s)
            .filter_map(|s| s.gear)
            .next_back()
            .unwrap_or(self.initial.gear)
    }

    /// Whether GBX_SENSORS is silenced at `t_s` (inside any `silence_sensors_s` window).
    pub(crate) fn sensors_silent(&self, t_s: f64) -> bool {
        self.steps.iter().any(|s| {
            s.silence_sensors_s
                .is_some_and(|d| t_s >= s.at_s && t_s < s.at_s + d)
        })
    }

    /// Whether GBX_STATUS is silenced at `t_s`.
    pub(crate) fn status_silent(&self, t_s: f64) -> bool {
        self.steps.iter().any(|s| {
            s.silence_status_s
                .is_some_and(|d| t_s >= s.at_s && t_s < s.at_s + d)
        })
    }

    /// Number of gear requests that change the requested gear (shifts the scenario asks for).
    pub(crate) fn shift_requests(&self) -> usize {
        let mut g = self.initial.gear;
        let mut n = 0;
        for s in &self.steps {
            if let Some(x) = s.gear {
                if x != g {
                    n += 1;
                    g = x;
                }
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EX: &str = r#"
name = "t"
end_s = 5.0
[[step]]
at_s = 0.2
gear = 1
[[step]]
at_s = 2.0
gear = 3
[[step]]
at_s = 3.0
silence_sensors_s = 0.1
"#;

    #[test]
    fn timeline_queries() {
        let s = Scenario::from_toml_str(EX, "ex").unwrap();
        assert_eq!(s.requested_gear(0.0), 0);
        assert_eq!(s.requested_gear(0.2), 1);
        assert_eq!(s.requested_gear(1.99), 1);
        assert_eq!(s.requested_gear(4.0), 3);
        assert!(!s.sensors_silent(2.99));
        assert!(s.sensors_silent(3.05));
        assert!(!s.sensors_silent(3.1));
        assert_eq!(s.shift_requests(), 2);
    }

    #[test]
    fn all_problems_named_by_step() {
        let bad = r#"
name = "t"
end_s = 1.0
[[step]]
at_s = 0.5
gear = 14
[[step]]
at_s = 0.2
gear = 1
silence_sensors_s = 0.1
[[step]]
at_s = 3.0
silence_status_s = -1.0
"#;
        let e = Scenario::from_toml_str(bad, "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml"), "{e}");
        assert!(e.contains("step 1: gear = 14"), "{e}");
        assert!(e.contains("step 2: at_s = 0.2 is earlier"), "{e}");
        assert!(e.contains("step 2: needs exactly one action"), "{e}");
        assert!(e.contains("step 3: at_s = 3 is after end_s"), "{e}");
        assert!(e.contains("step 3: silence_status_s"), "{e}");
    }

    #[test]
    fn unknown_field_is_rejected() {
        let e = Scenario::from_toml_str("name=\"x\"\nend_s=1.0\n[[step]]\nat_s=0.1\ngaer=1\n", "x")
            .unwrap_err();
        assert!(matches!(e, DaemonError::ScenarioParse { .. }), "{e:?}");
        assert_eq!(e.to_string(), "cannot read scenario x");
        let toml = std::error::Error::source(&e)
            .and_then(|c| c.downcast_ref::<toml::de::Error>())
            .expect("the TOML error is the source");
        assert!(toml.to_string().contains("gaer"), "{toml}");
        assert_eq!(
            dogsync_base::error::Chain(&e).to_string(),
            format!("cannot read scenario x: {toml}")
        );
    }

    #[test]
    fn a_missing_scenario_carries_the_os_error() {
        let e = Scenario::load(Path::new("no-such-scenario.toml")).unwrap_err();
        assert!(e.causes_on_its_line());
        assert_eq!(e.to_string(), "cannot read scenario no-such-scenario.toml");
        let io = std::error::Error::source(&e)
            .and_then(|c| c.downcast_ref::<std::io::Error>())
            .expect("the OS error is the source");
        assert_eq!(io.kind(), std::io::ErrorKind::NotFound);
    }

    #[test]
    fn problems_are_typed_with_step_key_and_value() {
        let s = Scenario::from_toml_str(
            "name=\"x\"\nend_s=1.0\n[initial]\ngear=13\n[[step]]\nat_s=0.5\ngear=1\n[[step]]\nat_s=0.25\nsilence_sensors_s=0.0\n",
            "x",
        );
        let DaemonError::ScenarioInvalid { path, problems } = s.unwrap_err() else {
            panic!("not an invalid scenario");
        };
        assert_eq!(path, "x");
        assert_eq!(
            problems,
            vec![
                ScenarioProblem {
                    step: None,
                    fault: ScenarioFault::Gear {
                        key: "initial.gear",
                        value: 13
                    }
                },
                ScenarioProblem {
                    step: Some(2),
                    fault: ScenarioFault::Earlier {
                        at_s: 0.25,
                        previous_s: 0.5
                    }
                },
                ScenarioProblem {
                    step: Some(2),
                    fault: ScenarioFault::NotPositiveDuration {
                        key: "silence_sensors_s",
                        value: 0.0
                    }
                },
            ]
        );
        let text: Vec<String> = problems.iter().map(ToString::to_string).collect();
        assert_eq!(
            text,
            [
                "initial.gear = 13 must be 0..=12",
                "step 2: at_s = 0.25 is earlier than the previous step (0.5); steps must be in time order",
                "step 2: silence_sensors_s = 0 must be a positive duration",
            ]
        );
    }

    #[test]
    fn repository_scenarios_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
        let mut n = 0;
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                Scenario::load(&p).unwrap();
                n += 1;
            }
        }
        assert!(n >= 2, "expected the repository's scenarios, found {n}");
    }
}
