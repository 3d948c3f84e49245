//! Drift-free playback timing (used by `dogsync replay --to` and `can::bus::CandumpBus`): every frame
//! is due at an offset from one absolute start instant, `(t_log − t_first) / speed`, never at
//! "previous send + gap", so sleeping late once does not delay the rest of the log (the python-can
//! player's accumulated-sleep drift). Pure: the caller owns the clock.
//! The one scheduler of the project.

use std::time::Duration;

/// When each logged frame is due, relative to the playback start.
#[derive(Debug, Clone)]
pub struct Schedule {
    speed: f64,
    /// Log time of the first frame of the current pass.
    first_log_s: Option<f64>,
    /// Offset of the current pass's start.
    base: Duration,
    /// Largest offset handed out (offsets never go backwards, even if the log's clock does).
    last: Duration,
    /// Frames in the current pass.
    frames: u64,
}

impl Schedule {
    /// `speed` > 0: 2.0 plays twice as fast as recorded.
    pub fn new(speed: f64) -> Option<Self> {
        (speed.is_finite() && speed > 0.0).then_some(Self {
            speed,
            first_log_s: None,
            base: Duration::ZERO,
            last: Duration::ZERO,
            frames: 0,
        })
    }

    /// Offset from the playback start at which a frame logged at `t_log_s` is due.
    pub fn due(&mut self, t_log_s: f64) -> Duration {
        let t0 = *self.first_log_s.get_or_insert(t_log_s);
        let rel = ((t_log_s - t0) / self.speed).max(0.0);
        let off = self.base + Duration::from_secs_f64(if rel.is_finite() { rel } else { 0.0 });
        self.frames += 1;
        if off > self.last {
            self.last = off;
        }
        self.last
    }

    /// Start another pass of the log (`--loop`): it begins one mean frame interval after the last
    /// frame of this pass, so the pass boundary looks like the rest of the log.
    pub fn next_pass(&mut self) {
        let span = self.last.saturating_sub(self.base);
        let gap = if self.frames > 1 {
            span / (self.frames - 1) as u32
        } else {
            Duration::from_millis(10)
        };
        self.base = self.last + gap;
        self.last = self.base;
        self.first_log_s = None;
        self.frames = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_scale_with_speed_from_the_first_frame() {
        let mut s = Schedule::new(2.0).unwrap();
        assert_eq!(s.due(1000.0), Duration::ZERO);
        assert_eq!(s.due(1000.010), Duration::from_micros(5000));
        assert_eq!(s.due(1001.0), Duration::from_millis(500));
        assert!(Schedule::new(0.0).is_none());
        assert!(Schedule::new(f64::NAN).is_none());
    }

    #[test]
    fn a_million_frames_do_not_drift() {
        // 10 ms apart for 10 000 s: the last frame is due at exactly 9999.99 s (no accumulated error
        // beyond float rounding of the absolute log time).
        let mut s = Schedule::new(1.0).unwrap();
        let mut last = Duration::ZERO;
        for k in 0..1_000_000u64 {
            last = s.due(1_702_468_800.0 + k as f64 * 0.01);
        }
        let want = 9999.99;
        assert!((last.as_secs_f64() - want).abs() < 1e-5, "{last:?}");
    }

    #[test]
    fn clock_steps_backwards_never_reorder() {
        let mut s = Schedule::new(1.0).unwrap();
        s.due(10.0);
        let a = s.due(10.5);
        let b = s.due(10.2);
        assert_eq!(a, b);
    }

    #[test]
    fn loop_passes_follow_each_other() {
        let mut s = Schedule::new(1.0).unwrap();
        for k in 0..11 {
            s.due(5.0 + k as f64 * 0.1);
        }
        s.next_pass();
        // pass 1 spans 1.0 s with 10 gaps of 0.1 s: pass 2 starts at 1.1 s.
        let d = s.due(5.0);
        assert!((d.as_secs_f64() - 1.1).abs() < 1e-9, "{d:?}");
        let d = s.due(5.5);
        assert!((d.as_secs_f64() - 1.6).abs() < 1e-9, "{d:?}");
    }
}
