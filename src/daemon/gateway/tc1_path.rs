//! The TC1 fast path's thin shell: a dedicated std thread that reads the vehicle bus's TC1 frames
//! on a blocking socket and writes the forwarded copy on the gearbox bus at once, so that TC1's
//! frame-in → frame-out latency is that of a plain read→write loop, not the tokio loop's wake-up.
//!
//! The decision is `Tc1Forwarder` (pure); this module only moves frames:
//! - the ports ([`Tc1Port`]): on SocketCAN ([`SocketCanPort`]) a vehicle-bus raw socket with a
//!   kernel filter for TC1's PGN (any SA; the SA check stays in the forwarder) and a read timeout
//!   of `POLL`, and a transmit-only gearbox-bus socket; [`MemoryPort`] does the same over the
//!   in-memory bus (tests);
//! - the counters: the forwarder's shared atomics, added by the main loop to the core's;
//! - the recording (`--record`): the received TC1 (vehicle interface) and its forwarded copy
//!   (gearbox interface) into the same candump writer, stamped with the loop's clock;
//! - failures: a failing socket is reported to the main loop (`Tc1Event::Failed`: the core
//!   commands the safe state as for any bus failure) and reopened every `REOPEN_INTERVAL`
//!   (`Tc1Event::Reopened`);
//! - stopping: the thread checks its stop flag at least every `POLL` (the read timeout), so
//!   `Tc1Path::stop` returns well within the SIGTERM budget.
//!
//! Real time only: the thread reads the loop's `Clock` from outside the runtime, which is not
//! the virtual clock of a paused tokio test.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use tokio::sync::mpsc;

use dogsync_can::bus::{from_can_frame_bytes, recvmsg_can, to_socketcan, BusError, MemoryBus};
use dogsync_can::frame::Frame;
use dogsync_can::health::QueueDrops;
use dogsync_can::logfmt::LogRecorder;

use crate::daemon::clock::Clock;
use crate::daemon::gateway::settings::REOPEN_INTERVAL;
use crate::daemon::gateway::tc1_forward::{bump, Tc1Counters, Tc1Drop, Tc1Filter, Tc1Forwarder};
use crate::daemon::side::Side;
use crate::daemon::DaemonError;

/// Longest wait of one read: how often the thread checks its stop flag.
pub(crate) const POLL: Duration = Duration::from_millis(10);

/// One blocking endpoint of the fast path.
pub trait Tc1Port: Send {
    /// Wait up to `timeout` for the next frame; `Ok(None)` when none came.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError>;
    /// Send one frame.
    fn send(&mut self, frame: &Frame) -> Result<(), BusError>;
}

/// Opens the fast path's port for one side: the vehicle side receives the [`Tc1Filter`] frames,
/// the gearbox side only sends. Called at the start and again to reopen a failed port.
pub type PortOpener = Box<dyn FnMut(Side, Tc1Filter) -> Result<Box<dyn Tc1Port>, BusError> + Send>;

/// What the thread tells the main loop.
#[derive(Debug)]
pub(crate) enum Tc1Event {
    /// The port of `side` failed: the bus counts as failed until [`Tc1Event::Reopened`].
    Failed { side: Side, error: BusError },
    /// The port of `side` works again.
    Reopened { side: Side, attempts: u64 },
}

/// A running fast path.
pub(crate) struct Tc1Path {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
    events: mpsc::UnboundedReceiver<Tc1Event>,
    counters: Arc<Tc1Counters>,
    ended: bool,
}

/// Interface names (for the recording) and the recording.
pub(crate) struct Tc1Record {
    pub writer: Arc<Mutex<LogRecorder>>,
    pub vehicle: String,
    pub gearbox: String,
}

impl Tc1Path {
    /// Open both ports (an error here is a start-up error, like the main loop's sockets) and
    /// start the thread.
    pub fn spawn(
        forwarder: Tc1Forwarder,
        mut open: PortOpener,
        clock: Clock,
        record: Option<Tc1Record>,
    ) -> Result<Tc1Path, DaemonError> {
        let filter = forwarder.filter();
        let mut start = |side: Side| {
            open(side, filter).map_err(|e| DaemonError::Bus {
                iface: format!("{} bus (TC1 fast path)", side.name()),
                source: e,
            })
        };
        let rx = start(Side::Vehicle)?;
        let tx = start(Side::Gearbox)?;
        let stop = Arc::new(AtomicBool::new(false));
        let (etx, events) = mpsc::unbounded_channel();
        let counters = forwarder.counters().clone();
        let t = Thread {
            fw: forwarder,
            open,
            ports: [Some(rx), Some(tx)],
            attempts: [0, 0],
            last_try: std::time::Instant::now(),
            stop: stop.clone(),
            events: etx,
            clock,
            record,
        };
        let handle = std::thread::Builder::new()
            .name("tc1-fast-path".into())
            .spawn(move || t.run())
            .map_err(DaemonError::Thread)?;
        Ok(Tc1Path {
            stop,
            handle: Some(handle),
            events,
            counters,
            ended: false,
        })
    }

    /// The fast path's counters.
    pub fn counters(&self) -> &Arc<Tc1Counters> {
        &self.counters
    }

    /// The next event; cancel-safe. If the thread ended unexpectedly, one final
    /// [`Tc1Event::Failed`] for the vehicle side, then never again.
    pub(crate) async fn next_event(&mut self) -> Tc1Event {
        match self.events.recv().await {
            Some(e) => e,
            None if !self.ended => {
                self.ended = true;
                Tc1Event::Failed {
                    side: Side::Vehicle,
                    error: BusError::Closed("the TC1 fast path thread ended".into()),
                }
            }
            None => std::future::pending().await,
        }
    }

    /// Stop the thread and wait for it (at most about [`POLL`]).
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            if h.join().is_err() {
                tracing::error!("The TC1 fast path thread panicked.");
            }
        }
    }
}

impl Drop for Tc1Path {
    fn drop(&mut self) {
        self.stop();
    }
}

struct Thread {
    fw: Tc1Forwarder,
    open: PortOpener,
    /// Vehicle (receive) and gearbox (send) ports; `None` while failed.
    ports: [Option<Box<dyn Tc1Port>>; 2],
    attempts: [u64; 2],
    /// The last reopen attempt or failure (reopen every [`REOPEN_INTERVAL`] after it).
    last_try: std::time::Instant,
    stop: Arc<AtomicBool>,
    events: mpsc::UnboundedSender<Tc1Event>,
    clock: Clock,
    record: Option<Tc1Record>,
}

const SIDES: [Side; 2] = [Side::Vehicle, Side::Gearbox];

impl Thread {
    fn run(mut self) {
        while !self.stop.load(Ordering::Acquire) {
            if self.ports.iter().any(Option::is_none) && self.last_try.elapsed() >= REOPEN_INTERVAL
            {
                self.last_try = std::time::Instant::now();
                self.reopen();
            }
            let Some(rx) = self.ports[0].as_mut() else {
                std::thread::sleep(POLL.min(REOPEN_INTERVAL));
                continue;
            };
            match rx.recv(POLL) {
                Ok(None) => {}
                Ok(Some(f)) => self.on_frame(&f),
                Err(BusError::Overrun { lost, .. }) => {
                    let c = self.fw.counters();
                    c.rx_overrun.fetch_add(lost, Ordering::Relaxed);
                }
                Err(BusError::QueueOverflow { iface, lost }) => {
                    let c = self.fw.counters();
                    if c.rx_queue_overflow.fetch_add(lost, Ordering::Relaxed) == 0 {
                        tracing::warn!(iface = %iface, lost, "The kernel dropped received TC1 frames: the fast path's socket receive queue was full (the thread stalled); further drops are counted in the statistics (rx_queue_overflow).");
                    }
                }
                Err(e) => self.fail(Side::Vehicle, e),
            }
        }
    }

    fn on_frame(&mut self, f: &Frame) {
        let now = self.clock.now();
        let t_rx = self.clock.stamp_at(now);
        let out = match self.fw.forward(now, f) {
            Ok(g) => g,
            Err(Tc1Drop::NotTc1 { .. }) => return, // not ours: the main loop's socket has it
            Err(_) => return self.record(&[(t_rx, Side::Vehicle, f)]),
        };
        let c = self.fw.counters().clone();
        match self.ports[1].as_mut().map(|tx| tx.send(&out)) {
            Some(Ok(())) if self.record.is_some() => {
                let t_tx = self.clock.stamp();
                self.record(&[(t_rx, Side::Vehicle, f), (t_tx, Side::Gearbox, &out)]);
            }
            Some(Ok(())) => {}
            Some(Err(e)) => {
                bump(&c.tx_send_failed);
                self.record(&[(t_rx, Side::Vehicle, f)]);
                self.fail(Side::Gearbox, e);
            }
            None => {
                bump(&c.tx_send_failed);
                self.record(&[(t_rx, Side::Vehicle, f)]);
            }
        }
    }

    fn record(&self, frames: &[(Duration, Side, &Frame)]) {
        let Some(r) = &self.record else { return };
        let ok = match r.writer.lock() {
            Ok(mut w) => frames.iter().all(|(t, side, f)| {
                let iface = match side {
                    Side::Vehicle => &r.vehicle,
                    Side::Gearbox => &r.gearbox,
                };
                w.write(*t, iface, f).is_ok()
            }),
            Err(_) => false,
        };
        if !ok {
            bump(&self.fw.counters().record_write_errors);
        }
    }

    fn fail(&mut self, side: Side, error: BusError) {
        self.ports[side as usize] = None;
        self.attempts[side as usize] = 0;
        self.last_try = std::time::Instant::now();
        let _ = self.events.send(Tc1Event::Failed { side, error });
    }

    fn reopen(&mut self) {
        let filter = self.fw.filter();
        for side in SIDES {
            let i = side as usize;
            if self.ports[i].is_some() {
                continue;
            }
            self.attempts[i] += 1;
            if let Ok(p) = (self.open)(side, filter) {
                self.ports[i] = Some(p);
                let attempts = self.attempts[i];
                let _ = self.events.send(Tc1Event::Reopened { side, attempts });
            }
        }
    }
}

// ---------------------------------------------------------------- ports

/// A blocking SocketCAN raw socket (`socketcan::CanSocket`): the C loop's syscalls. The receiver
/// reads with `recvmsg` to learn the kernel's receive-queue drop count (SO_RXQ_OVFL), reported as
/// [`BusError::QueueOverflow`] before the frame it came with (which the next `recv` returns).
pub struct SocketCanPort {
    sock: socketcan::CanSocket,
    name: String,
    drops: QueueDrops,
    /// The frame read with a drop report, returned by the next `recv`.
    pending: Option<Frame>,
}

impl SocketCanPort {
    fn io(iface: &str) -> impl Fn(std::io::Error) -> BusError + '_ {
        move |source| BusError::Io {
            iface: iface.to_string(),
            source,
        }
    }

    /// The vehicle side: only `filter`'s frames (kernel filter), no error frames (the main loop's
    /// vehicle socket receives them), reads time out after `POLL`, kernel receive-queue drops
    /// reported.
    pub fn open_receiver(iface: &str, filter: Tc1Filter) -> Result<SocketCanPort, BusError> {
        use socketcan::{CanFilter, Socket, SocketOptions};
        use std::os::fd::AsRawFd;
        let sock = socketcan::CanSocket::open(iface).map_err(Self::io(iface))?;
        let (id, mask) = filter.socketcan();
        sock.set_filters(&[CanFilter::new(id, mask)])
            .map_err(Self::io(iface))?;
        sock.set_error_filter_drop_all().map_err(Self::io(iface))?;
        sock.set_read_timeout(POLL).map_err(Self::io(iface))?;
        // a kernel without it (before 2.6.33) still forwards; its drops go uncounted
        let _ = dogsync_can::bus::enable_queue_drop_reports(sock.as_raw_fd());
        Ok(SocketCanPort {
            sock,
            name: iface.to_string(),
            drops: QueueDrops::new(),
            pending: None,
        })
    }

    /// The gearbox side: transmit only (receives nothing).
    pub fn open_sender(iface: &str) -> Result<SocketCanPort, BusError> {
        use socketcan::{Socket, SocketOptions};
        let sock = socketcan::CanSocket::open(iface).map_err(Self::io(iface))?;
        sock.set_filter_drop_all().map_err(Self::io(iface))?;
        sock.set_error_filter_drop_all().map_err(Self::io(iface))?;
        Ok(SocketCanPort {
            sock,
            name: iface.to_string(),
            drops: QueueDrops::new(),
            pending: None,
        })
    }
}

impl Tc1Port for SocketCanPort {
    fn recv(&mut self, _timeout: Duration) -> Result<Option<Frame>, BusError> {
        use std::io::ErrorKind;
        use std::os::fd::AsRawFd;
        if let Some(f) = self.pending.take() {
            return Ok(Some(f));
        }
        let mut buf = [0u8; dogsync_can::bus::CAN_MTU];
        match recvmsg_can(self.sock.as_raw_fd(), &mut buf) {
            Ok((n, _, drops)) => {
                let f = from_can_frame_bytes(&buf[..n]).map_err(|reason| BusError::Frame {
                    bus: self.name.clone(),
                    reason,
                })?;
                let lost = drops.map_or(0, |d| self.drops.update(d));
                if lost > 0 {
                    self.pending = Some(f);
                    return Err(BusError::QueueOverflow {
                        iface: self.name.clone(),
                        lost,
                    });
                }
                Ok(Some(f))
            }
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(Self::io(&self.name)(e)),
        }
    }

    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        use socketcan::Socket;
        let f = to_socketcan(frame).map_err(|reason| BusError::Frame {
            bus: self.name.clone(),
            reason,
        })?;
        self.sock.write_frame(&f).map_err(Self::io(&self.name))
    }
}

/// A port over an in-memory bus endpoint (tests, machines without CAN): receives only `filter`'s
/// frames (as the kernel filter would), polling the endpoint every 200 µs up to the timeout.
pub struct MemoryPort {
    bus: MemoryBus,
    filter: Option<Tc1Filter>,
}

impl MemoryPort {
    /// The vehicle side: receives `filter`'s frames.
    pub fn receiver(bus: MemoryBus, filter: Tc1Filter) -> MemoryPort {
        MemoryPort {
            bus,
            filter: Some(filter),
        }
    }
    /// The gearbox side: receives nothing.
    pub fn sender(bus: MemoryBus) -> MemoryPort {
        MemoryPort { bus, filter: None }
    }
}

impl Tc1Port for MemoryPort {
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError> {
        let Some(filter) = self.filter else {
            std::thread::sleep(timeout);
            return Ok(None);
        };
        let until = std::time::Instant::now() + timeout;
        loop {
            match self.bus.try_recv() {
                Ok(Some(r)) if filter.matches(&r.frame) => return Ok(Some(r.frame)),
                Ok(Some(_)) => continue,
                Ok(None) if std::time::Instant::now() >= until => return Ok(None),
                Ok(None) => std::thread::sleep(Duration::from_micros(200)),
                Err(e) => return Err(e),
            }
        }
    }

    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.bus.send_now(frame);
        Ok(())
    }
}
