//! Typed view of the contract messages (shared/spec/can-interface.md) over the DBC-driven codec.
//!
//! Every message and signal is resolved by name once, when the DBC files are loaded, so a DBC that
//! lacks one is refused at start-up naming it; per frame, decoding and encoding are index look-ups
//! without allocation. "Not available" values are `None`.

use crate::codec::{Codec, CodecError, MsgId};
use crate::frame::Frame;

/// Errors of the typed contract view.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    /// The DBC files lack contract messages.
    #[error("the DBC files lack message(s) {}", .0.join(", "))]
    MissingMessages(Vec<String>),
    /// The DBC files lack contract signals (`MESSAGE.Signal`).
    #[error("the DBC files lack signal(s) {}", .0.join(", "))]
    MissingSignals(Vec<String>),
}

/// Source address of the gearbox I/O unit in the contract DBC (GBX_SENSORS, GBX_STATUS ids).
pub const IO_UNIT_SA: u8 = 0x80;

/// EEC1: engine speed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Eec1 {
    /// Engine speed (rpm).
    pub engine_rpm: Option<f64>,
}

/// CCVS1: wheel-based vehicle speed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Ccvs1 {
    /// Wheel-based vehicle speed (km/h).
    pub speed_kmh: Option<f64>,
}

/// TC1: the shift console's requested gear (0 = neutral, negative = reverse).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tc1 {
    /// Requested gear (0 = neutral, negative = reverse).
    pub requested_gear: Option<i16>,
}

/// ETC1: shift in process, transmission output and input shaft speeds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Etc1 {
    /// Shift in process: 0 no, 1 yes.
    pub shift_in_process: Option<u8>,
    /// Transmission output shaft speed (rpm).
    pub output_rpm: Option<f64>,
    /// Transmission input shaft speed (rpm).
    pub input_rpm: Option<f64>,
}

/// ETC2: selected gear, actual ratio, current gear.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Etc2 {
    /// Selected gear (the gear being shifted to; 0 = neutral).
    pub selected_gear: Option<i16>,
    /// Actual ratio, input / output shaft speed.
    pub actual_ratio: Option<f64>,
    /// Current gear (0 = neutral).
    pub current_gear: Option<i16>,
}

/// GBX_SENSORS: shaft speeds, chamber pressure (None: no sensor fitted), clutch position.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GbxSensors {
    /// Input shaft speed (rpm).
    pub input_rpm: Option<f64>,
    /// Output shaft speed (rpm).
    pub output_rpm: Option<f64>,
    /// Brake chamber pressure (kPa, absolute) (None: no sensor fitted).
    pub chamber_kpa: Option<f64>,
    /// Clutch position (%) (0 engaged … 100 open).
    pub clutch_pct: Option<f64>,
}

/// GBX_STATUS: the I/O unit's shift sequencer.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GbxStatus {
    /// Gear the sequencer is shifting to (0 = neutral).
    pub requested_gear: Option<i16>,
    /// Gear engaged (0 = neutral).
    pub current_gear: Option<i16>,
    /// ShiftPhase code (contract table; 15 = n/a → None).
    pub shift_phase: Option<u8>,
    /// The split actuator is moving.
    pub split_shifting: Option<bool>,
    /// The range actuator is moving.
    pub range_shifting: Option<bool>,
    /// Main shift position, −1 … 1 (0 = neutral).
    pub main_position: Option<f64>,
    /// Split position, −1 (low) … 1 (high).
    pub split_position: Option<f64>,
    /// Range position, −1 (low) … 1 (high).
    pub range_position: Option<f64>,
}

/// GW_CSB_CMD: solenoid duty and sliding-dog enable.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CsbCmd {
    /// 0 = exhaust, 100 = load.
    pub duty_pct: f64,
    /// 0 off, 1 on, 2 error, 3 n/a.
    pub dog_enable: u8,
    /// 0 none, 1 not moving, 2 moving.
    pub sync_mode: u8,
    /// 0 idle, 1 waiting, 2 loading, 3 exhausting, 4 dog enabled, 5 done, 6 aborted.
    pub sync_phase: u8,
}

impl CsbCmd {
    /// Exhaust, dog enable off.
    pub const SAFE: CsbCmd = CsbCmd {
        duty_pct: 0.0,
        dog_enable: 0,
        sync_mode: 0,
        sync_phase: 6,
    };

    /// Is this the safe command (exhaust and enable off)?
    pub fn is_safe(&self) -> bool {
        self.duty_pct == 0.0 && self.dog_enable == 0
    }
}

/// GW_SYNC_STATUS: estimated chamber pressure, mismatch speed, current t_sync.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SyncStatus {
    /// Observer estimate of the chamber pressure (kPa, absolute).
    pub est_chamber_kpa: Option<f64>,
    /// Mismatch speed with the requested gear's ratios (rad/s) (None in neutral).
    pub mismatch_rad_s: Option<f64>,
    /// The moving sub-algorithm's current t_sync (ms).
    pub sync_time_ms: Option<f64>,
}

/// A decoded contract message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Msg {
    /// EEC1 (engine).
    Eec1(Eec1),
    /// CCVS1 (vehicle speed).
    Ccvs1(Ccvs1),
    /// TC1 (shift console).
    Tc1(Tc1),
    /// ETC1 (gateway, vehicle bus).
    Etc1(Etc1),
    /// ETC2 (gateway, vehicle bus).
    Etc2(Etc2),
    /// GBX_SENSORS (I/O unit).
    Sensors(GbxSensors),
    /// GBX_STATUS (I/O unit).
    Status(GbxStatus),
    /// GW_CSB_CMD (gateway, gearbox bus).
    Cmd(CsbCmd),
    /// GW_SYNC_STATUS (gateway, gearbox bus).
    SyncStatus(SyncStatus),
}

/// Which contract message a frame is (without decoding or protection checks), and the bus the
/// contract puts it on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// EEC1.
    Eec1,
    /// CCVS1.
    Ccvs1,
    /// TC1.
    Tc1,
    /// ETC1.
    Etc1,
    /// ETC2.
    Etc2,
    /// GBX_SENSORS.
    Sensors,
    /// GBX_STATUS.
    Status,
    /// GW_CSB_CMD.
    Cmd,
    /// GW_SYNC_STATUS.
    SyncStatus,
}

impl Kind {
    /// On the gearbox bus (GBX_*, GW_*), else the vehicle bus (contract tables).
    pub fn on_gearbox_bus(self) -> bool {
        matches!(
            self,
            Kind::Sensors | Kind::Status | Kind::Cmd | Kind::SyncStatus
        )
    }
    /// Sent by the gateway (GW_CSB_CMD, GW_SYNC_STATUS, ETC1, ETC2).
    pub fn is_gateways(self) -> bool {
        matches!(self, Kind::Cmd | Kind::SyncStatus | Kind::Etc1 | Kind::Etc2)
    }
}

#[derive(Debug, Clone, Copy)]
struct Ids {
    eec1: MsgId,
    ccvs1: MsgId,
    tc1: MsgId,
    etc1: MsgId,
    etc2: MsgId,
    sensors: MsgId,
    status: MsgId,
    cmd: MsgId,
    sync_status: MsgId,
}

/// Signal indices (within their message).
#[derive(Debug, Clone, Copy)]
struct Sig {
    eng_speed: usize,
    veh_speed: usize,
    rq_gear: usize,
    etc1_sip: usize,
    etc1_out: usize,
    etc1_in: usize,
    etc2_sel: usize,
    etc2_ratio: usize,
    etc2_cur: usize,
    s_in: usize,
    s_out: usize,
    s_p: usize,
    s_clutch: usize,
    st_rq: usize,
    st_cur: usize,
    st_phase: usize,
    st_split: usize,
    st_range: usize,
    st_main_pos: usize,
    st_split_pos: usize,
    st_range_pos: usize,
    c_duty: usize,
    c_enable: usize,
    c_mode: usize,
    c_phase: usize,
    ss_p: usize,
    ss_dw: usize,
    ss_t: usize,
}

/// The contract messages over a codec.
#[derive(Debug, Clone)]
pub struct Wire {
    /// The DBC-driven codec underneath (counters, replay windows, statistics).
    pub codec: Codec,
    ids: Ids,
    sig: Sig,
}

fn gear(v: Option<f64>) -> Option<i16> {
    v.map(|g| g.round() as i16)
}

fn flag(v: Option<f64>) -> Option<bool> {
    v.map(|x| x >= 0.5)
}

impl Wire {
    /// Resolve every contract message and signal; a DBC lacking one is an error naming it.
    pub fn new(codec: Codec) -> Result<Self, WireError> {
        let mut missing = Vec::new();
        let mut m = |name: &str| match codec.message_id(name) {
            Ok(id) => id,
            Err(_) => {
                missing.push(name.to_string());
                MsgId(0)
            }
        };
        let ids = Ids {
            eec1: m("EEC1"),
            ccvs1: m("CCVS1"),
            tc1: m("TC1"),
            etc1: m("ETC1"),
            etc2: m("ETC2"),
            sensors: m("GBX_SENSORS"),
            status: m("GBX_STATUS"),
            cmd: m("GW_CSB_CMD"),
            sync_status: m("GW_SYNC_STATUS"),
        };
        if !missing.is_empty() {
            return Err(WireError::MissingMessages(missing));
        }
        let mut s = |msg: &str, sig: &str| match codec.signal_ref(msg, sig) {
            Ok(r) => r.sig as usize,
            Err(_) => {
                missing.push(format!("{msg}.{sig}"));
                0
            }
        };
        let sig = Sig {
            eng_speed: s("EEC1", "EngSpeed"),
            veh_speed: s("CCVS1", "WheelBasedVehicleSpeed"),
            rq_gear: s("TC1", "TransRqedGear"),
            etc1_sip: s("ETC1", "TransShiftInProcess"),
            etc1_out: s("ETC1", "TransOutputShaftSpeed"),
            etc1_in: s("ETC1", "TransInputShaftSpeed"),
            etc2_sel: s("ETC2", "TransSelectedGear"),
            etc2_ratio: s("ETC2", "TransActualGearRatio"),
            etc2_cur: s("ETC2", "TransCurrentGear"),
            s_in: s("GBX_SENSORS", "InputShaftSpeed"),
            s_out: s("GBX_SENSORS", "OutputShaftSpeed"),
            s_p: s("GBX_SENSORS", "CsbChamberPressure"),
            s_clutch: s("GBX_SENSORS", "ClutchPosition"),
            st_rq: s("GBX_STATUS", "RequestedGear"),
            st_cur: s("GBX_STATUS", "CurrentGear"),
            st_phase: s("GBX_STATUS", "ShiftPhase"),
            st_split: s("GBX_STATUS", "SplitShifting"),
            st_range: s("GBX_STATUS", "RangeShifting"),
            st_main_pos: s("GBX_STATUS", "MainShiftPosition"),
            st_split_pos: s("GBX_STATUS", "SplitPosition"),
            st_range_pos: s("GBX_STATUS", "RangePosition"),
            c_duty: s("GW_CSB_CMD", "CsbSolenoidDuty"),
            c_enable: s("GW_CSB_CMD", "DogEnable"),
            c_mode: s("GW_CSB_CMD", "SyncMode"),
            c_phase: s("GW_CSB_CMD", "SyncPhase"),
            ss_p: s("GW_SYNC_STATUS", "EstChamberPressure"),
            ss_dw: s("GW_SYNC_STATUS", "MismatchSpeed"),
            ss_t: s("GW_SYNC_STATUS", "SyncTimeCurve"),
        };
        if !missing.is_empty() {
            return Err(WireError::MissingSignals(missing));
        }
        Ok(Self { codec, ids, sig })
    }

    /// The contract DBCs compiled into the binary.
    pub fn contract() -> Self {
        Self::new(Codec::contract()).expect("the contract DBCs define every contract message")
    }

    /// Receive a frame with counter/checksum protection and decode it. `Ok(None)`: a DBC message
    /// that is not a contract message. Errors: unknown frame, wrong length, checksum, counter.
    pub fn receive(&mut self, f: &Frame) -> Result<Option<Msg>, CodecError> {
        let ids = self.ids;
        let s = self.sig;
        let d = self.codec.receive(f)?;
        Ok(Self::typed(&ids, &s, d))
    }

    /// [`Wire::receive`] at time `now`: the codec's replay window also resynchronises on the first
    /// valid frame after a silence ([`crate::codec::CounterWindow`]). The daemons' path.
    pub fn receive_at(
        &mut self,
        now: std::time::Duration,
        f: &Frame,
    ) -> Result<Option<Msg>, CodecError> {
        let ids = self.ids;
        let s = self.sig;
        let d = self.codec.receive_at(now, f)?;
        Ok(Self::typed(&ids, &s, d))
    }

    /// The receive filter of one contract message (see [`Codec::rx_filter`]).
    pub fn rx_filter(&self, k: Kind) -> Option<crate::bus::RxFilter> {
        let i = &self.ids;
        let id = match k {
            Kind::Eec1 => i.eec1,
            Kind::Ccvs1 => i.ccvs1,
            Kind::Tc1 => i.tc1,
            Kind::Etc1 => i.etc1,
            Kind::Etc2 => i.etc2,
            Kind::Sensors => i.sensors,
            Kind::Status => i.status,
            Kind::Cmd => i.cmd,
            Kind::SyncStatus => i.sync_status,
        };
        self.codec.rx_filter(id)
    }

    /// The contract message of `f` by its identifier (pinned source addresses included), `None` for
    /// other frames. Pure: no counter state is touched.
    pub fn kind(&self, f: &Frame) -> Option<Kind> {
        let id = self.codec.lookup(f.id(), f.is_extended())?;
        let i = &self.ids;
        Some(if id == i.eec1 {
            Kind::Eec1
        } else if id == i.ccvs1 {
            Kind::Ccvs1
        } else if id == i.tc1 {
            Kind::Tc1
        } else if id == i.etc1 {
            Kind::Etc1
        } else if id == i.etc2 {
            Kind::Etc2
        } else if id == i.sensors {
            Kind::Sensors
        } else if id == i.status {
            Kind::Status
        } else if id == i.cmd {
            Kind::Cmd
        } else if id == i.sync_status {
            Kind::SyncStatus
        } else {
            return None;
        })
    }

    /// Decode without protection checks (offline tools that look at frames more than once).
    pub fn decode(&self, f: &Frame) -> Result<Option<Msg>, CodecError> {
        let d = self.codec.decode(f)?;
        Ok(Self::typed(&self.ids, &self.sig, d))
    }

    fn typed(ids: &Ids, s: &Sig, d: crate::codec::Decoded<'_>) -> Option<Msg> {
        let v = |i: usize| d.value(i);
        let id = d.id;
        Some(if id == ids.eec1 {
            Msg::Eec1(Eec1 {
                engine_rpm: v(s.eng_speed),
            })
        } else if id == ids.ccvs1 {
            Msg::Ccvs1(Ccvs1 {
                speed_kmh: v(s.veh_speed),
            })
        } else if id == ids.tc1 {
            Msg::Tc1(Tc1 {
                requested_gear: gear(v(s.rq_gear)),
            })
        } else if id == ids.etc1 {
            Msg::Etc1(Etc1 {
                shift_in_process: v(s.etc1_sip).map(|x| x as u8),
                output_rpm: v(s.etc1_out),
                input_rpm: v(s.etc1_in),
            })
        } else if id == ids.etc2 {
            Msg::Etc2(Etc2 {
                selected_gear: gear(v(s.etc2_sel)),
                actual_ratio: v(s.etc2_ratio),
                current_gear: gear(v(s.etc2_cur)),
            })
        } else if id == ids.sensors {
            Msg::Sensors(GbxSensors {
                input_rpm: v(s.s_in),
                output_rpm: v(s.s_out),
                chamber_kpa: v(s.s_p),
                clutch_pct: v(s.s_clutch),
            })
        } else if id == ids.status {
            Msg::Status(GbxStatus {
                requested_gear: gear(v(s.st_rq)),
                current_gear: gear(v(s.st_cur)),
                shift_phase: v(s.st_phase).map(|x| x as u8).filter(|&c| c != 15),
                split_shifting: flag(v(s.st_split)),
                range_shifting: flag(v(s.st_range)),
                main_position: v(s.st_main_pos),
                split_position: v(s.st_split_pos),
                range_position: v(s.st_range_pos),
            })
        } else if id == ids.cmd {
            Msg::Cmd(CsbCmd {
                duty_pct: v(s.c_duty).unwrap_or(0.0),
                dog_enable: v(s.c_enable).map(|x| x as u8).unwrap_or(3),
                sync_mode: v(s.c_mode).map(|x| x as u8).unwrap_or(0),
                sync_phase: v(s.c_phase).map(|x| x as u8).unwrap_or(0),
            })
        } else if id == ids.sync_status {
            Msg::SyncStatus(SyncStatus {
                est_chamber_kpa: v(s.ss_p),
                mismatch_rad_s: v(s.ss_dw),
                sync_time_ms: v(s.ss_t),
            })
        } else {
            return None;
        })
    }

    /// Is this frame the forwarded TC1 (by PGN, any SA)?
    pub fn is_tc1(&self, f: &Frame) -> bool {
        f.is_extended() && self.codec.lookup(f.id(), true) == Some(self.ids.tc1)
    }

    /// Encode EEC1 from source address `sa`.
    pub fn encode_eec1(&mut self, sa: u8, m: &Eec1) -> Result<Frame, CodecError> {
        self.codec
            .encode_from("EEC1", sa, &[("EngSpeed", m.engine_rpm)])
    }

    /// Encode CCVS1 from source address `sa`.
    pub fn encode_ccvs1(&mut self, sa: u8, m: &Ccvs1) -> Result<Frame, CodecError> {
        self.codec
            .encode_from("CCVS1", sa, &[("WheelBasedVehicleSpeed", m.speed_kmh)])
    }

    /// Encode TC1 from source address `sa`.
    pub fn encode_tc1(&mut self, sa: u8, m: &Tc1) -> Result<Frame, CodecError> {
        self.codec.encode_from(
            "TC1",
            sa,
            &[("TransRqedGear", m.requested_gear.map(f64::from))],
        )
    }

    /// Encode ETC1 from source address `sa`.
    pub fn encode_etc1(&mut self, sa: u8, m: &Etc1) -> Result<Frame, CodecError> {
        self.codec.encode_from(
            "ETC1",
            sa,
            &[
                ("TransShiftInProcess", m.shift_in_process.map(f64::from)),
                ("TransOutputShaftSpeed", m.output_rpm.map(clamp_speed)),
                ("TransInputShaftSpeed", m.input_rpm.map(clamp_speed)),
            ],
        )
    }

    /// Encode ETC2 from source address `sa`.
    pub fn encode_etc2(&mut self, sa: u8, m: &Etc2) -> Result<Frame, CodecError> {
        self.codec.encode_from(
            "ETC2",
            sa,
            &[
                ("TransSelectedGear", m.selected_gear.map(f64::from)),
                (
                    "TransActualGearRatio",
                    m.actual_ratio.map(|r| r.clamp(0.0, 64.255)),
                ),
                ("TransCurrentGear", m.current_gear.map(f64::from)),
            ],
        )
    }

    /// Encode GBX_SENSORS from source address `sa` (counter and checksum filled in).
    pub fn encode_sensors(&mut self, sa: u8, m: &GbxSensors) -> Result<Frame, CodecError> {
        self.codec.encode_from(
            "GBX_SENSORS",
            sa,
            &[
                ("InputShaftSpeed", m.input_rpm.map(clamp_speed)),
                ("OutputShaftSpeed", m.output_rpm.map(clamp_speed)),
                (
                    "CsbChamberPressure",
                    m.chamber_kpa.map(|p| p.clamp(0.0, 3212.75)),
                ),
                ("ClutchPosition", m.clutch_pct.map(|c| c.clamp(0.0, 100.0))),
            ],
        )
    }

    /// Encode GBX_STATUS from source address `sa` (counter and checksum filled in).
    pub fn encode_status(&mut self, sa: u8, m: &GbxStatus) -> Result<Frame, CodecError> {
        let pos = |p: Option<f64>| p.map(|x| x.clamp(-1.25, 1.25));
        self.codec.encode_from(
            "GBX_STATUS",
            sa,
            &[
                ("RequestedGear", m.requested_gear.map(f64::from)),
                ("CurrentGear", m.current_gear.map(f64::from)),
                ("ShiftPhase", Some(m.shift_phase.unwrap_or(15) as f64)),
                ("SplitShifting", m.split_shifting.map(|b| b as u8 as f64)),
                ("RangeShifting", m.range_shifting.map(|b| b as u8 as f64)),
                ("MainShiftPosition", pos(m.main_position)),
                ("SplitPosition", pos(m.split_position)),
                ("RangePosition", pos(m.range_position)),
            ],
        )
    }

    /// Encode GW_CSB_CMD from source address `sa` (counter and checksum filled in).
    pub fn encode_cmd(&mut self, sa: u8, m: &CsbCmd) -> Result<Frame, CodecError> {
        self.codec.encode_from(
            "GW_CSB_CMD",
            sa,
            &[
                ("CsbSolenoidDuty", Some(m.duty_pct.clamp(0.0, 100.0))),
                ("DogEnable", Some(m.dog_enable.min(3) as f64)),
                ("SyncMode", Some(m.sync_mode.min(3) as f64)),
                ("SyncPhase", Some(m.sync_phase.min(15) as f64)),
            ],
        )
    }

    /// Encode GW_SYNC_STATUS from source address `sa` (counter and checksum filled in).
    pub fn encode_sync_status(&mut self, sa: u8, m: &SyncStatus) -> Result<Frame, CodecError> {
        self.codec.encode_from(
            "GW_SYNC_STATUS",
            sa,
            &[
                (
                    "EstChamberPressure",
                    m.est_chamber_kpa.map(|p| p.clamp(0.0, 3212.75)),
                ),
                (
                    "MismatchSpeed",
                    m.mismatch_rad_s.map(|w| w.clamp(-256.0, 245.99)),
                ),
                (
                    "SyncTimeCurve",
                    m.sync_time_ms.map(|t| t.clamp(0.0, 64255.0)),
                ),
            ],
        )
    }
}

/// Largest valid 16-bit 0.125 rpm value (0xFAFF).
const MAX_SPEED_RPM: f64 = 8031.875;

fn clamp_speed(rpm: f64) -> f64 {
    if rpm.is_finite() {
        rpm.clamp(0.0, MAX_SPEED_RPM)
    } else {
        0.0
    }
}

/// One contract frame of a bench session (GBX_SENSORS, GBX_STATUS, GW_CSB_CMD) with its time, in
/// physical units already quantised to the wire resolution: what the plant's bench generator
/// produces and the diagnosis reads as a recording.
#[derive(Debug, Clone, PartialEq)]
pub enum BenchFrame {
    /// GBX_SENSORS.
    Sensors {
        /// Sample time (s).
        t_s: f64,
        /// Input shaft speed (rpm).
        input_rpm: f64,
        /// Output shaft speed (rpm).
        output_rpm: f64,
        /// None: no sensor fitted (0xFFFF on the wire).
        pressure_kpa: Option<f64>,
        /// Clutch position (%) (0 engaged … 100 open).
        clutch_pct: f64,
    },
    /// GBX_STATUS (neutral, split position).
    Status {
        /// Frame time (s).
        t_s: f64,
        /// High split (even gears) instead of low.
        split_high: bool,
    },
    /// GW_CSB_CMD.
    Cmd {
        /// Frame time (s).
        t_s: f64,
        /// Commanded duty (%) (100 = load).
        duty_pct: f64,
    },
}

impl BenchFrame {
    /// Time of the frame (s).
    pub fn t_s(&self) -> f64 {
        match self {
            BenchFrame::Sensors { t_s, .. }
            | BenchFrame::Status { t_s, .. }
            | BenchFrame::Cmd { t_s, .. } => *t_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensors_round_trip_and_contract_example() {
        let mut w = Wire::contract();
        // Contract example frame: (…) vcan1 0CFF1080#A00F0000E01F00A5
        let f = Frame::new_extended(
            0x0CFF1080,
            &[0xA0, 0x0F, 0x00, 0x00, 0xE0, 0x1F, 0x00, 0xA5],
        )
        .unwrap();
        match w.decode(&f).unwrap() {
            Some(Msg::Sensors(s)) => {
                assert_eq!(s.input_rpm, Some(500.0)); // 0x0FA0 · 0.125
                assert_eq!(s.output_rpm, Some(0.0));
                assert_eq!(s.chamber_kpa, Some(408.0)); // 0x1FE0 · 0.05
                assert_eq!(s.clutch_pct, Some(0.0));
            }
            other => panic!("{other:?}"),
        }
        let m = GbxSensors {
            input_rpm: Some(1234.5),
            output_rpm: Some(321.25),
            chamber_kpa: None,
            clutch_pct: Some(100.0),
        };
        let f = w.encode_sensors(0x80, &m).unwrap();
        assert_eq!(f.id(), 0x0CFF1080);
        let mut rx = Wire::contract();
        assert_eq!(rx.receive(&f).unwrap(), Some(Msg::Sensors(m)));
        // The same frame again repeats its counter: dropped.
        assert!(rx.receive(&f).is_err());
    }

    #[test]
    fn command_and_gear_offsets() {
        let mut w = Wire::contract();
        let f = w
            .encode_cmd(
                0x03,
                &CsbCmd {
                    duty_pct: 100.0,
                    dog_enable: 1,
                    sync_mode: 2,
                    sync_phase: 2,
                },
            )
            .unwrap();
        assert_eq!(f.id(), 0x0CFF2003);
        assert_eq!(f.data()[0], 250); // 100 % / 0.4
                                      // DogEnable 1 at bits 8-9, SyncMode 2 at 10-11, SyncPhase 2 at 12-15.
        assert_eq!(f.data()[1], 0b0010_1001, "{f:?}");
        let f = w
            .encode_tc1(
                0x05,
                &Tc1 {
                    requested_gear: Some(3),
                },
            )
            .unwrap();
        assert_eq!(f.data()[2], 128); // 3 + 125
        assert!(w.is_tc1(&f));
        assert_eq!(
            w.decode(&f).unwrap(),
            Some(Msg::Tc1(Tc1 {
                requested_gear: Some(3)
            }))
        );
    }
}
