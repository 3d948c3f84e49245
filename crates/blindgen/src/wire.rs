//! Frame encoder written from the wire contract (can-interface.md), not from the project's codec:
//! 29-bit ids, Intel signals, TSC1-style counter and checksum, candump `-l` lines.

/// GBX_SENSORS (PGN 0xFF10, SA 0x80).
pub const ID_SENSORS: u32 = 0x0CFF_1080;
/// GBX_STATUS (PGN 0xFF11, SA 0x80).
pub const ID_STATUS: u32 = 0x0CFF_1180;
/// GW_CSB_CMD (PGN 0xFF20, SA 0x03).
pub const ID_CMD: u32 = 0x0CFF_2003;
/// GW_SYNC_STATUS (PGN 0xFF21, SA 0x03).
pub const ID_SYNC: u32 = 0x18FF_2103;
/// TC1 (PGN 256, SA 0x05 to 0x03).
pub const ID_TC1: u32 = 0x0C01_0305;
/// EEC1 (PGN 61444, SA 0x00).
pub const ID_EEC1: u32 = 0x0CF0_0400;

/// One frame on a bus at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Log time (s) from the log epoch.
    pub t: f64,
    /// 0 = vehicle bus (vcan0), 1 = gearbox bus (vcan1).
    pub bus: u8,
    /// 29-bit CAN identifier.
    pub id: u32,
    /// The eight data bytes.
    pub data: [u8; 8],
}

/// Raw unsigned field value from a physical value: round(x / scale − offset / scale), clamped.
fn raw(x: f64, scale: f64, offset: f64, max: u32) -> u32 {
    let r = ((x - offset) / scale).round();
    if r.is_nan() || r < 0.0 {
        0
    } else if r > max as f64 {
        max
    } else {
        r as u32
    }
}

fn put16(d: &mut [u8; 8], byte: usize, v: u32) {
    d[byte] = (v & 0xFF) as u8;
    d[byte + 1] = ((v >> 8) & 0xFF) as u8;
}

/// Checksum of the contract: s = b0 + … + b6 + counter + the four id bytes; ((s>>6)&3 + (s>>3) + s) & 7.
pub fn checksum(id: u32, d: &[u8; 8], counter: u8) -> u8 {
    let mut s: u32 = d[..7].iter().map(|&b| b as u32).sum();
    s += counter as u32;
    s += id.to_le_bytes().iter().map(|&b| b as u32).sum::<u32>();
    ((((s >> 6) & 3) + (s >> 3) + s) & 7) as u8
}

fn seal(id: u32, mut d: [u8; 8], counter: u8) -> [u8; 8] {
    let c = counter & 0x0F;
    d[7] = c;
    let ck = checksum(id, &d, c);
    d[7] = c | (ck << 4);
    d
}

/// GBX_SENSORS: speeds (rpm), pressure [kPa abs] or None (0xFFFF), clutch (%).
pub fn sensors(
    in_rpm: f64,
    out_rpm: f64,
    p_kpa: Option<f64>,
    clutch_pct: f64,
    counter: u8,
) -> [u8; 8] {
    let mut d = [0u8; 8];
    put16(&mut d, 0, raw(in_rpm, 0.125, 0.0, 0xFAFF));
    put16(&mut d, 2, raw(out_rpm, 0.125, 0.0, 0xFAFF));
    put16(
        &mut d,
        4,
        p_kpa.map_or(0xFFFF, |p| raw(p, 0.05, 0.0, 0xFAFF)),
    );
    d[6] = raw(clutch_pct, 0.4, 0.0, 250) as u8;
    seal(ID_SENSORS, d, counter)
}

/// Sequencer status of the I/O unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// Gear being shifted to (0 = neutral).
    pub requested_gear: i32,
    /// Gear engaged (0 = neutral).
    pub current_gear: i32,
    /// ShiftPhase code 0…8 (15 = not available).
    pub phase: u8,
    /// Main shift position, −1 … 1 (0 = neutral).
    pub main_pos: f64,
    /// Split position, −1 (low) … 1 (high).
    pub split_pos: f64,
    /// Range position, −1 (low) … 1 (high).
    pub range_pos: f64,
}

/// GBX_STATUS.
pub fn status(s: &Status, counter: u8) -> [u8; 8] {
    let mut d = [0u8; 8];
    d[0] = raw(s.requested_gear as f64, 1.0, -125.0, 250) as u8;
    d[1] = raw(s.current_gear as f64, 1.0, -125.0, 250) as u8;
    d[2] = s.phase & 0x0F; // split / range not shifting: 0
    d[3] = raw(s.main_pos, 0.01, -1.25, 250) as u8;
    d[4] = raw(s.split_pos, 0.01, -1.25, 250) as u8;
    d[5] = raw(s.range_pos, 0.01, -1.25, 250) as u8;
    d[6] = 0xFF;
    seal(ID_STATUS, d, counter)
}

/// GW_CSB_CMD: duty (%), dog enable, sync mode, sync phase.
pub fn command(duty_pct: f64, dog: bool, mode: u8, phase: u8, counter: u8) -> [u8; 8] {
    let mut d = [0xFFu8; 8];
    d[0] = raw(duty_pct, 0.4, 0.0, 250) as u8;
    d[1] = (dog as u8) | ((mode & 3) << 2) | ((phase & 0x0F) << 4);
    seal(ID_CMD, d, counter)
}

/// GW_SYNC_STATUS: estimated pressure (kPa), mismatch (rad/s); no sync-time curve (0xFFFF).
pub fn sync_status(p_est_kpa: f64, dw_rad_s: f64) -> [u8; 8] {
    let mut d = [0xFFu8; 8];
    put16(&mut d, 0, raw(p_est_kpa, 0.05, 0.0, 0xFAFF));
    put16(&mut d, 2, raw(dw_rad_s, 1.0 / 128.0, -256.0, 0xFAFF));
    d
}

/// TC1: requested gear (0 = neutral).
pub fn tc1(gear: i32) -> [u8; 8] {
    let mut d = [0xFFu8; 8];
    d[2] = raw(gear as f64, 1.0, -125.0, 250) as u8;
    d
}

/// EEC1: engine speed (rpm).
pub fn eec1(rpm: f64) -> [u8; 8] {
    let mut d = [0xFFu8; 8];
    put16(&mut d, 3, raw(rpm, 0.125, 0.0, 0xFAFF));
    d
}

/// candump `-l` text of the frames (time-ordered by the caller), epoch added to the log times.
pub fn candump(frames: &[Frame], epoch_s: u64) -> String {
    use std::fmt::Write;
    let mut s = String::with_capacity(frames.len() * 46);
    for f in frames {
        let us_total = (f.t * 1e6).round().max(0.0) as u64;
        let sec = epoch_s + us_total / 1_000_000;
        let us = us_total % 1_000_000;
        let _ = write!(s, "({sec}.{us:06}) vcan{} {:08X}#", f.bus, f.id);
        for b in f.data {
            let _ = write!(s, "{b:02X}");
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn matches_contract_examples() {
        // frames of the contract's own recordings: GW_CSB_CMD idle, GBX_SENSORS at rest
        assert_eq!(
            command(0.0, false, 0, 0, 0),
            [0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x60]
        );
        let d = sensors(0.0, 0.0, Some(103.85), 100.0, 0);
        assert_eq!(d, [0, 0, 0, 0, 0x1D, 0x08, 0xFA, 0x30]);
        let st = Status {
            requested_gear: 0,
            current_gear: 0,
            phase: 3,
            main_pos: 0.0,
            split_pos: -1.0,
            range_pos: -1.0,
        };
        assert_eq!(
            status(&st, 0),
            [0x7D, 0x7D, 0x03, 0x7D, 0x19, 0x19, 0xFF, 0x00]
        );
        assert_eq!(sensors(0.0, 0.0, None, 0.0, 1)[4..6], [0xFF, 0xFF]);
    }
    #[test]
    fn candump_line_form() {
        let f = Frame {
            t: 0.01,
            bus: 1,
            id: ID_SENSORS,
            data: [0xA0, 0x0F, 0, 0, 0xE0, 0x1F, 0, 0xA5],
        };
        assert_eq!(
            candump(&[f], 1702468800),
            "(1702468800.010000) vcan1 0CFF1080#A00F0000E01F00A5\n"
        );
    }
}
