//! Re-injecting a candump log onto buses with the recorded timing scaled by a speed factor
//! (`dogsync replay LOG --to IFACE`). Timing comes from [`dogsync_can::schedule::Schedule`]: every
//! frame is due at an offset from one start instant, so per-frame sleep overshoot never adds up.
//! The clock is a trait ([`Clock`]): tokio in the CLI, a virtual clock with injected oversleep in
//! tests. Buses are any [`Bus`] (SocketCAN, in-memory, candump file).

use super::{MapProblem, ReplayError};
use dogsync_can::bus::Bus;
use dogsync_can::candump::Record;
use dogsync_can::schedule::Schedule;
use std::future::Future;
use std::time::Duration;

/// Where frames go: recorded interface → target index (`--map rec=live`), everything else to the
/// default target (`--to`).
#[derive(Debug, Clone, PartialEq)]
pub struct Routing {
    /// Live target names; index 0 is the default (`--to`).
    pub targets: Vec<String>,
    /// (recorded interface, target index).
    pub map: Vec<(String, usize)>,
}

impl Routing {
    /// Build from `--to` and `--map rec=live` entries.
    pub fn new(to: &str, maps: &[String]) -> Result<Routing, ReplayError> {
        let mut r = Routing {
            targets: vec![to.to_string()],
            map: Vec::new(),
        };
        for m in maps {
            let (rec, live) = m
                .split_once('=')
                .filter(|(a, b)| !a.is_empty() && !b.is_empty())
                .ok_or_else(|| ReplayError::BadMap {
                    arg: m.clone(),
                    why: MapProblem::Form,
                })?;
            if r.map.iter().any(|(x, _)| x == rec) {
                return Err(ReplayError::BadMap {
                    arg: m.clone(),
                    why: MapProblem::Twice(rec.to_string()),
                });
            }
            let i = match r.targets.iter().position(|t| t == live) {
                Some(i) => i,
                None => {
                    r.targets.push(live.to_string());
                    r.targets.len() - 1
                }
            };
            r.map.push((rec.to_string(), i));
        }
        Ok(r)
    }

    /// Target index for a frame recorded on `iface`.
    pub fn route(&self, iface: &str) -> usize {
        self.map
            .iter()
            .find(|(r, _)| r == iface)
            .map_or(0, |&(_, i)| i)
    }
}

/// Time since the playback start, and sleeping until an offset from it.
pub trait Clock {
    /// Time since the playback start.
    fn now(&self) -> Duration;
    /// Wait until `offset` after the playback start.
    fn sleep_until(&mut self, offset: Duration) -> impl Future<Output = ()> + Send;
}

/// The real clock: tokio's monotonic timer, anchored when created.
pub struct TokioClock {
    start: tokio::time::Instant,
}

impl TokioClock {
    /// A clock anchored now.
    pub fn start() -> TokioClock {
        TokioClock {
            start: tokio::time::Instant::now(),
        }
    }
}

impl Clock for TokioClock {
    fn now(&self) -> Duration {
        self.start.elapsed()
    }
    /// tokio's timer has 1 ms granularity: sleep on it to within 2 ms of the deadline, then finish
    /// with a thread sleep (nanosleep, tens of µs late). Blocking the thread for < 2 ms is fine in
    /// the replay's single-purpose runtime.
    fn sleep_until(&mut self, offset: Duration) -> impl Future<Output = ()> + Send {
        let deadline = self.start + offset;
        async move {
            let coarse = deadline.checked_sub(Duration::from_millis(2));
            if let Some(c) = coarse.filter(|c| *c > tokio::time::Instant::now()) {
                tokio::time::sleep_until(c).await;
            }
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            if !left.is_zero() {
                std::thread::sleep(left);
            }
        }
    }
}

/// Lateness statistics (time the send returned − due time), 1 µs histogram up to 100 ms.
#[derive(Debug, Clone)]
pub struct Lateness {
    hist: Vec<u32>,
    over: u64,
    n: u64,
    sum_us: f64,
    max: Duration,
}

const HIST_US: usize = 100_000;

impl Default for Lateness {
    fn default() -> Self {
        Lateness {
            hist: vec![0; HIST_US],
            over: 0,
            n: 0,
            sum_us: 0.0,
            max: Duration::ZERO,
        }
    }
}

impl Lateness {
    /// Count one send `late` after its due time.
    pub fn add(&mut self, late: Duration) {
        let us = late.as_micros();
        if (us as usize) < HIST_US {
            self.hist[us as usize] += 1;
        } else {
            self.over += 1;
        }
        self.n += 1;
        self.sum_us += late.as_secs_f64() * 1e6;
        self.max = self.max.max(late);
    }
    /// Sends counted.
    pub fn count(&self) -> u64 {
        self.n
    }
    /// Mean lateness (µs; 0 when none).
    pub fn mean_us(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum_us / self.n as f64
        }
    }
    /// Largest lateness (µs).
    pub fn max_us(&self) -> f64 {
        self.max.as_secs_f64() * 1e6
    }
    /// Quantile q (0…1) in µs (1 µs resolution; ≥ 100 ms reported as the maximum).
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let want = ((q * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut acc = 0u64;
        for (us, &c) in self.hist.iter().enumerate() {
            acc += c as u64;
            if acc >= want {
                return us as f64;
            }
        }
        self.max_us()
    }
}

/// What a playback did.
#[derive(Debug, Clone, Default)]
pub struct PlayStats {
    /// Frames sent per target (index as in [`Routing::targets`]).
    pub sent: Vec<u64>,
    /// Passes over the log played.
    pub passes: u64,
    /// Frames without a timestamp (screen form without `-t`): sent together with the previous one.
    pub untimed: u64,
    /// Recorded time covered, summed over passes (s).
    pub log_span_s: f64,
    /// Offset at which the last frame was due.
    pub last_due: Duration,
    /// Clock reading after the last send.
    pub finished: Duration,
    /// How late the sends returned.
    pub lateness: Lateness,
}

impl PlayStats {
    /// Frames sent to all targets.
    pub fn frames(&self) -> u64 {
        self.sent.iter().sum()
    }
}

/// Play one pass of `records` onto `targets` (routed by `routing`), timed by `schedule` on
/// `clock`. Call [`Schedule::next_pass`] between passes. `stop` is polled before each frame.
pub async fn play_pass<I, B, C>(
    records: I,
    targets: &mut [B],
    routing: &Routing,
    schedule: &mut Schedule,
    clock: &mut C,
    stats: &mut PlayStats,
    stop: &dyn Fn() -> bool,
) -> Result<(), ReplayError>
where
    I: Iterator<Item = Result<Record, ReplayError>>,
    B: Bus,
    C: Clock,
{
    stats.sent.resize(targets.len(), 0);
    let mut first: Option<f64> = None;
    let mut last_t = 0.0f64;
    let mut due = stats.last_due;
    // Route cache: the last recorded interface name and its target.
    let mut cache: Option<(dogsync_can::candump::IfName, usize)> = None;
    for rec in records {
        if stop() {
            break;
        }
        let rec = rec?;
        match rec.t {
            Some(t) => {
                let t = t.as_secs_f64();
                first.get_or_insert(t);
                last_t = last_t.max(t);
                due = schedule.due(t);
            }
            None => stats.untimed += 1,
        }
        let ti = match cache {
            Some((name, i)) if name == rec.iface => i,
            _ => {
                let i = routing.route(rec.iface.as_str());
                cache = Some((rec.iface, i));
                i
            }
        };
        clock.sleep_until(due).await;
        let target = &mut targets[ti];
        target
            .send(&rec.frame)
            .await
            .map_err(|source| ReplayError::Send {
                target: routing.targets[ti].clone(),
                frame: stats.frames() + 1,
                source,
            })?;
        // Measured when the send returned: the frame left (and a recorder stamped it) between the
        // due time and now, so the lateness bounds how late it really went out.
        stats.lateness.add(clock.now().saturating_sub(due));
        stats.sent[ti] += 1;
    }
    stats.passes += 1;
    if let Some(f) = first {
        stats.log_span_s += last_t - f;
    }
    stats.last_due = due;
    stats.finished = clock.now();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_base::rng::Rng;
    use dogsync_can::bus::{BusError, Received, VirtualBus};
    use dogsync_can::candump::{Form, IfName};
    use dogsync_can::frame::Frame;

    /// A virtual clock: sleeping to an offset wakes up late by a random 0…`jitter` (an OS that
    /// oversleeps).
    struct VirtualClock {
        now: Duration,
        rng: Rng,
        jitter: Duration,
    }
    impl Clock for VirtualClock {
        fn now(&self) -> Duration {
            self.now
        }
        fn sleep_until(&mut self, offset: Duration) -> impl Future<Output = ()> + Send {
            if offset > self.now {
                self.now = offset + self.jitter.mul_f64(self.rng.uniform());
            }
            std::future::ready(())
        }
    }

    /// A bus that keeps the identifiers it was sent.
    struct Sink {
        name: String,
        got: Vec<u32>,
    }
    impl Bus for Sink {
        async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
            self.got.push(frame.id());
            Ok(())
        }
        async fn recv(&mut self) -> Result<Received, BusError> {
            std::future::pending().await
        }
        fn name(&self) -> &str {
            &self.name
        }
    }

    fn rec(t_us: u64, iface: &str, id: u32) -> Result<Record, ReplayError> {
        Ok(Record {
            t: Some(Duration::from_micros(t_us)),
            iface: IfName::new(iface).unwrap(),
            frame: Frame::new_extended(id, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            form: Form::Log,
        })
    }

    fn block<F: Future>(f: F) -> F::Output {
        tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap()
            .block_on(f)
    }

    #[test]
    fn routing_maps_recorded_interfaces_and_defaults_to_to() {
        let r = Routing::new("can0", &["vcan1=can1".into(), "vcan2=can0".into()]).unwrap();
        assert_eq!(r.targets, vec!["can0", "can1"]);
        assert_eq!(r.route("vcan1"), 1);
        assert_eq!(r.route("vcan2"), 0);
        assert_eq!(r.route("vcan0"), 0);
        assert!(Routing::new("can0", &["vcan1".into()]).is_err());
        assert!(Routing::new("can0", &["=can1".into()]).is_err());
        assert!(Routing::new("can0", &["a=b".into(), "a=c".into()]).is_err());
    }

    /// A long synthetic log (10 ms frames for one simulated hour at speed 2) on a clock that
    /// oversleeps up to 2 ms every time: the end lands within one oversleep of the log span / 2,
    /// whereas accumulating sleeps would be ~180 000 × 1 ms = 180 s late.
    #[test]
    fn long_log_on_an_oversleeping_clock_does_not_drift() {
        let n = 360_000u64;
        let t0 = 1_702_468_800_000_000u64;
        let records = (0..n).map(|k| rec(t0 + k * 10_000, "vcan1", 0x0CFF1080));
        let routing = Routing::new("vcan0", &[]).unwrap();
        let mut targets = [Sink {
            name: "vcan0".into(),
            got: Vec::new(),
        }];
        let mut sched = Schedule::new(2.0).unwrap();
        let mut clock = VirtualClock {
            now: Duration::ZERO,
            rng: Rng::new(7),
            jitter: Duration::from_millis(2),
        };
        let mut st = PlayStats::default();
        block(play_pass(
            records,
            &mut targets,
            &routing,
            &mut sched,
            &mut clock,
            &mut st,
            &|| false,
        ))
        .unwrap();
        assert_eq!(st.frames(), n);
        let want = (n - 1) as f64 * 0.01 / 2.0;
        let got = st.finished.as_secs_f64();
        assert!(
            got >= want && got <= want + 0.002,
            "finished {got} s, want {want} s"
        );
        // Each frame late by at most one oversleep, on average about half of it.
        assert!(
            st.lateness.max_us() <= 2000.0 + 1.0,
            "{}",
            st.lateness.max_us()
        );
        let mean = st.lateness.mean_us();
        assert!((mean - 1000.0).abs() < 50.0, "mean lateness {mean} µs");
        assert!((st.log_span_s - (n - 1) as f64 * 0.01).abs() < 1e-3);
    }

    #[test]
    fn map_routes_frames_and_loop_repeats_them_in_order() {
        let log = |p: u64| {
            (0..6u64).map(move |k| {
                let iface = if k % 2 == 0 { "vcan0" } else { "vcan1" };
                rec(1_000_000 + p + k * 1000, iface, 0x100 + k as u32)
            })
        };
        let routing = Routing::new("live0", &["vcan1=live1".into()]).unwrap();
        let mut targets = [
            Sink {
                name: "live0".into(),
                got: Vec::new(),
            },
            Sink {
                name: "live1".into(),
                got: Vec::new(),
            },
        ];
        let mut sched = Schedule::new(1.0).unwrap();
        let mut clock = VirtualClock {
            now: Duration::ZERO,
            rng: Rng::new(1),
            jitter: Duration::ZERO,
        };
        let mut st = PlayStats::default();
        for pass in 0..3 {
            block(play_pass(
                log(pass * 777),
                &mut targets,
                &routing,
                &mut sched,
                &mut clock,
                &mut st,
                &|| false,
            ))
            .unwrap();
            sched.next_pass();
        }
        assert_eq!(st.passes, 3);
        assert_eq!(st.sent, vec![9, 9]);
        let ids0: Vec<u32> = targets[0].got.clone();
        let ids1: Vec<u32> = targets[1].got.clone();
        assert_eq!(ids0, [0x100, 0x102, 0x104].repeat(3));
        assert_eq!(ids1, [0x101, 0x103, 0x105].repeat(3));
        // Three passes of 5 ms, each following the previous by one mean gap (1 ms): the last
        // frame is due at 2 × 6 ms + 5 ms.
        assert_eq!(st.last_due, Duration::from_millis(17));
    }

    #[test]
    fn plays_onto_an_in_memory_bus_with_real_timing() {
        block(async {
            let bus = VirtualBus::new("vcan0", 1024);
            let mut listener = bus.endpoint();
            let mut targets = [bus.endpoint()];
            let routing = Routing::new("vcan0", &[]).unwrap();
            let n = 200u64;
            let records = (0..n).map(|k| rec(5_000_000 + k * 1000, "can0", 0x0CFF2003));
            let mut sched = Schedule::new(4.0).unwrap();
            let mut clock = TokioClock::start();
            let mut st = PlayStats::default();
            play_pass(
                records,
                &mut targets,
                &routing,
                &mut sched,
                &mut clock,
                &mut st,
                &|| false,
            )
            .await
            .unwrap();
            let mut got = 0;
            while let Some(r) = listener.try_recv().unwrap() {
                assert_eq!(r.frame.id(), 0x0CFF2003);
                got += 1;
            }
            assert_eq!(got, n);
            // 199 ms of log at 4x: never early.
            assert!(st.finished.as_secs_f64() >= 0.199 / 4.0);
        });
    }

    #[test]
    fn a_bad_map_names_the_argument_and_the_problem() {
        let e = Routing::new("vcan0", &["vcan1".into()]).unwrap_err();
        assert!(
            matches!(&e, ReplayError::BadMap { arg, why: MapProblem::Form } if arg == "vcan1"),
            "{e:?}"
        );
        assert_eq!(e.to_string(), "--map vcan1: expected rec_iface=live_iface");
        let e = Routing::new("vcan0", &["can0=vcan0".into(), "can0=vcan1".into()]).unwrap_err();
        assert!(
            matches!(&e, ReplayError::BadMap { why: MapProblem::Twice(rec), .. } if rec == "can0"),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            "--map can0=vcan1: recorded interface can0 is mapped twice"
        );
    }
}
