//! The TX safety gate: the last check before a frame leaves the gateway, separate from the
//! controller. Only allowlisted frames (PGN, source address, length) pass; signal values must be
//! inside configured limits; an actuating signal (one with a safe value, e.g. CsbSolenoidDuty,
//! DogEnable) must carry its safe value unless the [`Permit`] handed in with the frame allows it,
//! and [`Gate::safe_frames`] supplies the safe frames (exhaust, dog enable off).
//!
//! The gate decides nothing about the state of the inputs: whether actuation is allowed is the
//! receive side's decision (the gateway's safe-state authority, as opendbc's `controls_allowed`),
//! which the caller passes as the [`Permit`] of each check. So the stale-input rule exists once.
//!
//! Sans-IO: `check(frame, permit)`. The gate owns the TSC1 counter of the messages it passes
//! (re-stamping counter and checksum), so safe frames and normal frames form one unbroken counter
//! sequence at the receiver.

use super::codec::{stamp_tsc1, Codec, CodecError};
use super::dbc::{EncodeError, SignalDef};
use super::frame::{Frame, FrameError};
use super::j1939::{Id, PGN_ADDRESS_CLAIMED};
use std::collections::BTreeMap;

/// Why a frame did not pass (or why a gate configuration is invalid).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// The frame's PGN, source address or destination is not allowlisted.
    #[error("frame 0x{id:X} is not on the TX allowlist ({reason})")]
    NotAllowed {
        /// The frame's identifier.
        id: u32,
        /// What is not allowlisted.
        reason: &'static str,
    },
    /// The frame's length is not the allowlisted one.
    #[error("{message}: {got} data bytes, the allowlist requires {want}")]
    WrongLength {
        /// The message's DBC name.
        message: String,
        /// Data bytes the frame has.
        got: usize,
        /// Data bytes the allowlist requires.
        want: u8,
    },
    /// A signal value is outside its limit (or "not available" where that is refused).
    #[error("{message}: {signal} = {value:?} is outside the limit [{min}, {max}]")]
    OutOfLimits {
        /// The message's DBC name.
        message: String,
        /// The signal.
        signal: String,
        /// The value (None: not available).
        value: Option<f64>,
        /// Lower limit.
        min: f64,
        /// Upper limit.
        max: f64,
    },
    /// An actuating signal leaves its safe value without the permit.
    #[error("{message}: {signal} must be at its safe value {safe}: {why}")]
    Unsafe {
        /// The message's DBC name.
        message: String,
        /// The signal.
        signal: String,
        /// Its safe value.
        safe: f64,
        /// Why actuation is not permitted (the permit's reason).
        why: String,
    },
    /// The gate configuration is invalid (names the rule).
    #[error("gate configuration: {0}")]
    Config(GateConfigProblem),
}

/// What is wrong with a gate configuration ([`Rejection::Config`]): the section (`allow`, `limits`,
/// `safe`), the message and signal, and the value or the codec's error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GateConfigProblem {
    /// An `AddressClaim` rule without a source address.
    #[error("AddressClaim needs an sa")]
    AddressClaimWithoutSa,
    /// An allowlisted message is not in the DBC files.
    #[error("allow: {source}")]
    AllowUnknown {
        /// The codec's error, naming the message.
        #[source]
        source: CodecError,
    },
    /// An allowlisted message has an 11-bit identifier.
    #[error("allow: {message} is not a 29-bit J1939 message")]
    AllowNotJ1939 {
        /// The message's DBC name.
        message: String,
    },
    /// Two rules allowlist the same PGN and source address.
    #[error("allow: {message} listed twice")]
    AllowTwice {
        /// The message as the second rule names it.
        message: String,
    },
    /// A limit names a message or signal the DBC files do not have.
    #[error("limits: {source}")]
    LimitUnknown {
        /// The codec's error, naming the message or signal.
        #[source]
        source: CodecError,
    },
    /// A limit's lower end lies above its upper end (or either is NaN).
    #[error("limits: {message}.{signal} min {min} > max {max}")]
    LimitOrder {
        /// The message's DBC name.
        message: String,
        /// The signal.
        signal: String,
        /// Lower limit.
        min: f64,
        /// Upper limit.
        max: f64,
    },
    /// A limit names a message that is not allowlisted.
    #[error("limits: {message} is not allowlisted")]
    LimitNotAllowed {
        /// The message's DBC name.
        message: String,
    },
    /// A safe rule names a message or signal the DBC files do not have, or its safe frame does not
    /// encode.
    #[error("safe: {source}")]
    SafeCodec {
        /// The codec's error.
        #[source]
        source: CodecError,
    },
    /// A safe value does not encode into its signal.
    #[error("safe: {message}.{signal}: {source}")]
    SafeValue {
        /// The message's DBC name.
        message: String,
        /// The signal.
        signal: String,
        /// Why the value does not encode.
        #[source]
        source: EncodeError,
    },
    /// More actuating signals than the eight permit bits.
    #[error("safe: more than 8 actuating signals")]
    TooManyActuating,
    /// A signal is both enforced (`values`) and a fill value.
    #[error("safe: {message}.{signal} is in both values and fill")]
    ValueAndFill {
        /// The message's DBC name.
        message: String,
        /// The signal.
        signal: String,
    },
    /// The safe frame with a rule's source address is no valid frame.
    #[error("safe: {source}")]
    SafeFrame {
        /// Why the frame is invalid.
        #[source]
        source: FrameError,
    },
    /// A safe rule names a message that is not allowlisted.
    #[error("safe: {message} is not allowlisted")]
    SafeNotAllowed {
        /// The message's DBC name.
        message: String,
    },
    /// A permit names a signal that has no safe value in the gate.
    #[error("{message}.{signal} has no safe value in the gate")]
    NoSafeValue {
        /// The message's DBC name.
        message: String,
        /// The signal.
        signal: String,
    },
}

/// One allowlisted message.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct AllowRule {
    /// DBC message name, or `"AddressClaim"` for PGN 60928.
    pub message: String,
    /// Source address; default: the DBC id's (0x03 for the gateway's messages).
    #[serde(default)]
    pub sa: Option<u8>,
    /// Destination address for PDU1 messages; default: any.
    #[serde(default)]
    pub da: Option<u8>,
}

/// A value limit on one signal.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LimitRule {
    /// DBC message name.
    pub message: String,
    /// Signal name.
    pub signal: String,
    /// Lower limit (physical value).
    pub min: f64,
    /// Upper limit (physical value).
    pub max: f64,
    /// Let the "not available" pattern through (default: rejected).
    #[serde(default)]
    pub allow_na: bool,
}

/// The safe content of an actuating message.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SafeRule {
    /// DBC message name.
    pub message: String,
    /// Signal → safe physical value (e.g. CsbSolenoidDuty = 0, DogEnable = 0), enforced while safe.
    pub values: BTreeMap<String, f64>,
    /// Other signals of the safe frame (not enforced), e.g. SyncMode = 0; the rest are "not available".
    #[serde(default)]
    pub fill: BTreeMap<String, f64>,
}

/// Gate configuration (embeddable in a TOML file as `[gate]`).
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GateConfig {
    /// The allowlisted messages; nothing else passes.
    pub allow: Vec<AllowRule>,
    /// Value limits.
    #[serde(default)]
    pub limits: Vec<LimitRule>,
    /// Safe contents of the actuating messages.
    #[serde(default)]
    pub safe: Vec<SafeRule>,
}

impl GateConfig {
    /// The contract's gateway output: GW_CSB_CMD, GW_SYNC_STATUS (gearbox bus), ETC1, ETC2 and the
    /// address claim (vehicle bus), TC1 forwarded from the shift console (SA 0x05 → DA 0x03).
    pub fn contract() -> GateConfig {
        let allow = |m: &str, sa: Option<u8>| AllowRule {
            message: m.into(),
            sa,
            da: None,
        };
        let limit = |s: &str, min: f64, max: f64| LimitRule {
            message: "GW_CSB_CMD".into(),
            signal: s.into(),
            min,
            max,
            allow_na: false,
        };
        GateConfig {
            allow: vec![
                allow("GW_CSB_CMD", None),
                allow("GW_SYNC_STATUS", None),
                allow("ETC1", None),
                allow("ETC2", None),
                allow("TC1", Some(0x05)),
                allow("AddressClaim", Some(0x03)),
            ],
            limits: vec![
                limit("CsbSolenoidDuty", 0.0, 100.0),
                limit("DogEnable", 0.0, 1.0),
                limit("SyncMode", 0.0, 2.0),
                limit("SyncPhase", 0.0, 6.0),
            ],
            safe: vec![SafeRule {
                message: "GW_CSB_CMD".into(),
                values: [
                    ("CsbSolenoidDuty".to_string(), 0.0),
                    ("DogEnable".to_string(), 0.0),
                ]
                .into_iter()
                .collect(),
                fill: [
                    ("SyncMode".to_string(), 0.0),
                    ("SyncPhase".to_string(), 0.0),
                ]
                .into_iter()
                .collect(),
            }],
        }
    }
}

/// Safe signals (layout, raw value, physical value, permit bit) and the complete safe frame.
type SafeTemplate = (Vec<(SignalDef, u64, f64, u8)>, Frame);

/// What the receive side allows the actuating signals to carry, handed to every [`Gate::check`]:
/// `allow` has the bit ([`Gate::permit_bits`]) of each safe signal that may leave its safe value;
/// `why` says why the others may not (the refusal's text).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Permit {
    /// Bits of the actuating signals that may leave their safe value.
    pub allow: u8,
    /// Why the others may not (shown in the refusal).
    pub why: &'static str,
}

impl Permit {
    /// Every actuating signal at its safe value.
    pub const fn deny(why: &'static str) -> Permit {
        Permit { allow: 0, why }
    }
    /// Every actuating signal free (inside its limits).
    pub const ALL: Permit = Permit {
        allow: u8::MAX,
        why: "",
    };
}

#[derive(Debug, Clone)]
struct Rule {
    name: String,
    pgn: u32,
    sa: u8,
    da: Option<u8>,
    len: u8,
    tsc1: bool,
    limits: Vec<(SignalDef, f64, f64, bool)>,
    /// Safe signals (layout, raw value, physical value) and the full safe frame.
    safe: Option<SafeTemplate>,
    next_counter: u8,
    passed: u64,
    rejected: u64,
}

/// Per-rule counts.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct GateStats {
    /// DBC message name of the rule.
    pub message: String,
    /// Frames passed.
    pub passed: u64,
    /// Frames refused.
    pub rejected: u64,
}

/// The TX safety gate.
#[derive(Debug, Clone)]
pub struct Gate {
    rules: Vec<Rule>,
    /// Names of the safe signals in permit-bit order.
    permit_names: Vec<(String, String)>,
    not_allowed: u64,
}

impl Gate {
    /// Resolve `cfg` against the codec's DBC messages.
    pub fn new(cfg: &GateConfig, codec: &Codec) -> Result<Gate, Rejection> {
        let cerr = Rejection::Config;
        let mut permit_names: Vec<(String, String)> = Vec::new();
        let mut codec = codec.clone();
        let mut rules: Vec<Rule> = Vec::new();
        for a in &cfg.allow {
            let rule = if a.message == "AddressClaim" {
                Rule {
                    name: a.message.clone(),
                    pgn: PGN_ADDRESS_CLAIMED,
                    sa: a.sa.ok_or(cerr(GateConfigProblem::AddressClaimWithoutSa))?,
                    da: a.da,
                    len: 8,
                    tsc1: false,
                    limits: vec![],
                    safe: None,
                    next_counter: 0,
                    passed: 0,
                    rejected: 0,
                }
            } else {
                let id = codec
                    .message_id(&a.message)
                    .map_err(|source| cerr(GateConfigProblem::AllowUnknown { source }))?;
                let m = codec.message(id);
                if !m.extended {
                    return Err(cerr(GateConfigProblem::AllowNotJ1939 {
                        message: m.name.clone(),
                    }));
                }
                let j = Id::from_raw(m.id);
                Rule {
                    name: m.name.clone(),
                    pgn: j.pgn(),
                    sa: a.sa.unwrap_or(j.sa()),
                    da: a.da,
                    len: m.size,
                    tsc1: m.tsc1.is_some(),
                    limits: vec![],
                    safe: None,
                    next_counter: 0,
                    passed: 0,
                    rejected: 0,
                }
            };
            if rules.iter().any(|r| r.pgn == rule.pgn && r.sa == rule.sa) {
                return Err(cerr(GateConfigProblem::AllowTwice {
                    message: a.message.clone(),
                }));
            }
            rules.push(rule);
        }
        for l in &cfg.limits {
            let r = codec
                .signal_ref(&l.message, &l.signal)
                .map_err(|source| cerr(GateConfigProblem::LimitUnknown { source }))?;
            if l.min.is_nan() || l.max.is_nan() || l.min > l.max {
                return Err(cerr(GateConfigProblem::LimitOrder {
                    message: l.message.clone(),
                    signal: l.signal.clone(),
                    min: l.min,
                    max: l.max,
                }));
            }
            let s = codec.message(r.msg).signals[r.sig as usize].clone();
            let mut any = false;
            for rule in rules.iter_mut().filter(|x| x.name == l.message) {
                rule.limits.push((s.clone(), l.min, l.max, l.allow_na));
                any = true;
            }
            if !any {
                return Err(cerr(GateConfigProblem::LimitNotAllowed {
                    message: l.message.clone(),
                }));
            }
        }
        for sr in &cfg.safe {
            let mut sigs = Vec::new();
            let mut values: Vec<(&str, f64)> = Vec::new();
            for (sig, v) in &sr.values {
                let r = codec
                    .signal_ref(&sr.message, sig)
                    .map_err(|source| cerr(GateConfigProblem::SafeCodec { source }))?;
                let s = codec.message(r.msg).signals[r.sig as usize].clone();
                let raw = s.to_raw(*v).map_err(|source| {
                    cerr(GateConfigProblem::SafeValue {
                        message: sr.message.clone(),
                        signal: sig.clone(),
                        source,
                    })
                })?;
                let key = (sr.message.clone(), sig.clone());
                let bit = match permit_names.iter().position(|k| *k == key) {
                    Some(i) => i,
                    None => {
                        permit_names.push(key);
                        permit_names.len() - 1
                    }
                };
                if bit >= 8 {
                    return Err(cerr(GateConfigProblem::TooManyActuating));
                }
                sigs.push((s, raw, *v, 1u8 << bit));
                values.push((sig.as_str(), *v));
            }
            for (sig, v) in &sr.fill {
                if sr.values.contains_key(sig) {
                    return Err(cerr(GateConfigProblem::ValueAndFill {
                        message: sr.message.clone(),
                        signal: sig.clone(),
                    }));
                }
                values.push((sig.as_str(), *v));
            }
            let frame = codec
                .encode(&sr.message, &values)
                .map_err(|source| cerr(GateConfigProblem::SafeCodec { source }))?;
            let mut any = false;
            for rule in rules.iter_mut().filter(|x| x.name == sr.message) {
                let f = Frame::new_extended(
                    Id::from_raw(frame.id()).with_sa(rule.sa).raw(),
                    frame.data(),
                )
                .map_err(|source| cerr(GateConfigProblem::SafeFrame { source }))?;
                rule.safe = Some((sigs.clone(), f));
                any = true;
            }
            if !any {
                return Err(cerr(GateConfigProblem::SafeNotAllowed {
                    message: sr.message.clone(),
                }));
            }
        }
        Ok(Gate {
            rules,
            permit_names,
            not_allowed: 0,
        })
    }

    /// The permit bits of these actuating signals of `message` (for [`Permit::allow`]).
    pub fn permit_bits(&self, message: &str, signals: &[&str]) -> Result<u8, Rejection> {
        let mut bits = 0;
        for s in signals {
            let i = self
                .permit_names
                .iter()
                .position(|(m, n)| m == message && n == s)
                .ok_or_else(|| {
                    Rejection::Config(GateConfigProblem::NoSafeValue {
                        message: message.to_string(),
                        signal: s.to_string(),
                    })
                })?;
            bits |= 1 << i;
        }
        Ok(bits)
    }

    /// Check one outgoing frame under `permit`. On success, returns the frame to send
    /// (counter/checksum re-stamped for TSC1 messages).
    pub fn check(&mut self, frame: &Frame, permit: Permit) -> Result<Frame, Rejection> {
        if !frame.is_extended() || !frame.is_data() || frame.is_fd() {
            self.not_allowed += 1;
            return Err(Rejection::NotAllowed {
                id: frame.id(),
                reason: "only classic 29-bit data frames are sent",
            });
        }
        let j = Id::from_raw(frame.id());
        let Some(rule) = self
            .rules
            .iter_mut()
            .find(|r| r.pgn == j.pgn() && r.sa == j.sa() && r.da.is_none_or(|d| d == j.da()))
        else {
            self.not_allowed += 1;
            return Err(Rejection::NotAllowed {
                id: frame.id(),
                reason: "PGN/source address not listed",
            });
        };
        let res = Self::check_rule(rule, permit, frame);
        match &res {
            Ok(_) => rule.passed += 1,
            Err(_) => rule.rejected += 1,
        }
        res
    }

    fn check_rule(rule: &mut Rule, permit: Permit, frame: &Frame) -> Result<Frame, Rejection> {
        if frame.len() != rule.len as usize {
            return Err(Rejection::WrongLength {
                message: rule.name.clone(),
                got: frame.len(),
                want: rule.len,
            });
        }
        let data = frame.padded();
        if let Some((sigs, _)) = &rule.safe {
            for (s, raw, phys, bit) in sigs {
                if permit.allow & bit == 0 && s.extract(data) != *raw {
                    return Err(Rejection::Unsafe {
                        message: rule.name.clone(),
                        signal: s.name.clone(),
                        safe: *phys,
                        why: permit.why.to_string(),
                    });
                }
            }
        }
        for (s, min, max, allow_na) in &rule.limits {
            let v = s.to_phys(s.extract(data));
            let ok = match v {
                None => *allow_na,
                Some(v) => v >= *min && v <= *max,
            };
            if !ok {
                return Err(Rejection::OutOfLimits {
                    message: rule.name.clone(),
                    signal: s.name.clone(),
                    value: v,
                    min: *min,
                    max: *max,
                });
            }
        }
        if rule.tsc1 {
            let f = stamp_tsc1(frame, rule.next_counter);
            rule.next_counter = (rule.next_counter + 1) & 0xF;
            return Ok(f);
        }
        Ok(*frame)
    }

    /// The safe frames (e.g. GW_CSB_CMD with exhaust and dog enable off), counter-stamped in
    /// sequence with the frames passed so far: what to send instead of a refused actuating frame,
    /// and at shutdown.
    pub fn safe_frames(&mut self) -> Vec<Frame> {
        let mut out = Vec::new();
        for rule in self.rules.iter_mut() {
            if let Some((_, f)) = &rule.safe {
                let f = if rule.tsc1 {
                    let s = stamp_tsc1(f, rule.next_counter);
                    rule.next_counter = (rule.next_counter + 1) & 0xF;
                    s
                } else {
                    *f
                };
                rule.passed += 1;
                out.push(f);
            }
        }
        out
    }

    /// Move the allowlisted source address of `messages` to `sa` (safe templates included): the
    /// gateway's own J1939 messages follow its claimed address after an address-claim contention.
    /// Returns how many rules moved; no allocation.
    pub fn set_source(&mut self, messages: &[&str], sa: u8) -> usize {
        let mut n = 0;
        for r in self.rules.iter_mut() {
            if r.sa == sa || !messages.contains(&r.name.as_str()) {
                continue;
            }
            r.sa = sa;
            if let Some((_, f)) = &mut r.safe {
                if let Ok(moved) =
                    Frame::new_extended(Id::from_raw(f.id()).with_sa(sa).raw(), f.data())
                {
                    *f = moved;
                }
            }
            n += 1;
        }
        n
    }

    /// Per-rule counts.
    pub fn stats(&self) -> Vec<GateStats> {
        self.rules
            .iter()
            .map(|r| GateStats {
                message: r.name.clone(),
                passed: r.passed,
                rejected: r.rejected,
            })
            .collect()
    }
    /// Frames matching no allowlist entry.
    pub fn not_allowed(&self) -> u64 {
        self.not_allowed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: Permit = Permit::ALL;
    const STALE: Permit = Permit::deny("inputs are stale");

    fn setup() -> (Gate, Codec) {
        let codec = Codec::contract();
        (Gate::new(&GateConfig::contract(), &codec).unwrap(), codec)
    }

    fn cmd(codec: &mut Codec, duty: f64, enable: f64) -> Frame {
        codec
            .encode(
                "GW_CSB_CMD",
                &[
                    ("CsbSolenoidDuty", duty),
                    ("DogEnable", enable),
                    ("SyncMode", 2.0),
                    ("SyncPhase", 2.0),
                ],
            )
            .unwrap()
    }

    #[test]
    fn allowlist_by_pgn_sa_and_length() {
        let (mut g, mut codec) = setup();
        let ok = codec
            .encode("GW_SYNC_STATUS", &[("EstChamberPressure", 300.0)])
            .unwrap();
        assert!(g.check(&ok, OK).is_ok());
        // Same PGN from another source address: not ours to send.
        let other = Frame::new_extended(0x18FF2104, ok.data()).unwrap();
        assert!(matches!(
            g.check(&other, OK),
            Err(Rejection::NotAllowed { .. })
        ));
        // Not listed at all: EEC1 (the engine's message).
        let eec1 = codec.encode("EEC1", &[("EngSpeed", 800.0)]).unwrap();
        assert!(matches!(
            g.check(&eec1, OK),
            Err(Rejection::NotAllowed { .. })
        ));
        let short = Frame::new_extended(ok.id(), &ok.data()[..7]).unwrap();
        assert!(matches!(
            g.check(&short, OK),
            Err(Rejection::WrongLength { got: 7, .. })
        ));
        let std = Frame::new_standard(0x100, &[0; 8]).unwrap();
        assert!(g.check(&std, OK).is_err());
        // Address claim from 0x03 passes, from 0x04 does not.
        let ac = Frame::new_extended(0x18EEFF03, &[0; 8]).unwrap();
        assert!(g.check(&ac, OK).is_ok());
        let ac4 = Frame::new_extended(0x18EEFF04, &[0; 8]).unwrap();
        assert!(g.check(&ac4, OK).is_err());
        assert_eq!(g.not_allowed(), 4);
    }

    #[test]
    fn set_source_moves_only_the_named_messages_and_their_safe_frames() {
        let (mut g, mut codec) = setup();
        let ac = |sa: u8| Frame::new_extended(0x18EE_FF00 | u32::from(sa), &[0; 8]).unwrap();
        let safe_ids =
            |g: &mut Gate| -> Vec<u32> { g.safe_frames().iter().map(|f| f.id()).collect() };
        let before = safe_ids(&mut g);
        assert_eq!(g.set_source(&["AddressClaim"], 0x80), 1);
        assert_eq!(g.set_source(&["AddressClaim"], 0x80), 0, "already there");
        assert!(g.check(&ac(0x80), OK).is_ok());
        assert!(
            g.check(&ac(0x03), OK).is_err(),
            "the old address is no longer ours"
        );
        // other rules untouched: GW_SYNC_STATUS from 0x03 still passes, its safe frame unchanged
        let ss = codec
            .encode("GW_SYNC_STATUS", &[("EstChamberPressure", 300.0)])
            .unwrap();
        assert!(g.check(&ss, OK).is_ok());
        assert_eq!(safe_ids(&mut g), before);
        // a rule with a safe frame moves its safe frame too
        assert_eq!(g.set_source(&["GW_CSB_CMD"], 0x81), 1);
        let moved = safe_ids(&mut g);
        assert!(moved.iter().any(|id| id & 0xFF == 0x81), "{moved:X?}");
        assert!(
            g.check(&cmd(&mut codec, 0.0, 0.0), OK).is_err(),
            "0x03 no longer allowed"
        );
    }

    #[test]
    fn value_limits() {
        let (mut g, mut codec) = setup();
        assert!(g.check(&cmd(&mut codec, 60.0, 1.0), OK).is_ok());
        // DogEnable 2 (error) is a valid encoding but not something the gateway may command.
        let e = g.check(&cmd(&mut codec, 60.0, 2.0), OK).unwrap_err();
        assert!(
            matches!(e, Rejection::OutOfLimits { ref signal, .. } if signal == "DogEnable"),
            "{e}"
        );
        // Raw duty 0xFF (n/a, would be 102 %) is rejected.
        let mut f = cmd(&mut codec, 60.0, 1.0);
        f.data_mut()[0] = 0xFF;
        let e = g.check(&f, OK).unwrap_err();
        assert!(
            matches!(e, Rejection::OutOfLimits { value: None, .. }),
            "{e}"
        );
        f.data_mut()[0] = 0xFB; // 100.4 %
        assert!(g.check(&f, OK).is_err());
    }

    #[test]
    fn a_denied_permit_lets_only_safe_values_out_and_the_safe_frame_is_exhaust_and_enable_off() {
        let (mut g, mut codec) = setup();
        let e = g.check(&cmd(&mut codec, 60.0, 1.0), STALE).unwrap_err();
        assert!(matches!(e, Rejection::Unsafe { .. }), "{e}");
        assert!(e.to_string().contains("inputs are stale"), "{e}");
        // Safe values pass; other messages are unaffected.
        assert!(g.check(&cmd(&mut codec, 0.0, 0.0), STALE).is_ok());
        let st = codec.encode("GW_SYNC_STATUS", &[]).unwrap();
        assert!(g.check(&st, STALE).is_ok());
        let safe = g.safe_frames();
        assert_eq!(safe.len(), 1);
        let mut rx = Codec::contract();
        let d = rx.receive(&safe[0]).unwrap();
        assert_eq!(d.get("CsbSolenoidDuty"), Some(Some(0.0)));
        assert_eq!(d.get("DogEnable"), Some(Some(0.0)));
        assert_eq!(d.get("SyncMode"), Some(Some(0.0)));
        assert_eq!(d.get("SyncPhase"), Some(Some(0.0)));
        // The safe frame itself passes the gate's own checks (limits included).
        let mut g2 = g.clone();
        assert!(g2.check(&safe[0], STALE).is_ok());
        // The gate keeps no state of its own: the next allowed permit lets actuation through.
        assert!(g.check(&cmd(&mut codec, 60.0, 1.0), OK).is_ok());
    }

    #[test]
    fn a_permit_frees_each_actuating_signal_on_its_own() {
        let (mut g, mut codec) = setup();
        let duty = g.permit_bits("GW_CSB_CMD", &["CsbSolenoidDuty"]).unwrap();
        let enable = g.permit_bits("GW_CSB_CMD", &["DogEnable"]).unwrap();
        assert_ne!(duty, enable);
        assert_eq!(
            g.permit_bits("GW_CSB_CMD", &["CsbSolenoidDuty", "DogEnable"])
                .unwrap(),
            duty | enable
        );
        let load_only = Permit {
            allow: duty,
            why: "the shift phase does not permit dog enable",
        };
        assert!(g.check(&cmd(&mut codec, 100.0, 0.0), load_only).is_ok());
        let e = g
            .check(&cmd(&mut codec, 100.0, 1.0), load_only)
            .unwrap_err();
        assert!(
            matches!(e, Rejection::Unsafe { ref signal, .. } if signal == "DogEnable"),
            "{e}"
        );
        assert!(e.to_string().contains("does not permit dog enable"), "{e}");
        let enable_only = Permit {
            allow: enable,
            why: "no load",
        };
        assert!(g.check(&cmd(&mut codec, 0.0, 1.0), enable_only).is_ok());
        assert!(g.check(&cmd(&mut codec, 0.4, 1.0), enable_only).is_err());
        assert!(
            g.permit_bits("GW_CSB_CMD", &["SyncMode"]).is_err(),
            "not actuating"
        );
        assert!(g.permit_bits("ETC1", &["DogEnable"]).is_err());
    }

    #[test]
    fn counters_stay_in_sequence_across_normal_and_safe_frames() {
        let (mut g, mut codec) = setup();
        let mut rx = Codec::contract();
        for i in 0..50 {
            if i % 7 == 0 {
                // The codec's own counter repeats relative to what the gate sent; the gate re-stamps.
                for f in g.safe_frames() {
                    rx.receive(&f).unwrap();
                }
            } else {
                let f = g.check(&cmd(&mut codec, 40.0, 0.0), OK).unwrap();
                rx.receive(&f).unwrap();
            }
        }
        let id = rx.message_id("GW_CSB_CMD").unwrap();
        assert_eq!(rx.rx_stats(id).accepted, 50);
        assert_eq!(rx.rx_stats(id).repeated_counter, 0);
    }

    #[test]
    fn config_errors_name_the_problem_and_toml_loads() {
        let codec = Codec::contract();
        let mut cfg = GateConfig::contract();
        cfg.limits[0].signal = "Duty".into();
        let e = Gate::new(&cfg, &codec).unwrap_err().to_string();
        assert!(e.contains("Duty") && e.contains("limits"), "{e}");
        let mut cfg = GateConfig::contract();
        cfg.safe[0].values.insert("CsbSolenoidDuty".into(), 150.0);
        assert!(Gate::new(&cfg, &codec)
            .unwrap_err()
            .to_string()
            .contains("safe"));
        let toml_text = r#"
            allow = [{ message = "GW_CSB_CMD" }, { message = "AddressClaim", sa = 3 }]
            limits = [{ message = "GW_CSB_CMD", signal = "CsbSolenoidDuty", min = 0, max = 80 }]
            safe = [{ message = "GW_CSB_CMD", values = { CsbSolenoidDuty = 0, DogEnable = 0 } }]
        "#;
        let cfg: GateConfig = toml::from_str(toml_text).unwrap();
        let mut g = Gate::new(&cfg, &codec).unwrap();
        let mut c = codec.clone();
        assert!(
            g.check(&cmd(&mut c, 90.0, 1.0), OK).is_err(),
            "80 % limit from TOML"
        );
        assert!(toml::from_str::<GateConfig>("allow = []\nbogus = 1").is_err());
        // the gate has no timeout of its own any more: the old key is refused, not ignored
        assert!(toml::from_str::<GateConfig>("stale_ms = 30\nallow = []").is_err());
    }

    /// The gate's configuration error for `cfg` over `codec`: the problem, and the message printed.
    fn problem(cfg: &GateConfig, codec: &Codec) -> (GateConfigProblem, String) {
        let e = Gate::new(cfg, codec).unwrap_err();
        let text = e.to_string();
        match e {
            Rejection::Config(p) => (p, text),
            other => panic!("not a configuration error: {other:?}"),
        }
    }

    #[test]
    fn each_config_problem_names_its_section_message_and_signal() {
        use std::error::Error;
        // the contract DBCs plus a 9-signal message, a CAN FD message and an 11-bit message
        let extra = "VERSION \"\"\n\nBS_:\n\nBU_: Gateway\n\n\
            BO_ 2566860803 NINE: 8 Gateway\n\
            \x20SG_ S0 : 0|1@1+ (1,0) [0|1] \"\" Gateway\n\
            \x20SG_ S1 : 1|1@1+ (1,0) [0|1] \"\" Gateway\n\
            \x20SG_ S2 : 2|1@1+ (1,0) [0|1] \"\" Gateway\n\
            \x20SG_ S3 : 3|1@1+ (1,0) [0|1] \"\" Gateway\n\
            \x20SG_ S4 : 4|1@1+ (1,0) [0|1] \"\" Gateway\n\
            \x20SG_ S5 : 5|1@1+ (1,0) [0|1] \"\" Gateway\n\
            \x20SG_ S6 : 6|1@1+ (1,0) [0|1] \"\" Gateway\n\
            \x20SG_ S7 : 7|1@1+ (1,0) [0|1] \"\" Gateway\n\
            \x20SG_ S8 : 8|1@1+ (1,0) [0|1] \"\" Gateway\n\n\
            BO_ 2566861059 WIDE: 64 Gateway\n\
            \x20SG_ A : 0|8@1+ (1,0) [0|255] \"\" Gateway\n\n\
            BO_ 100 STD: 8 Gateway\n\
            \x20SG_ B : 0|8@1+ (1,0) [0|255] \"\" Gateway\n";
        let codec = Codec::from_strs(&[
            ("dbc/vehicle.dbc", crate::codec::VEHICLE_DBC),
            ("dbc/gearbox.dbc", crate::codec::GEARBOX_DBC),
            ("extra.dbc", extra),
        ])
        .unwrap();
        let allow = |m: &str| AllowRule {
            message: m.into(),
            sa: None,
            da: None,
        };
        let base = GateConfig::contract();

        let mut cfg = base.clone();
        cfg.allow.push(allow("AddressClaim"));
        cfg.allow
            .retain(|a| a.message != "AddressClaim" || a.sa.is_none());
        let (p, text) = problem(&cfg, &codec);
        assert_eq!(p, GateConfigProblem::AddressClaimWithoutSa);
        assert_eq!(text, "gate configuration: AddressClaim needs an sa");

        let mut cfg = base.clone();
        cfg.allow.push(allow("NOPE"));
        let (p, text) = problem(&cfg, &codec);
        assert_eq!(
            text,
            "gate configuration: allow: no message named NOPE in the loaded DBC files"
        );
        assert_eq!(
            p.source().and_then(|s| s.downcast_ref::<CodecError>()),
            Some(&CodecError::UnknownMessage("NOPE".into()))
        );

        let mut cfg = base.clone();
        cfg.allow.push(allow("STD"));
        let (p, text) = problem(&cfg, &codec);
        assert_eq!(
            p,
            GateConfigProblem::AllowNotJ1939 {
                message: "STD".into()
            }
        );
        assert_eq!(
            text,
            "gate configuration: allow: STD is not a 29-bit J1939 message"
        );

        let mut cfg = base.clone();
        cfg.allow.push(allow("GW_CSB_CMD"));
        let (_, text) = problem(&cfg, &codec);
        assert_eq!(text, "gate configuration: allow: GW_CSB_CMD listed twice");

        let mut cfg = base.clone();
        cfg.limits[0].signal = "Duty".into();
        let (p, text) = problem(&cfg, &codec);
        assert_eq!(
            text,
            "gate configuration: limits: message GW_CSB_CMD has no signal named Duty"
        );
        assert!(matches!(
            p.source().and_then(|s| s.downcast_ref::<CodecError>()),
            Some(CodecError::UnknownSignal { signal, .. }) if signal == "Duty"
        ));

        let mut cfg = base.clone();
        cfg.limits[0].min = 5.0;
        cfg.limits[0].max = 1.5;
        let (p, text) = problem(&cfg, &codec);
        assert!(
            matches!(p, GateConfigProblem::LimitOrder { min, max, .. } if min == 5.0 && max == 1.5)
        );
        assert_eq!(
            text,
            format!(
                "gate configuration: limits: GW_CSB_CMD.{} min 5 > max 1.5",
                cfg.limits[0].signal
            )
        );

        let mut cfg = base.clone();
        cfg.limits.push(LimitRule {
            message: "EEC1".into(),
            signal: "EngSpeed".into(),
            min: 0.0,
            max: 3000.0,
            allow_na: false,
        });
        let (_, text) = problem(&cfg, &codec);
        assert_eq!(text, "gate configuration: limits: EEC1 is not allowlisted");

        let mut cfg = base.clone();
        cfg.safe[0].values.insert("Nope".into(), 0.0);
        let (p, text) = problem(&cfg, &codec);
        assert_eq!(
            text,
            "gate configuration: safe: message GW_CSB_CMD has no signal named Nope"
        );
        assert!(p
            .source()
            .is_some_and(|s| s.downcast_ref::<CodecError>().is_some()));

        let mut cfg = base.clone();
        cfg.safe[0].values.insert("CsbSolenoidDuty".into(), 150.0);
        let (p, text) = problem(&cfg, &codec);
        assert_eq!(
            text,
            "gate configuration: safe: GW_CSB_CMD.CsbSolenoidDuty: value 150 is outside the DBC range [0, 100]"
        );
        assert_eq!(
            p.source().and_then(|s| s.downcast_ref::<EncodeError>()),
            Some(&EncodeError::OutOfRange {
                value: 150.0,
                min: 0.0,
                max: 100.0
            })
        );

        let mut cfg = base.clone();
        cfg.allow.push(allow("NINE"));
        cfg.safe.push(SafeRule {
            message: "NINE".into(),
            values: (0..9).map(|i| (format!("S{i}"), 0.0)).collect(),
            fill: BTreeMap::new(),
        });
        let (p, text) = problem(&cfg, &codec);
        assert_eq!(p, GateConfigProblem::TooManyActuating);
        assert_eq!(
            text,
            "gate configuration: safe: more than 8 actuating signals"
        );

        let mut cfg = base.clone();
        cfg.safe[0].fill.insert("DogEnable".into(), 0.0);
        let (_, text) = problem(&cfg, &codec);
        assert_eq!(
            text,
            "gate configuration: safe: GW_CSB_CMD.DogEnable is in both values and fill"
        );

        let mut cfg = base.clone();
        cfg.safe[0].fill.insert("SyncPhase".into(), 20.0);
        let (p, text) = problem(&cfg, &codec);
        assert!(matches!(
            p.source().and_then(|s| s.downcast_ref::<CodecError>()),
            Some(CodecError::BadValue { signal, .. }) if signal == "SyncPhase"
        ));
        assert_eq!(
            text,
            format!("gate configuration: safe: {}", p.source().unwrap())
        );

        let mut cfg = base.clone();
        cfg.allow.push(allow("WIDE"));
        cfg.safe.push(SafeRule {
            message: "WIDE".into(),
            values: [("A".to_string(), 0.0)].into_iter().collect(),
            fill: BTreeMap::new(),
        });
        let (p, text) = problem(&cfg, &codec);
        assert_eq!(
            p.source().and_then(|s| s.downcast_ref::<FrameError>()),
            Some(&FrameError::ClassicTooLong { len: 64 })
        );
        assert_eq!(
            text,
            "gate configuration: safe: 64 data bytes is too long for a classic CAN frame (max 8)"
        );

        let mut cfg = base.clone();
        cfg.safe.push(SafeRule {
            message: "EEC1".into(),
            values: [("EngSpeed".to_string(), 0.0)].into_iter().collect(),
            fill: BTreeMap::new(),
        });
        let (_, text) = problem(&cfg, &codec);
        assert_eq!(text, "gate configuration: safe: EEC1 is not allowlisted");

        let g = Gate::new(&base, &codec).unwrap();
        let e = g.permit_bits("GW_CSB_CMD", &["SyncMode"]).unwrap_err();
        assert_eq!(
            e,
            Rejection::Config(GateConfigProblem::NoSafeValue {
                message: "GW_CSB_CMD".into(),
                signal: "SyncMode".into()
            })
        );
        assert_eq!(
            e.to_string(),
            "gate configuration: GW_CSB_CMD.SyncMode has no safe value in the gate"
        );
    }

    #[test]
    fn random_frames_never_panic_and_never_pass_unlisted() {
        let (mut g, _) = setup();
        let mut rng = dogsync_base::rng::Rng::new(17);
        for i in 0..100_000u64 {
            let raw = (rng.uniform() * 536_870_912.0) as u32 & 0x1FFF_FFFF;
            let len = (rng.uniform() * 9.0) as usize;
            let d: Vec<u8> = (0..len).map(|_| (rng.uniform() * 256.0) as u8).collect();
            let f = Frame::new_extended(raw, &d).unwrap();
            let permit = if i % 10 == 0 { OK } else { STALE };
            if let Ok(out) = g.check(&f, permit) {
                let j = Id::from_raw(out.id());
                assert!(
                    [0xFF20, 0xFF21, 61442, 61445, 256, 60928].contains(&j.pgn()),
                    "{out:?} passed"
                );
            }
        }
    }
}
