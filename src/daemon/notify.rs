//! systemd readiness and watchdog notifications (sd_notify). Without `NOTIFY_SOCKET` (not started by
//! systemd) every call is a no-op. Pings are rate-limited to half the unit's `WatchdogSec`.

use dogsync_base::error::Chain;
use std::time::{Duration, Instant};

/// READY / WATCHDOG / STOPPING / RELOADING notifications for one daemon.
#[derive(Debug)]
pub struct Notifier {
    /// Ping interval (half of WATCHDOG_USEC) when systemd asked for a watchdog.
    interval: Option<Duration>,
    last_ping: Option<Instant>,
    enabled: bool,
}

impl Notifier {
    /// Read NOTIFY_SOCKET / WATCHDOG_USEC from the environment (left in place for child processes).
    pub fn from_env() -> Self {
        let mut usec = 0u64;
        let wd = sd_notify::watchdog_enabled(false, &mut usec);
        Self {
            interval: (wd && usec > 0).then(|| Duration::from_micros(usec / 2)),
            last_ping: None,
            enabled: std::env::var_os("NOTIFY_SOCKET").is_some(),
        }
    }

    /// The watchdog ping interval, if systemd runs a watchdog for us.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.interval
    }

    fn send(&self, state: &[sd_notify::NotifyState]) {
        if self.enabled {
            if let Err(e) = sd_notify::notify(false, state) {
                tracing::warn!(error = %Chain(&e), "Could not notify systemd.");
            }
        }
    }

    /// The daemon is up (buses open, address claimed).
    pub(crate) fn ready(&self, status: &str) {
        self.send(&[
            sd_notify::NotifyState::Ready,
            sd_notify::NotifyState::Status(status),
        ]);
    }

    /// Called every cycle; pings the watchdog when due. Only a live cycle loop keeps the unit alive.
    pub fn cycle(&mut self, now: Instant) {
        let Some(iv) = self.interval else { return };
        if self.last_ping.is_none_or(|t| now.duration_since(t) >= iv) {
            self.last_ping = Some(now);
            self.send(&[sd_notify::NotifyState::Watchdog]);
        }
    }

    /// Tell systemd a status line (`STATUS=`).
    pub fn status(&self, status: &str) {
        self.send(&[sd_notify::NotifyState::Status(status)]);
    }

    /// Tell systemd the configuration is being reloaded (`RELOADING=1`).
    pub fn reloading(&self) {
        self.send(&[sd_notify::NotifyState::Reloading]);
    }

    /// Tell systemd the daemon is stopping (`STOPPING=1`).
    pub fn stopping(&self) {
        self.send(&[sd_notify::NotifyState::Stopping]);
    }
}
