//! The daemon loops' clock: core time since the loop started, in whole microseconds, and the
//! wall-clock stamp a recording gives it (tokio clock: exact under paused test time).

use std::time::Duration;

use tokio::time::Instant;

use dogsync_can::bus::now_since_epoch;

/// The loop's clock: core time since the start (whole microseconds) and the recording stamp.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Clock {
    start: Instant,
    anchor: Duration,
}

impl Clock {
    pub fn start() -> Clock {
        let e = now_since_epoch();
        Clock {
            start: Instant::now(),
            anchor: Duration::from_micros(e.as_micros() as u64),
        }
    }
    /// The instant the loop started (tokio clock).
    pub fn started(&self) -> Instant {
        self.start
    }
    /// Time since the start, truncated to whole microseconds (the resolution of candump logs).
    pub fn now(&self) -> Duration {
        Duration::from_micros(self.start.elapsed().as_micros() as u64)
    }
    /// The recording time of `now()`: wall clock at the start + `now()`.
    pub fn stamp(&self) -> Duration {
        self.anchor + self.now()
    }
    /// The recording time of an earlier `now()` reading.
    pub(crate) fn stamp_at(&self, now: Duration) -> Duration {
        self.anchor + now
    }
}
