//! The async `Bus` trait (send a frame / receive a frame with its timestamp) and its three
//! implementations: SocketCAN (a raw socket read with `recvmsg`, in tokio's reactor), in-memory (tokio broadcast channel,
//! many endpoints on one virtual bus), and candump files (replay with recorded timing / record).
//! [`Recorder`] wraps any bus and writes everything it sends and receives to a candump file.
//!
//! This is the I/O shell around the pure codec; nothing here decodes.

use super::candump::{self, CandumpError, ReadOptions, Reader};
use super::frame::{Frame, FrameError};
use super::health::QueueDrops;
use super::logfmt::LogRecorder;
use super::schedule::Schedule;
use std::future::Future;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Bus errors.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// Opening, reading or writing a CAN interface failed.
    #[error("CAN interface {iface}")]
    Io {
        /// The interface name.
        iface: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The bus has ended: the log is exhausted or every sender is gone (the bus name).
    #[error("bus {0} is closed (end of log or all senders gone)")]
    Closed(String),
    /// An in-memory receiver fell behind its bus and lost frames.
    #[error("bus {bus}: receiver fell behind and lost {lost} frames")]
    Overrun {
        /// The bus name.
        bus: String,
        /// Frames lost.
        lost: u64,
    },
    /// The kernel dropped frames at the socket's full receive queue (SO_RXQ_OVFL); the next
    /// `recv` returns the frame read with this report.
    #[error("CAN interface {iface}: the kernel dropped {lost} received frames (socket receive queue full)")]
    QueueOverflow {
        /// The interface name.
        iface: String,
        /// Frames the kernel dropped.
        lost: u64,
    },
    /// The bus cannot do what was asked (e.g. filters on a log).
    #[error("bus {bus}: {what} is not supported")]
    Unsupported {
        /// The bus name.
        bus: String,
        /// What was asked.
        what: String,
    },
    /// A frame that the socket cannot carry, or read bytes that are no frame.
    #[error("bus {bus}: {reason} is not supported")]
    Frame {
        /// The bus name.
        bus: String,
        /// What the frame conversion refused.
        reason: ConvertError,
    },
    /// Reading or writing a candump log failed.
    #[error("bus {bus}")]
    Candump {
        /// The bus name.
        bus: String,
        /// The log's error.
        source: CandumpError,
    },
}

/// A received frame with its timestamp (time since the UNIX epoch; for replayed logs, the
/// recorded time).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    /// The frame.
    pub frame: Frame,
    /// Receive time since the UNIX epoch (for a replayed log: the recorded time).
    pub t: Duration,
}

/// One CAN bus endpoint. `recv` futures are cancel-safe (no frame is lost when a `select!`
/// drops them), so a loop may `select!` between `recv` and a timer.
pub trait Bus: Send {
    /// Queue one frame for transmission.
    fn send(&mut self, frame: &Frame) -> impl Future<Output = Result<(), BusError>> + Send;
    /// Wait for the next frame.
    fn recv(&mut self) -> impl Future<Output = Result<Received, BusError>> + Send;
    /// The interface name (for logs and recordings).
    fn name(&self) -> &str;
    /// Ask the bus to deliver only the 29-bit data frames that pass one of `filters` (error
    /// frames are not affected). A hint that saves work: SocketCAN drops the others in the
    /// kernel; buses that cannot filter deliver everything (the default), and the reader must
    /// still judge every frame it gets. An empty list delivers everything.
    fn set_rx_filters(&mut self, filters: &[RxFilter]) -> Result<(), BusError> {
        let _ = filters;
        Ok(())
    }
}

/// A receive filter over 29-bit identifiers: a data frame passes when `id & mask == self.id & mask`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RxFilter {
    /// The identifier bits to match.
    pub id: u32,
    /// Which bits of the identifier must match.
    pub mask: u32,
}

impl RxFilter {
    /// Whether an extended data frame with identifier `id` passes.
    pub fn passes(&self, id: u32) -> bool {
        (id ^ self.id) & self.mask & 0x1FFF_FFFF == 0
    }
}

/// Wall-clock time since the UNIX epoch.
pub fn now_since_epoch() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or(Duration::ZERO)
}

// ---------------------------------------------------------------- in-memory

/// A virtual bus: every frame sent by one endpoint reaches every other endpoint (not the sender,
/// like SocketCAN without `recv_own_msgs`). Cloning gives another handle to the same bus.
#[derive(Clone)]
pub struct VirtualBus {
    tx: tokio::sync::broadcast::Sender<(u64, Received)>,
    next: Arc<AtomicU64>,
    name: Arc<str>,
}

impl VirtualBus {
    /// A bus named `name` buffering up to `capacity` frames per slow receiver.
    pub fn new(name: &str, capacity: usize) -> VirtualBus {
        let (tx, _) = tokio::sync::broadcast::channel(capacity.max(1));
        VirtualBus {
            tx,
            next: Arc::new(AtomicU64::new(0)),
            name: name.into(),
        }
    }
    /// A new endpoint; it receives frames sent after this call.
    pub fn endpoint(&self) -> MemoryBus {
        MemoryBus {
            id: self.next.fetch_add(1, Ordering::Relaxed),
            tx: self.tx.clone(),
            rx: self.tx.subscribe(),
            name: self.name.to_string(),
        }
    }
}

/// An endpoint of a [`VirtualBus`].
pub struct MemoryBus {
    id: u64,
    tx: tokio::sync::broadcast::Sender<(u64, Received)>,
    rx: tokio::sync::broadcast::Receiver<(u64, Received)>,
    name: String,
}

impl MemoryBus {
    /// Non-blocking receive: `Ok(None)` when nothing is queued.
    pub fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        use tokio::sync::broadcast::error::TryRecvError;
        loop {
            match self.rx.try_recv() {
                Ok((from, r)) if from != self.id => return Ok(Some(r)),
                Ok(_) => continue,
                Err(TryRecvError::Empty) => return Ok(None),
                Err(TryRecvError::Closed) => return Err(BusError::Closed(self.name.clone())),
                Err(TryRecvError::Lagged(n)) => {
                    return Err(BusError::Overrun {
                        bus: self.name.clone(),
                        lost: n,
                    })
                }
            }
        }
    }
}

impl MemoryBus {
    /// Send without a runtime (the in-memory bus never waits): for blocking callers.
    pub fn send_now(&mut self, frame: &Frame) {
        let r = Received {
            frame: *frame,
            t: now_since_epoch(),
        };
        // Our own receiver keeps the channel open, so this cannot fail.
        let _ = self.tx.send((self.id, r));
    }
}

impl Bus for MemoryBus {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.send_now(frame);
        Ok(())
    }

    async fn recv(&mut self) -> Result<Received, BusError> {
        use tokio::sync::broadcast::error::RecvError;
        loop {
            match self.rx.recv().await {
                Ok((from, r)) if from != self.id => return Ok(r),
                Ok(_) => continue,
                Err(RecvError::Closed) => return Err(BusError::Closed(self.name.clone())),
                Err(RecvError::Lagged(n)) => {
                    return Err(BusError::Overrun {
                        bus: self.name.clone(),
                        lost: n,
                    })
                }
            }
        }
    }

    fn name(&self) -> &str {
        &self.name
    }
}

// ---------------------------------------------------------------- candump file

/// Replay pacing: a [`Schedule`] (offsets from one start instant, computed from the log's own
/// timestamps, so the error does not accumulate over long logs) anchored at the first frame.
#[derive(Debug, Clone)]
struct Pacing {
    schedule: Schedule,
    start: Option<tokio::time::Instant>,
}

/// A candump file as a bus: `replay` reads frames (optionally with the recorded timing),
/// `record` writes every sent frame in `candump -l` form.
pub struct CandumpBus {
    name: String,
    reader: Option<Reader<std::io::BufReader<std::fs::File>>>,
    iface: Option<String>,
    pacing: Option<Pacing>,
    pending: Option<Received>,
    writer: Option<LogRecorder>,
}

impl CandumpBus {
    /// Read `path`. `speed`: `Some(x)` releases frames with the recorded timing scaled by x
    /// (2.0 = twice as fast), `None` as fast as possible. `iface`: only frames recorded on it.
    pub fn replay(
        path: &Path,
        speed: Option<f64>,
        iface: Option<&str>,
        opts: ReadOptions,
    ) -> Result<CandumpBus, BusError> {
        let name = path.display().to_string();
        if let Some(s) = speed {
            if !(s.is_finite() && s > 0.0) {
                return Err(BusError::Unsupported {
                    bus: name,
                    what: format!("replay speed {s} (must be > 0)"),
                });
            }
        }
        let reader = candump::open(path, opts).map_err(|source| BusError::Candump {
            bus: name.clone(),
            source,
        })?;
        Ok(CandumpBus {
            name,
            reader: Some(reader),
            iface: iface.map(str::to_string),
            pacing: speed.and_then(Schedule::new).map(|schedule| Pacing {
                schedule,
                start: None,
            }),
            pending: None,
            writer: None,
        })
    }

    /// Write every sent frame to `path` as interface `iface`, rotating at `max_bytes`.
    /// `recv` on a record-only bus waits forever (a silent bus).
    pub fn record(
        path: &Path,
        iface: &str,
        max_bytes: Option<u64>,
    ) -> Result<CandumpBus, BusError> {
        let writer = LogRecorder::create(path, max_bytes).map_err(|source| BusError::Io {
            iface: path.display().to_string(),
            source,
        })?;
        Ok(CandumpBus {
            name: iface.to_string(),
            reader: None,
            iface: None,
            pacing: None,
            pending: None,
            writer: Some(writer),
        })
    }

    /// Reader statistics (lines, records, skipped), if replaying.
    pub fn read_stats(&self) -> Option<candump::ReadStats> {
        self.reader.as_ref().map(|r| r.stats())
    }

    fn next_record(&mut self) -> Result<Received, BusError> {
        let reader = self
            .reader
            .as_mut()
            .ok_or_else(|| BusError::Closed(self.name.clone()))?;
        loop {
            match reader.next() {
                None => return Err(BusError::Closed(self.name.clone())),
                Some(Err(source)) => {
                    return Err(BusError::Candump {
                        bus: self.name.clone(),
                        source,
                    })
                }
                Some(Ok(rec)) => {
                    if let Some(want) = &self.iface {
                        if rec.iface.as_str() != want {
                            continue;
                        }
                    }
                    return Ok(Received {
                        frame: rec.frame,
                        t: rec.t.unwrap_or_else(now_since_epoch),
                    });
                }
            }
        }
    }
}

impl Bus for CandumpBus {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        match self.writer.as_mut() {
            Some(w) => w
                .write(now_since_epoch(), &self.name, frame)
                .map_err(|source| BusError::Io {
                    iface: self.name.clone(),
                    source,
                }),
            None => Err(BusError::Unsupported {
                bus: self.name.clone(),
                what: "sending on a replayed log".into(),
            }),
        }
    }

    async fn recv(&mut self) -> Result<Received, BusError> {
        if self.reader.is_none() {
            std::future::pending::<()>().await;
        }
        let r = match self.pending {
            Some(r) => r,
            None => {
                let r = self.next_record()?;
                self.pending = Some(r);
                r
            }
        };
        if let Some(p) = self.pacing.as_mut() {
            let start = *p.start.get_or_insert_with(tokio::time::Instant::now);
            // `due` is called again after a cancelled sleep: harmless, it is monotonic and the
            // same log time gives the same offset.
            let off = p.schedule.due(r.t.as_secs_f64());
            tokio::time::sleep_until(start + off).await;
        }
        self.pending = None;
        Ok(r)
    }

    fn name(&self) -> &str {
        &self.name
    }
}

// ---------------------------------------------------------------- runtime choice

/// One of the bus implementations, chosen at run time (e.g. from a config's interface name).
#[allow(clippy::large_enum_variant)]
pub enum AnyBus {
    /// A SocketCAN interface.
    SocketCan(SocketCanBus),
    /// An in-memory bus endpoint.
    Memory(MemoryBus),
    /// A candump log played back or written.
    Candump(CandumpBus),
}

impl Bus for AnyBus {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        match self {
            AnyBus::SocketCan(b) => b.send(frame).await,
            AnyBus::Memory(b) => b.send(frame).await,
            AnyBus::Candump(b) => b.send(frame).await,
        }
    }
    async fn recv(&mut self) -> Result<Received, BusError> {
        match self {
            AnyBus::SocketCan(b) => b.recv().await,
            AnyBus::Memory(b) => b.recv().await,
            AnyBus::Candump(b) => b.recv().await,
        }
    }
    fn set_rx_filters(&mut self, filters: &[RxFilter]) -> Result<(), BusError> {
        match self {
            AnyBus::SocketCan(b) => b.set_rx_filters(filters),
            AnyBus::Memory(b) => b.set_rx_filters(filters),
            AnyBus::Candump(b) => b.set_rx_filters(filters),
        }
    }
    fn name(&self) -> &str {
        match self {
            AnyBus::SocketCan(b) => b.name(),
            AnyBus::Memory(b) => b.name(),
            AnyBus::Candump(b) => b.name(),
        }
    }
}

// ---------------------------------------------------------------- recorder

/// Wraps a bus and appends every frame it sends or receives to a shared candump writer, as
/// interface `iface` (so several buses can record into one file).
pub struct Recorder<B> {
    inner: B,
    writer: Arc<Mutex<LogRecorder>>,
    iface: String,
    errors: u64,
    clock: Option<RecordClock>,
}

/// A clock for [`Recorder::with_clock`]: the time (since the UNIX epoch) written for each frame.
pub type RecordClock = Arc<dyn Fn() -> Duration + Send + Sync>;

impl<B: Bus> Recorder<B> {
    /// Record `inner` as `iface` into `writer`.
    pub fn new(inner: B, iface: &str, writer: Arc<Mutex<LogRecorder>>) -> Recorder<B> {
        Recorder {
            inner,
            writer,
            iface: iface.to_string(),
            errors: 0,
            clock: None,
        }
    }
    /// As [`Recorder::new`], but every frame (sent or received) is stamped with `clock()` instead
    /// of the bus timestamp / wall clock: a loop that records its own notion of time (e.g. the
    /// gateway's cycle clock) so that an offline replay of the recording sees the same times.
    pub fn with_clock(
        inner: B,
        iface: &str,
        writer: Arc<Mutex<LogRecorder>>,
        clock: RecordClock,
    ) -> Recorder<B> {
        Recorder {
            clock: Some(clock),
            ..Recorder::new(inner, iface, writer)
        }
    }
    /// Frames that could not be written to the recording.
    pub fn write_errors(&self) -> u64 {
        self.errors
    }
    /// The wrapped bus.
    pub fn inner(&mut self) -> &mut B {
        &mut self.inner
    }
    fn log(&mut self, t: Duration, frame: &Frame) {
        let ok = match self.writer.lock() {
            Ok(mut w) => w.write(t, &self.iface, frame).is_ok(),
            Err(_) => false,
        };
        if !ok {
            if self.errors == 0 {
                tracing::error!(iface = %self.iface, "Writing the recording failed; further failures are only counted.");
            }
            self.errors += 1;
        }
    }
}

impl<B: Bus> Bus for Recorder<B> {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.inner.send(frame).await?;
        let t = self.clock.as_ref().map_or_else(now_since_epoch, |c| c());
        self.log(t, frame);
        Ok(())
    }
    async fn recv(&mut self) -> Result<Received, BusError> {
        let r = self.inner.recv().await?;
        let t = self.clock.as_ref().map_or(r.t, |c| c());
        self.log(t, &r.frame);
        Ok(r)
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}

/// A bus that is recorded or not, chosen at run time (e.g. by a `--record` option): the loop
/// driving it has one bus type either way.
pub enum MaybeRecorded<B> {
    /// The bus itself.
    Plain(B),
    /// The bus with every frame recorded to a candump log.
    Recorded(Recorder<B>),
}

impl<B: Bus> MaybeRecorded<B> {
    /// `inner` recorded as `iface` into `writer` (stamped by `clock`, else as [`Recorder::new`]),
    /// or plain without a writer.
    pub fn new(
        inner: B,
        iface: &str,
        writer: Option<&Arc<Mutex<LogRecorder>>>,
        clock: Option<RecordClock>,
    ) -> MaybeRecorded<B> {
        match (writer, clock) {
            (None, _) => MaybeRecorded::Plain(inner),
            (Some(w), None) => MaybeRecorded::Recorded(Recorder::new(inner, iface, w.clone())),
            (Some(w), Some(c)) => {
                MaybeRecorded::Recorded(Recorder::with_clock(inner, iface, w.clone(), c))
            }
        }
    }
    /// Frames that could not be written to the recording.
    pub fn write_errors(&self) -> u64 {
        match self {
            MaybeRecorded::Plain(_) => 0,
            MaybeRecorded::Recorded(r) => r.write_errors(),
        }
    }
}

impl<B: Bus> Bus for MaybeRecorded<B> {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        match self {
            MaybeRecorded::Plain(b) => b.send(frame).await,
            MaybeRecorded::Recorded(b) => b.send(frame).await,
        }
    }
    async fn recv(&mut self) -> Result<Received, BusError> {
        match self {
            MaybeRecorded::Plain(b) => b.recv().await,
            MaybeRecorded::Recorded(b) => b.recv().await,
        }
    }
    fn name(&self) -> &str {
        match self {
            MaybeRecorded::Plain(b) => b.name(),
            MaybeRecorded::Recorded(b) => b.name(),
        }
    }
}

// ---------------------------------------------------------------- SocketCAN

/// A classic-CAN SocketCAN raw socket (`socketcan::CanSocket`, non-blocking, in tokio's reactor).
/// Frames are read with `recvmsg`, which also brings the kernel's receive timestamp and the
/// socket's receive-queue drop count (SO_RXQ_OVFL): frames the kernel dropped because this socket
/// did not read fast enough are reported as [`BusError::QueueOverflow`] before the next frame.
/// Error frames (bus-off, error-passive, restarts, ...) are subscribed to and received like frames
/// ([`crate::health`] decodes them).
pub struct SocketCanBus {
    sock: tokio::io::unix::AsyncFd<socketcan::CanSocket>,
    name: String,
    kernel_timestamps: bool,
    drops: QueueDrops,
    /// The frame read with a drop report, returned by the next `recv`.
    pending: Option<Received>,
}

/// Why a frame does not convert between our form and a classic SocketCAN frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// A CAN FD frame for a classic socket.
    #[error("CAN FD frames need a CAN FD socket")]
    FdOnClassicSocket,
    /// An error frame SocketCAN cannot construct.
    #[error(transparent)]
    ErrorFrame(socketcan::ConstructionError),
    /// An identifier SocketCAN does not accept.
    #[error("identifier 0x{id:X} out of range")]
    IdOutOfRange {
        /// The identifier.
        id: u32,
    },
    /// The frame does not fit a classic CAN frame.
    #[error("frame does not fit a classic CAN frame")]
    NotClassic,
    /// A socket read of another length than a classic CAN frame.
    #[error("a {len}-byte read is not a classic CAN frame ({CAN_MTU} bytes)")]
    ReadLength {
        /// Bytes read.
        len: usize,
    },
    /// A classic CAN frame from the socket whose length field is above 8.
    #[error("classic CAN frame with length {len}")]
    ClassicLength {
        /// Its length field.
        len: usize,
    },
    /// The fields do not make a valid frame.
    #[error(transparent)]
    Frame(#[from] FrameError),
}

/// Convert our frame to a socketcan frame.
pub fn to_socketcan(frame: &Frame) -> Result<socketcan::CanFrame, ConvertError> {
    use socketcan::{EmbeddedFrame, ExtendedId, Id, StandardId};
    if frame.is_fd() {
        return Err(ConvertError::FdOnClassicSocket);
    }
    if frame.is_error() {
        return socketcan::CanErrorFrame::new_error(frame.id(), frame.data())
            .map(socketcan::CanFrame::Error)
            .map_err(ConvertError::ErrorFrame);
    }
    let id: Id = if frame.is_extended() {
        ExtendedId::new(frame.id()).map(Id::Extended)
    } else {
        StandardId::new(frame.id() as u16).map(Id::Standard)
    }
    .ok_or(ConvertError::IdOutOfRange { id: frame.id() })?;
    let f = if frame.is_rtr() {
        socketcan::CanFrame::new_remote(id, frame.dlc() as usize)
    } else {
        socketcan::CanFrame::new(id, frame.data())
    };
    f.ok_or(ConvertError::NotClassic)
}

/// Convert a socketcan frame to ours.
pub fn from_socketcan(frame: &socketcan::CanFrame) -> Result<Frame, ConvertError> {
    use socketcan::{EmbeddedFrame, Frame as _};
    let r = match frame {
        socketcan::CanFrame::Error(e) => Frame::new_error(e.error_bits(), e.data()),
        socketcan::CanFrame::Remote(r) => {
            Frame::new_remote(r.raw_id(), r.is_extended(), r.dlc().min(8) as u8)
        }
        socketcan::CanFrame::Data(d) => Frame::new(d.raw_id(), d.is_extended(), d.data()),
    };
    Ok(r?)
}

/// Size of a classic `struct can_frame` (CAN_MTU).
pub const CAN_MTU: usize = 16;

/// Our frame from the bytes of a classic `struct can_frame` (native byte order identifier with
/// the EFF/RTR/ERR flags, length, padding, 8 data bytes).
pub fn from_can_frame_bytes(b: &[u8]) -> Result<Frame, ConvertError> {
    const EFF: u32 = 0x8000_0000;
    const RTR: u32 = 0x4000_0000;
    const ERR: u32 = 0x2000_0000;
    if b.len() != CAN_MTU {
        return Err(ConvertError::ReadLength { len: b.len() });
    }
    let raw = u32::from_ne_bytes([b[0], b[1], b[2], b[3]]);
    let len = b[4] as usize;
    let r = if raw & ERR != 0 {
        Frame::new_error(raw & 0x1FFF_FFFF, &b[8..8 + len.min(8)])
    } else if raw & RTR != 0 {
        let id = if raw & EFF != 0 {
            raw & 0x1FFF_FFFF
        } else {
            raw & 0x7FF
        };
        Frame::new_remote(id, raw & EFF != 0, len.min(8) as u8)
    } else if len > 8 {
        return Err(ConvertError::ClassicLength { len });
    } else {
        let id = if raw & EFF != 0 {
            raw & 0x1FFF_FFFF
        } else {
            raw & 0x7FF
        };
        Frame::new(id, raw & EFF != 0, &b[8..8 + len])
    };
    Ok(r?)
}

/// One `recvmsg` on a CAN raw socket (blocking or not, as the socket is): the frame bytes
/// (length; decode them with [`from_can_frame_bytes`]), the kernel's receive timestamp
/// (SCM_TIMESTAMPNS, when enabled) and the socket's cumulative drop count (SO_RXQ_OVFL, when
/// enabled with [`enable_queue_drop_reports`]; the kernel leaves it out while it is 0).
pub fn recvmsg_can(
    fd: std::os::fd::RawFd,
    buf: &mut [u8; CAN_MTU],
) -> std::io::Result<(usize, Option<Duration>, Option<u32>)> {
    // cmsg space for a timespec and a u32, generously (u64-aligned)
    let mut ctrl = [0u64; 16];
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // SAFETY: msghdr is plain data; every pointer set below outlives the recvmsg call.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = ctrl.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&ctrl) as _;
    // SAFETY: fd is an open socket; msg points at valid buffers of the given lengths.
    let n = unsafe { libc::recvmsg(fd, &mut msg, 0) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let (mut ts, mut drops) = (None, None);
    // SAFETY: the CMSG_* macros walk the control buffer the kernel filled in (bounded by
    // msg_controllen); each payload is read unaligned with its documented type.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            let (level, ty) = ((*c).cmsg_level, (*c).cmsg_type);
            let data = libc::CMSG_DATA(c);
            if level == libc::SOL_SOCKET && ty == libc::SCM_TIMESTAMPNS {
                let t: libc::timespec = std::ptr::read_unaligned(data.cast());
                if t.tv_sec >= 0 {
                    ts = Some(Duration::new(t.tv_sec as u64, t.tv_nsec as u32));
                }
            } else if level == libc::SOL_SOCKET && ty == libc::SO_RXQ_OVFL {
                drops = Some(std::ptr::read_unaligned(data.cast::<u32>()));
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    Ok((n as usize, ts, drops))
}

/// Ask the kernel to report the socket's cumulative receive-queue drop count with every frame
/// (SO_RXQ_OVFL, Linux 2.6.33).
pub fn enable_queue_drop_reports(fd: std::os::fd::RawFd) -> std::io::Result<()> {
    set_int_opt(fd, libc::SO_RXQ_OVFL, 1)
}

fn set_int_opt(fd: std::os::fd::RawFd, name: libc::c_int, v: libc::c_int) -> std::io::Result<()> {
    // SAFETY: setsockopt with a pointer to a c_int of the size given.
    let r = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            name,
            (&v as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r < 0 {
        Err(std::io::Error::last_os_error())
    } else {
        Ok(())
    }
}

impl SocketCanBus {
    /// Open interface `iface` (e.g. `vcan0`): kernel receive timestamps, the receive-queue drop
    /// count (SO_RXQ_OVFL) and every error frame class, where the kernel allows them.
    pub fn open(iface: &str) -> Result<SocketCanBus, BusError> {
        use socketcan::{Socket, SocketOptions};
        use std::os::fd::AsRawFd;
        let io = |source| BusError::Io {
            iface: iface.to_string(),
            source,
        };
        let sock = socketcan::CanSocket::open(iface).map_err(io)?;
        sock.set_nonblocking(true).map_err(io)?;
        let kernel_timestamps = set_int_opt(sock.as_raw_fd(), libc::SO_TIMESTAMPNS, 1).is_ok();
        // Both are reported by the kernel since 2.6.33 / 2.6.25; a socket without them still works.
        let _ = enable_queue_drop_reports(sock.as_raw_fd());
        let _ = sock.set_error_filter_accept_all();
        // SAFETY: `sock` owns its descriptor, an open CAN socket, for as long as the AsyncFd owns it.
        let sock = unsafe { tokio::io::unix::AsyncFd::register(sock) }
            .map_err(|e| io(std::io::Error::from(e)))?;
        Ok(SocketCanBus {
            sock,
            name: iface.to_string(),
            kernel_timestamps,
            drops: QueueDrops::new(),
            pending: None,
        })
    }

    /// Frames the kernel dropped at this socket's receive queue since it was opened.
    pub fn queue_drops(&self) -> u64 {
        self.drops.total()
    }

    fn io(&self, source: std::io::Error) -> BusError {
        BusError::Io {
            iface: self.name.clone(),
            source,
        }
    }

    /// Receive only 29-bit data frames with exactly these identifiers (kernel filter; error
    /// frames still arrive).
    pub fn filter_extended_ids(&self, ids: &[u32]) -> Result<(), BusError> {
        use socketcan::SocketOptions;
        const EFF: u32 = 0x8000_0000;
        const RTR: u32 = 0x4000_0000;
        let filters: Vec<socketcan::CanFilter> = ids
            .iter()
            .map(|&id| socketcan::CanFilter::new(id | EFF, 0x1FFF_FFFF | EFF | RTR))
            .collect();
        self.sock
            .get_ref()
            .set_filters(&filters)
            .map_err(|e| self.io(e))
    }

    /// Receive everything except the classic 29-bit data frames whose identifier matches `id`
    /// under `mask` (an inverted kernel filter; e.g. the frames another socket handles).
    pub fn exclude_extended(&self, id: u32, mask: u32) -> Result<(), BusError> {
        use socketcan::SocketOptions;
        const EFF: u32 = 0x8000_0000;
        const RTR: u32 = 0x4000_0000;
        let f = socketcan::CanFilter::new_inverted((id & 0x1FFF_FFFF) | EFF, mask | EFF | RTR);
        self.sock
            .get_ref()
            .set_filters(&[f])
            .map_err(|e| self.io(e))
    }

    /// Stamp received frames with the time they are read (`now_since_epoch`) instead of the
    /// kernel's receive timestamp.
    pub fn disable_kernel_timestamps(&mut self) -> Result<(), BusError> {
        use std::os::fd::AsRawFd;
        set_int_opt(self.sock.get_ref().as_raw_fd(), libc::SO_TIMESTAMPNS, 0)
            .map_err(|e| self.io(e))?;
        self.kernel_timestamps = false;
        Ok(())
    }

    /// Receive nothing (a transmit-only socket).
    pub fn drop_all_rx(&self) -> Result<(), BusError> {
        use socketcan::SocketOptions;
        let s = self.sock.get_ref();
        s.set_filter_drop_all().map_err(|e| self.io(e))?;
        let _ = s.set_error_filter_drop_all();
        Ok(())
    }
}

impl Bus for SocketCanBus {
    /// Kernel filters (`CAN_RAW_FILTER`); error frames stay subscribed as set at open.
    fn set_rx_filters(&mut self, filters: &[RxFilter]) -> Result<(), BusError> {
        use socketcan::SocketOptions;
        if filters.is_empty() {
            return Ok(());
        }
        const EFF: u32 = 0x8000_0000;
        const RTR: u32 = 0x4000_0000;
        let f: Vec<socketcan::CanFilter> = filters
            .iter()
            .map(|x| {
                socketcan::CanFilter::new(
                    (x.id & 0x1FFF_FFFF) | EFF,
                    (x.mask & 0x1FFF_FFFF) | EFF | RTR,
                )
            })
            .collect();
        self.sock.get_ref().set_filters(&f).map_err(|e| self.io(e))
    }

    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        use socketcan::Socket;
        let f = to_socketcan(frame).map_err(|reason| BusError::Frame {
            bus: self.name.clone(),
            reason,
        })?;
        self.sock
            .async_io(tokio::io::Interest::WRITABLE, |s| s.write_frame(&f))
            .await
            .map_err(|e| self.io(e))
    }

    async fn recv(&mut self) -> Result<Received, BusError> {
        use std::os::fd::AsRawFd;
        if let Some(r) = self.pending.take() {
            return Ok(r);
        }
        let mut buf = [0u8; CAN_MTU];
        let (n, ts, drops) = self
            .sock
            .async_io(tokio::io::Interest::READABLE, |s| {
                recvmsg_can(s.as_raw_fd(), &mut buf)
            })
            .await
            .map_err(|e| self.io(e))?;
        let frame = from_can_frame_bytes(&buf[..n]).map_err(|reason| BusError::Frame {
            bus: self.name.clone(),
            reason,
        })?;
        let t = match ts {
            Some(t) if self.kernel_timestamps => t,
            _ => now_since_epoch(),
        };
        let r = Received { frame, t };
        let lost = drops.map_or(0, |d| self.drops.update(d));
        if lost > 0 {
            self.pending = Some(r);
            return Err(BusError::QueueOverflow {
                iface: self.name.clone(),
                lost,
            });
        }
        Ok(r)
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap()
    }

    fn paused_rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .start_paused(true)
            .build()
            .unwrap()
    }

    #[test]
    fn memory_bus_delivers_to_others_not_self() {
        rt().block_on(async {
            let bus = VirtualBus::new("vcan0", 64);
            let mut a = bus.endpoint();
            let mut b = bus.endpoint();
            let mut c = bus.endpoint();
            let f = Frame::new_extended(0x0CFF1080, &[1, 2, 3]).unwrap();
            a.send(&f).await.unwrap();
            assert_eq!(b.recv().await.unwrap().frame, f);
            assert_eq!(c.recv().await.unwrap().frame, f);
            assert_eq!(a.try_recv().unwrap(), None, "no echo to the sender");
            let g = Frame::new_standard(0x10, &[]).unwrap();
            b.send(&g).await.unwrap();
            assert_eq!(a.recv().await.unwrap().frame, g);
            assert_eq!(c.try_recv().unwrap().map(|r| r.frame), Some(g));
        });
    }

    #[test]
    fn any_bus_dispatches() {
        rt().block_on(async {
            let bus = VirtualBus::new("vcan9", 8);
            let mut a = AnyBus::Memory(bus.endpoint());
            let mut b = AnyBus::Memory(bus.endpoint());
            let f = Frame::new_standard(0x42, &[1]).unwrap();
            a.send(&f).await.unwrap();
            assert_eq!(b.recv().await.unwrap().frame, f);
            assert_eq!(a.name(), "vcan9");
        });
    }

    #[test]
    fn memory_bus_reports_overrun_instead_of_losing_silently() {
        rt().block_on(async {
            let bus = VirtualBus::new("vcan0", 4);
            let mut a = bus.endpoint();
            let mut b = bus.endpoint();
            let f = Frame::new_standard(1, &[]).unwrap();
            for _ in 0..10 {
                a.send(&f).await.unwrap();
            }
            match b.recv().await {
                Err(BusError::Overrun { lost, .. }) => assert_eq!(lost, 6),
                other => panic!("expected overrun, got {other:?}"),
            }
            assert!(
                b.recv().await.is_ok(),
                "receiving continues after an overrun"
            );
        });
    }

    #[test]
    fn recv_is_cancel_safe_in_select() {
        rt().block_on(async {
            let bus = VirtualBus::new("vcan0", 64);
            let mut a = bus.endpoint();
            let mut b = bus.endpoint();
            let mut got = Vec::new();
            let mut tick = tokio::time::interval(Duration::from_millis(10));
            for i in 0..20u32 {
                a.send(&Frame::new_standard(i, &[]).unwrap()).await.unwrap();
                tokio::select! {
                    r = b.recv() => got.push(r.unwrap().frame.id()),
                    _ = tick.tick() => {}
                }
            }
            while let Some(r) = b.try_recv().unwrap() {
                got.push(r.frame.id());
            }
            assert_eq!(got, (0..20).collect::<Vec<_>>());
        });
    }

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("dogsync-bus-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn candump_replay_keeps_recorded_timing_scaled_without_drift() {
        let dir = tmp("replay");
        let p = dir.join("in.log");
        let mut text = String::new();
        for i in 0..400u64 {
            // 1 ms apart, over 0.4 s; iface alternates.
            let t = 1_700_000_000_000_000 + i * 1_000;
            let iface = if i % 2 == 0 { "vcan0" } else { "vcan1" };
            text.push_str(&format!(
                "({}.{:06}) {iface} {:03X}#{:02X}\n",
                t / 1_000_000,
                t % 1_000_000,
                i % 0x7FF,
                i % 256
            ));
        }
        text.push_str("garbage\n");
        std::fs::write(&p, text).unwrap();
        // The runtime's clock is paused (it advances to the next timer when all tasks wait; timers
        // have 1 ms steps), so the times below are exact. At half speed the frames of vcan1 are
        // due every 4 ms; the consumer takes 1 ms per frame and stalls 10 ms once: deadlines from
        // one anchor absorb both, deadlines from the previous frame would add 199 ms and the stall.
        paused_rt().block_on(async {
            let mut bus =
                CandumpBus::replay(&p, Some(0.5), Some("vcan1"), ReadOptions::default()).unwrap();
            let start = tokio::time::Instant::now();
            let first = bus.recv().await.unwrap();
            let mut n = 1;
            let mut last = first;
            loop {
                tokio::time::sleep(Duration::from_millis(if n == 50 { 10 } else { 1 })).await;
                match bus.recv().await {
                    Ok(r) => {
                        let due = (r.t - first.t).as_secs_f64() / 0.5;
                        let at = start.elapsed().as_secs_f64();
                        assert!(at >= due - 1e-6, "frame {n} at {at} s, due {due} s");
                        last = r;
                        n += 1;
                    }
                    Err(BusError::Closed(_)) => break,
                    Err(e) => panic!("{e}"),
                }
            }
            assert_eq!(n, 200);
            let logged = (last.t - first.t).as_secs_f64();
            let took = start.elapsed().as_secs_f64();
            assert!((logged - 0.398).abs() < 1e-9, "{logged}");
            // half speed: the last frame at 0.796 s, late by a few 1 ms timer steps at most
            // whatever the consumer did before (from the previous frame: over 0.99 s)
            let due = logged / 0.5;
            assert!(
                took >= due - 1e-6 && took <= due + 0.003,
                "took {took}, log {logged}"
            );
            assert_eq!(bus.read_stats().unwrap().skipped, 1);
        });
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn recorder_writes_both_directions_readably() {
        let dir = tmp("rec");
        let p = dir.join("rec.log");
        rt().block_on(async {
            let w = Arc::new(Mutex::new(LogRecorder::create(&p, None).unwrap()));
            let bus = VirtualBus::new("vcan1", 64);
            let mut a = Recorder::new(bus.endpoint(), "vcan1", w.clone());
            let mut b = bus.endpoint();
            let f = Frame::new_extended(0x0CFF2003, &[0, 1, 2, 3, 4, 5, 6, 7]).unwrap();
            let g = Frame::new_extended(0x0CFF1080, &[8; 8]).unwrap();
            a.send(&f).await.unwrap();
            b.send(&g).await.unwrap();
            assert_eq!(a.recv().await.unwrap().frame, g);
            w.lock().unwrap().flush().unwrap();
        });
        let recs: Vec<_> = candump::open(
            &p,
            ReadOptions {
                strict: true,
                ..Default::default()
            },
        )
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[0].frame.id(), 0x0CFF2003);
        assert_eq!(recs[1].frame.id(), 0x0CFF1080);
        assert_eq!(recs[1].iface.as_str(), "vcan1");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn socketcan_frame_conversion_roundtrips() {
        let frames = [
            Frame::new_extended(0x0CFF1080, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            Frame::new_standard(0x7FF, &[]).unwrap(),
            Frame::new_remote(0x123, false, 4).unwrap(),
            Frame::new_remote(0x1ABCDEF, true, 0).unwrap(),
            Frame::new_error(0x04, &[0, 4, 0, 0, 0, 0, 0, 0]).unwrap(),
        ];
        for f in frames {
            let s = to_socketcan(&f).unwrap();
            assert_eq!(from_socketcan(&s).unwrap(), f, "{f:?}");
        }
        assert!(to_socketcan(&Frame::new_fd(1, false, &[0; 12], false, false).unwrap()).is_err());
    }

    #[test]
    fn raw_can_frame_bytes_decode_every_kind_and_refuse_the_rest() {
        fn raw(id: u32, len: u8, data: &[u8]) -> Vec<u8> {
            let mut b = vec![0u8; CAN_MTU];
            b[..4].copy_from_slice(&id.to_ne_bytes());
            b[4] = len;
            b[8..8 + data.len()].copy_from_slice(data);
            b
        }
        let d = [1, 2, 3, 4, 5, 6, 7, 8];
        assert_eq!(
            from_can_frame_bytes(&raw(0x8CFF_1080, 8, &d)).unwrap(),
            Frame::new_extended(0x0CFF1080, &d).unwrap()
        );
        assert_eq!(
            from_can_frame_bytes(&raw(0x123, 2, &d[..2])).unwrap(),
            Frame::new_standard(0x123, &[1, 2]).unwrap()
        );
        assert_eq!(
            from_can_frame_bytes(&raw(0x4000_0321, 4, &[])).unwrap(),
            Frame::new_remote(0x321, false, 4).unwrap()
        );
        assert_eq!(
            from_can_frame_bytes(&raw(0xC000_0321, 0, &[])).unwrap(),
            Frame::new_remote(0x321, true, 0).unwrap()
        );
        // an error frame: CAN_ERR_FLAG | CAN_ERR_BUSOFF
        let e = from_can_frame_bytes(&raw(0x2000_0040, 8, &[0; 8])).unwrap();
        assert!(e.is_error());
        assert_eq!(e.id(), crate::health::class::BUS_OFF);
        assert!(from_can_frame_bytes(&raw(0x123, 9, &d)).is_err());
        assert!(from_can_frame_bytes(&[0u8; 72]).is_err(), "a CAN FD frame");
        assert!(from_can_frame_bytes(&[0u8; 8]).is_err());
    }

    #[test]
    fn socketcan_open_fails_cleanly_without_the_interface() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            match SocketCanBus::open("nosuchcan9") {
                Err(BusError::Io { iface, .. }) => assert_eq!(iface, "nosuchcan9"),
                Err(e) => panic!("unexpected error {e}"),
                Ok(_) => panic!("interface nosuchcan9 should not exist"),
            }
        });
    }
}
