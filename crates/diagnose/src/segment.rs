//! Segmentation of a recording into modelled stretches, and the phase of every sample.
//!
//! Modelled: main gearbox in neutral with the clutch fully open (ClutchPosition 100 %), from a steady state
//! through brake pulses and coast-down (bench), or a synchronization up to face contact (dog moving +
//! t1 − t0). Clutch-closed stretches drive the input side and are not modelled.

use super::Recording;
use serde::Serialize;

/// A modelled stretch: samples `i0..i1` of the recording.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Segment {
    /// First sample.
    pub i0: usize,
    /// One past the last sample.
    pub i1: usize,
}

impl Segment {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.i1 - self.i0
    }
    /// Whether the segment has no samples.
    pub fn is_empty(&self) -> bool {
        self.i1 <= self.i0
    }
}

/// Phase of a sample, for locating misfits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// First 50 ms after the command switched to load.
    LoadOnset,
    /// Rest of a load command.
    Load,
    /// First 50 ms after the command switched to exhaust.
    ExhaustOnset,
    /// 50 ms … 0.6 s after the switch to exhaust.
    ExhaustTail,
    /// Coast-down, countershaft above the speed split.
    CoastHighSpeed,
    /// Coast-down below the speed split.
    CoastLowSpeed,
    /// Input shaft (nearly) at rest.
    Standstill,
}

impl Phase {
    /// The phase as reports name it (`load onset`, `coast-down at high speed`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Phase::LoadOnset => "load onset",
            Phase::Load => "load",
            Phase::ExhaustOnset => "exhaust onset",
            Phase::ExhaustTail => "exhaust tail",
            Phase::CoastHighSpeed => "coast-down at high speed",
            Phase::CoastLowSpeed => "coast-down at low speed",
            Phase::Standstill => "standstill",
        }
    }
}

/// Samples skipped after the clutch reports fully open (release transient).
const SKIP_AFTER_OPEN: usize = 3;
/// Shortest modelled stretch.
const MIN_LEN: usize = 50;
/// Shortest modelled synchronization (closed-loop recordings: clutch open to face contact).
const MIN_LEN_SYNC: usize = 15;
/// Sensor frame period: the shift phase of a sample is the one of the previous GBX_STATUS frame.
const PERIOD_S: f64 = 0.01;
/// Kept standstill after the input shaft stopped.
const STANDSTILL_KEEP_S: f64 = 0.5;
/// Input shaft speed regarded as standstill (rad/s).
pub const STANDSTILL_RAD_S: f64 = 1.0;
/// Shift phase "dog moving" in GBX_STATUS; a synchronization is modelled up to face contact after it.
const PHASE_DOG_MOVING: u8 = 5;

fn modelled(rec: &Recording, i: usize) -> bool {
    if rec.clutch_pct[i] < 99.5 {
        return false;
    }
    match &rec.status {
        Some(st) => {
            let (gear, phase) = st[i];
            // in neutral (current gear 0) and not yet past face contact
            gear == 0 && !(6..=8).contains(&phase)
        }
        None => true,
    }
}

/// Modelled stretches of the recording, in time order. `t_fly_s` is the dog's free-fly time t1 − t0.
pub fn segments(rec: &Recording, t_fly_s: f64) -> Vec<Segment> {
    let n = rec.len();
    // A recording of synchronizations (the sequencer reports waiting for / moving the dog): the clutch
    // position of 100 % is the end of the release and the synchronizer may load at once, so nothing is
    // skipped; short stretches (an upshift's synchronization) are kept.
    let sync = rec
        .status
        .as_ref()
        .is_some_and(|st| st.iter().any(|s| s.1 == 4 || s.1 == PHASE_DOG_MOVING));
    let (skip, min_len) = if sync {
        (0, MIN_LEN_SYNC)
    } else {
        (SKIP_AFTER_OPEN, MIN_LEN)
    };
    let mut out = Vec::new();
    let mut i = 0;
    while i < n {
        if !modelled(rec, i) {
            i += 1;
            continue;
        }
        let start = i;
        let mut end = i;
        let mut still_since: Option<f64> = None;
        let mut dog_since: Option<f64> = None;
        while end < n && modelled(rec, end) {
            if rec.w_is[end] < STANDSTILL_RAD_S {
                let s = *still_since.get_or_insert(rec.t[end]);
                if rec.t[end] - s > STANDSTILL_KEEP_S {
                    break;
                }
            } else {
                still_since = None;
            }
            if let Some(st) = &rec.status {
                if st[end].1 == PHASE_DOG_MOVING {
                    // the dog started up to two frame periods before the first sample that reports it
                    // (status frame period, status sent after the sensors): stop that much earlier so
                    // that no sample after face contact is modelled
                    let s = *dog_since.get_or_insert(rec.t[end]);
                    if rec.t[end] - s >= t_fly_s - 2.0 * PERIOD_S {
                        break;
                    }
                }
            }
            end += 1;
        }
        // skip the rest of a long standstill
        let mut next = end;
        while next < n && modelled(rec, next) && rec.w_is[next] < STANDSTILL_RAD_S {
            next += 1;
        }
        let i0 = start + skip;
        if end > i0 && end - i0 >= min_len {
            // a stretch that starts at rest with nothing happening carries no information
            let moving = (i0..end).any(|k| rec.w_is[k] > 5.0 * STANDSTILL_RAD_S);
            if moving {
                out.push(Segment { i0, i1: end });
            }
        }
        i = next.max(end + 1);
    }
    out
}

/// Phase of every sample (for all samples of the recording). `w_split` splits coast-downs into high and
/// low speed (input shaft speed, rad/s).
pub fn phases(rec: &Recording, w_split: f64) -> Vec<Phase> {
    let mut out = Vec::with_capacity(rec.len());
    let mut k = 0usize; // index of the command in force
    for i in 0..rec.len() {
        let t = rec.t[i];
        while k + 1 < rec.cmd.len() && rec.cmd[k + 1].0 <= t {
            k += 1;
        }
        let (tc, d) = rec.cmd[k];
        let since = t - tc;
        let prev = if k > 0 { rec.cmd[k - 1].1 } else { 0.0 };
        let ph = if d > 0.0 {
            if since < 0.05 {
                Phase::LoadOnset
            } else {
                Phase::Load
            }
        } else if prev > 0.0 && since < 0.05 {
            Phase::ExhaustOnset
        } else if prev > 0.0 && since < 0.6 {
            Phase::ExhaustTail
        } else if rec.w_is[i] < STANDSTILL_RAD_S {
            Phase::Standstill
        } else if rec.w_is[i] > w_split {
            Phase::CoastHighSpeed
        } else {
            Phase::CoastLowSpeed
        };
        out.push(ph);
    }
    out
}

/// Per sample: the commanded duty in force and the time since the last load command ended (∞ before any).
pub fn duty_context(rec: &Recording) -> Vec<(f64, f64)> {
    let mut k = 0usize;
    let mut last_load_end = f64::NEG_INFINITY;
    rec.t
        .iter()
        .map(|&t| {
            while k + 1 < rec.cmd.len() && rec.cmd[k + 1].0 <= t {
                k += 1;
                if rec.cmd[k].1 == 0.0 && rec.cmd[k - 1].1 > 0.0 {
                    last_load_end = rec.cmd[k].0;
                }
            }
            (rec.cmd[k].1, t - last_load_end)
        })
        .collect()
}

/// Alternate segments into (training, held-out) index lists: every second one is held out.
pub fn split_train_heldout(n: usize) -> (Vec<usize>, Vec<usize>) {
    let train = (0..n).filter(|k| k % 2 == 0).collect();
    let held = (0..n).filter(|k| k % 2 == 1).collect();
    (train, held)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(clutch: &[f64], w: &[f64]) -> Recording {
        let n = clutch.len();
        Recording {
            t: (0..n).map(|i| i as f64 * 0.01).collect(),
            w_is: w.to_vec(),
            w_os: vec![0.0; n],
            p: None,
            clutch_pct: clutch.to_vec(),
            cmd: vec![(f64::NEG_INFINITY, 0.0)],
            split_high: None,
            status: None,
            t0_abs: 0.0,
        }
    }

    #[test]
    fn open_clutch_stretches_become_segments_and_standstill_is_trimmed() {
        // 100 closed, 200 open moving, 50 closed, 300 open of which the last 250 at rest
        let mut c = vec![0.0; 100];
        c.extend(vec![100.0; 200]);
        c.extend(vec![0.0; 50]);
        c.extend(vec![100.0; 300]);
        let mut w = vec![100.0; 350];
        w.extend(vec![100.0; 50]);
        w.extend(vec![0.0; 250]);
        let r = rec(&c, &w);
        let s = segments(&r, 0.1);
        assert_eq!(s.len(), 2, "{s:?}");
        assert_eq!(s[0], Segment { i0: 103, i1: 300 });
        assert_eq!(s[1].i0, 353);
        // standstill kept for 0.5 s (≈ 51 samples) after the stop at 400
        assert!((450..=453).contains(&s[1].i1), "{:?}", s[1]);
    }

    #[test]
    fn synchronization_is_modelled_up_to_face_contact() {
        // in gear (clutch open, gear 5) → neutral → dog moving at 1.0 s → engaged at 1.3 s
        let n = 200;
        let mut r = rec(&vec![100.0; n], &vec![150.0; n]);
        r.status = Some(
            (0..n)
                .map(|i| match i {
                    0..=19 => (5, 1),
                    20..=99 => (0, 4),
                    100..=129 => (0, 5),
                    _ => (5, 6),
                })
                .collect(),
        );
        let s = segments(&r, 0.1);
        assert_eq!(s.len(), 1, "{s:?}");
        // a synchronization recording: starts as soon as the clutch is open in neutral (no release skip),
        // ends t1 − t0 − 2 frame periods = 80 ms after the first sample reporting the dog moving
        assert_eq!(s[0].i0, 20);
        assert_eq!(s[0].i1, 108);
    }

    #[test]
    fn phases_follow_the_command() {
        let mut r = rec(&[100.0; 100], &[200.0; 100]);
        r.cmd = vec![(f64::NEG_INFINITY, 0.0), (0.2, 1.0), (0.5, 0.0)];
        let ph = phases(&r, 150.0);
        assert_eq!(ph[10], Phase::CoastHighSpeed);
        assert_eq!(ph[22], Phase::LoadOnset);
        assert_eq!(ph[30], Phase::Load);
        assert_eq!(ph[52], Phase::ExhaustOnset);
        assert_eq!(ph[80], Phase::ExhaustTail);
    }
}
