//! DBC loading: parse with `can-dbc` and precompute, per message, the bit layout of every signal
//! (shift, mask, byte window, exact scaling) so decode and encode are a few integer operations.
//!
//! Signal extraction/insertion (Intel and Motorola, signed, IEEE float, simple multiplexing) lives
//! here as pure functions on a 64-byte buffer; message matching and counters live in `codec`.

use std::path::Path;

/// Errors loading a DBC file.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    /// The file could not be read.
    #[error("cannot read DBC file {path}")]
    Io {
        /// The DBC file.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The text is not valid DBC.
    #[error("DBC {origin} does not parse: {reason}")]
    Parse {
        /// The DBC file or text's name.
        origin: String,
        /// The parser's error (printed in this message, so not also the error's source: a
        /// report would print it twice).
        reason: can_dbc::DbcError,
    },
    /// A message definition is not supported or inconsistent.
    #[error("DBC {origin}: message {message}: {reason}")]
    Message {
        /// The DBC file or text's name.
        origin: String,
        /// The message.
        message: String,
        /// What is wrong.
        reason: String,
    },
    /// A signal definition is not supported or inconsistent.
    #[error("DBC {origin}: message {message} signal {signal}: {reason}")]
    Signal {
        /// The DBC file or text's name.
        origin: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// What is wrong.
        reason: String,
    },
}

/// Why a physical value cannot be encoded into a signal.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The value is NaN or infinite.
    #[error("value {value} is not a finite number")]
    NotFinite {
        /// The value (physical units).
        value: f64,
    },
    /// The value lies outside the signal's DBC range.
    #[error("value {value} is outside the DBC range [{min}, {max}]")]
    OutOfRange {
        /// The value (physical units).
        value: f64,
        /// Smallest value of the signal's range.
        min: f64,
        /// Largest value of the signal's range.
        max: f64,
    },
    /// The raw value does not fit the signal's bits.
    #[error("value {value} needs raw {raw}, which does not fit {bits} bits")]
    DoesNotFit {
        /// The value (physical units).
        value: f64,
        /// The raw value it scales to.
        raw: f64,
        /// Width of the signal (bits).
        bits: u8,
    },
    /// The value's raw form is the signal's not-available pattern.
    #[error("value {value} encodes to the not-available pattern 0x{raw:X}; pass None instead")]
    NotAvailablePattern {
        /// The value (physical units).
        value: f64,
        /// The raw value it scales to.
        raw: u64,
    },
}

/// Byte order of a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// Intel: DBC start bit is the LSB.
    Little,
    /// Motorola: DBC start bit is the MSB (sawtooth numbering).
    Big,
}

/// How raw bits are interpreted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Unsigned integer.
    Unsigned,
    /// Two's complement signed integer.
    Signed,
    /// IEEE 754 single (32 bits).
    F32,
    /// IEEE 754 double (64 bits).
    F64,
}

/// Special meaning of a signal for the codec.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An ordinary signal.
    Plain,
    /// 4-bit rolling counter at bits 56..60 (TSC1 style).
    Counter,
    /// 4-bit TSC1 checksum at bits 60..64.
    Checksum,
}

/// Physical = raw · factor + offset, stored exactly where possible: `(raw·p + o) / q` with
/// integers p, o, q, so 0.05·8160 prints as 408, not 408.00000000000006.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// Exact rational scale: physical = (raw · p + o) / q.
    Rational {
        /// Integer numerator factor.
        p: f64,
        /// Integer offset numerator.
        o: f64,
        /// Integer denominator.
        q: f64,
    },
    /// Floating-point scale: physical = raw · factor + offset.
    Float {
        /// DBC factor.
        factor: f64,
        /// DBC offset.
        offset: f64,
    },
}

impl Scale {
    fn new(factor: f64, offset: f64) -> Scale {
        // Denominators 2^a·5^b cover decimal and binary fractions.
        let mut qs: Vec<f64> = Vec::new();
        let mut p2 = 1.0f64;
        for _ in 0..=24 {
            let mut q = p2;
            for _ in 0..=9 {
                if q <= 1e9 {
                    qs.push(q);
                }
                q *= 5.0;
            }
            p2 *= 2.0;
        }
        qs.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        for q in qs {
            let p = factor * q;
            let o = offset * q;
            // The rational must reproduce the DBC numbers to within a few ulps.
            let same = |x: f64, want: f64| (x - want).abs() <= 4.0 * f64::EPSILON * want.abs();
            if p.round() != 0.0
                && p.abs() < 4.0e9
                && o.abs() < 1e15
                && same(p.round() / q, factor)
                && same(o.round() / q, offset)
            {
                return Scale::Rational {
                    p: p.round(),
                    o: o.round(),
                    q,
                };
            }
        }
        Scale::Float { factor, offset }
    }

    /// Raw (already sign-interpreted) integer to physical value.
    #[inline]
    pub fn to_phys(&self, x: f64) -> f64 {
        match *self {
            Scale::Rational { p, o, q } => (x * p + o) / q,
            Scale::Float { factor, offset } => x * factor + offset,
        }
    }

    /// Physical value to (unrounded) raw integer.
    #[inline]
    pub fn to_raw(&self, v: f64) -> f64 {
        match *self {
            Scale::Rational { p, o, q } => (v * q - o) / p,
            Scale::Float { factor, offset } => (v - offset) / factor,
        }
    }

    /// Factor as written in the DBC (approximately, for rational scales).
    pub fn factor(&self) -> f64 {
        match *self {
            Scale::Rational { p, q, .. } => p / q,
            Scale::Float { factor, .. } => factor,
        }
    }
    /// Offset as written in the DBC.
    pub fn offset(&self) -> f64 {
        match *self {
            Scale::Rational { o, q, .. } => o / q,
            Scale::Float { offset, .. } => offset,
        }
    }
}

/// One signal with its precomputed layout.
#[derive(Debug, Clone)]
pub struct SignalDef {
    /// Signal name.
    pub name: String,
    /// Physical unit, as in the DBC.
    pub unit: String,
    /// DBC start bit as written.
    pub start_bit: u16,
    /// Length in bits.
    pub size: u8,
    /// Byte order.
    pub order: Order,
    /// How the raw bits are read.
    pub kind: Kind,
    /// Raw → physical scale.
    pub scale: Scale,
    /// Physical range from the DBC; `min >= max` means "no range given".
    pub min: f64,
    /// Upper end of the physical range (see `min`).
    pub max: f64,
    /// Counter, checksum or plain.
    pub role: Role,
    /// All-ones raw value means "not available" (J1939 convention; see [`na_capable`]).
    pub na_capable: bool,
    /// Present only when the message's multiplexor has this raw value (the first value of
    /// [`SignalDef::mux`] for extended multiplexing).
    pub mux_value: Option<u64>,
    /// Present only when signal `selector` (a multiplexor, itself perhaps multiplexed) has a raw
    /// value in one of `ranges` (`SG_MUL_VAL_`, or the single value of `mN`).
    pub mux: Option<MuxCond>,
    /// This signal is the message's multiplexor.
    pub is_multiplexor: bool,
    /// Mask of `size` low bits.
    pub mask: u64,
    /// Intel: LSB bit index. Motorola: index of the LSB in MSB-first linear numbering.
    lsb: u16,
}

/// When a multiplexed signal is present.
#[derive(Debug, Clone, PartialEq)]
pub struct MuxCond {
    /// Index of the multiplexor signal in the message.
    pub selector: usize,
    /// Inclusive raw-value ranges.
    pub ranges: Vec<(u64, u64)>,
}

impl MuxCond {
    /// Does raw value `v` select the signal?
    #[inline]
    pub fn selects(&self, v: u64) -> bool {
        self.ranges.iter().any(|&(a, b)| a <= v && v <= b)
    }
}

/// Longest chain of multiplexors (extended multiplexing) accepted.
pub const MAX_MUX_DEPTH: usize = 8;

/// Signals whose J1939 convention gives an "all ones = not available" meaning: unsigned integer
/// signals of 2, 4, 8, 16, 24 or 32 bits that are not a counter or checksum, unless the DBC range
/// (`min < max`) explicitly includes the all-ones value (e.g. a NAME field `Function [0|255]`).
pub fn na_capable(size: u8, kind: Kind, role: Role, scale: Scale, min: f64, max: f64) -> bool {
    if role != Role::Plain || kind != Kind::Unsigned || !matches!(size, 2 | 4 | 8 | 16 | 24 | 32) {
        return false;
    }
    let ones = scale.to_phys(((1u64 << size) - 1) as f64);
    let tol = scale.factor().abs() * 0.25;
    !(min < max && ones >= min - tol && ones <= max + tol)
}

/// Read up to 16 bytes starting at `byte` (zero past the buffer).
#[inline]
fn window(data: &[u8; 64], byte: usize) -> [u8; 16] {
    let mut w = [0u8; 16];
    let end = (byte + 16).min(64);
    if byte < end {
        w[..end - byte].copy_from_slice(&data[byte..end]);
    }
    w
}

impl SignalDef {
    /// Extract the raw bits from a zero-padded 64-byte payload.
    #[inline]
    pub fn extract(&self, data: &[u8; 64]) -> u64 {
        match self.order {
            Order::Little => {
                let s = self.lsb as usize;
                if s + self.size as usize <= 64 {
                    let w = u64::from_le_bytes([
                        data[0], data[1], data[2], data[3], data[4], data[5], data[6], data[7],
                    ]);
                    (w >> s) & self.mask
                } else {
                    let w = u128::from_le_bytes(window(data, s / 8));
                    ((w >> (s % 8)) as u64) & self.mask
                }
            }
            Order::Big => {
                let l = self.lsb as usize; // MSB-first index of the LSB
                if l < 64 {
                    let w = u64::from_be_bytes([
                        data[0], data[1], data[2], data[3], data[4], data[5], data[6], data[7],
                    ]);
                    (w >> (63 - l)) & self.mask
                } else {
                    let msb = l + 1 - self.size as usize;
                    let b = msb / 8;
                    let w = u128::from_be_bytes(window(data, b));
                    ((w >> (127 - (l - 8 * b))) as u64) & self.mask
                }
            }
        }
    }

    /// Write raw bits (masked to `size`) into the payload, leaving other bits unchanged.
    pub fn insert(&self, data: &mut [u8; 64], raw: u64) {
        let raw = raw & self.mask;
        if self.order == Order::Little && self.lsb as usize + self.size as usize <= 64 {
            let mut w8 = [0u8; 8];
            w8.copy_from_slice(&data[..8]);
            let w = u64::from_le_bytes(w8);
            let s = self.lsb as u32;
            let w = (w & !(self.mask << s)) | (raw << s);
            data[..8].copy_from_slice(&w.to_le_bytes());
            return;
        }
        for i in 0..self.size as usize {
            let bit = (raw >> i) & 1 != 0;
            let pos = match self.order {
                Order::Little => self.lsb as usize + i,
                Order::Big => {
                    // MSB-first linear index l - i -> byte, bit-in-byte.
                    let lin = self.lsb as usize - i;
                    (lin / 8) * 8 + (7 - lin % 8)
                }
            };
            let (byte, b) = (pos / 8, pos % 8);
            if byte < 64 {
                if bit {
                    data[byte] |= 1 << b;
                } else {
                    data[byte] &= !(1 << b);
                }
            }
        }
    }

    /// Raw bits to physical value; `None` for the "not available" pattern.
    #[inline]
    pub fn to_phys(&self, raw: u64) -> Option<f64> {
        if self.na_capable && raw == self.mask {
            return None;
        }
        let x = match self.kind {
            Kind::Unsigned => raw as f64,
            Kind::Signed => {
                let sh = 64 - self.size as u32;
                (((raw << sh) as i64) >> sh) as f64
            }
            Kind::F32 => f32::from_bits(raw as u32) as f64,
            Kind::F64 => f64::from_bits(raw),
        };
        Some(self.scale.to_phys(x))
    }

    /// Physical value to raw bits, checking the DBC range and the bit width.
    pub fn to_raw(&self, v: f64) -> Result<u64, EncodeError> {
        if !v.is_finite() {
            return Err(EncodeError::NotFinite { value: v });
        }
        if self.min < self.max {
            let tol = self.scale.factor().abs() * 0.5;
            if v < self.min - tol || v > self.max + tol {
                return Err(EncodeError::OutOfRange {
                    value: v,
                    min: self.min,
                    max: self.max,
                });
            }
        }
        match self.kind {
            Kind::F32 => return Ok((self.scale.to_raw(v) as f32).to_bits() as u64),
            Kind::F64 => return Ok(self.scale.to_raw(v).to_bits()),
            _ => {}
        }
        let x = self.scale.to_raw(v).round();
        let (lo, hi) = match self.kind {
            Kind::Signed => (
                -(2f64.powi(self.size as i32 - 1)),
                2f64.powi(self.size as i32 - 1) - 1.0,
            ),
            _ => (0.0, self.mask as f64),
        };
        if x < lo || x > hi {
            return Err(EncodeError::DoesNotFit {
                value: v,
                raw: x,
                bits: self.size,
            });
        }
        let raw = if x < 0.0 { (x as i64) as u64 } else { x as u64 } & self.mask;
        if self.na_capable && raw == self.mask {
            return Err(EncodeError::NotAvailablePattern { value: v, raw });
        }
        Ok(raw)
    }
}

/// One message with its signals.
#[derive(Debug, Clone)]
pub struct MessageDef {
    /// Message name.
    pub name: String,
    /// Identifier without the DBC extended flag.
    pub id: u32,
    /// 29-bit (extended) identifier.
    pub extended: bool,
    /// Payload length in bytes.
    pub size: u8,
    /// Transmitting node, if the DBC names one.
    pub transmitter: Option<String>,
    /// The signals, in DBC order.
    pub signals: Vec<SignalDef>,
    /// Index of the multiplexor signal, if any.
    pub multiplexor: Option<usize>,
    /// Counter at 56|4 and checksum at 60|4 present: TSC1-style protection.
    pub tsc1: Option<(usize, usize)>,
    /// Which DBC this came from.
    pub origin: String,
    /// J1939 semantics: matched on PGN (29-bit), all-ones raw values "not available", unused
    /// bits 1 — where the DBC says `BA_ "ProtocolType" "J1939";` or the user asks.
    pub j1939: bool,
    /// Encode starting point: n/a-capable signals all ones, other signals 0, unused bits 1.
    pub template: [u8; 64],
}

impl MessageDef {
    /// Index of a signal by name.
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    /// Is signal `i` present in this payload (every multiplexor on its chain selects it)?
    #[inline]
    pub fn present(&self, i: usize, data: &[u8; 64]) -> bool {
        let mut s = &self.signals[i];
        for _ in 0..=MAX_MUX_DEPTH {
            match &s.mux {
                None => return true,
                Some(c) => {
                    let sel = &self.signals[c.selector];
                    if !c.selects(sel.extract(data)) {
                        return false;
                    }
                    s = sel;
                }
            }
        }
        false
    }

    /// The first present multiplexor whose value selects no signal, as (signal index, value):
    /// such a payload is not decodable (cantools refuses it too).
    pub fn unknown_mux(&self, data: &[u8; 64]) -> Option<(usize, u64)> {
        self.multiplexor.as_ref()?;
        for (i, s) in self.signals.iter().enumerate() {
            if !s.is_multiplexor || !self.present(i, data) {
                continue;
            }
            let v = s.extract(data);
            let known = self.signals.iter().any(|o| {
                o.mux
                    .as_ref()
                    .is_some_and(|c| c.selector == i && c.selects(v))
            });
            if !known {
                return Some((i, v));
            }
        }
        None
    }
}

/// The payload length a frame of a message of `size` bytes has: `size` itself when it is a CAN
/// (FD) length, else the next CAN FD length (a 10-byte message travels in a 12-byte frame).
pub fn frame_len(size: u8) -> usize {
    [0usize, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]
        .into_iter()
        .find(|&l| l >= size as usize)
        .unwrap_or(64)
}

fn num(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

/// Load and lay out a DBC file (J1939 semantics where it says so).
pub fn load_file(path: &Path) -> Result<Vec<MessageDef>, DbcError> {
    load_file_as(path, false)
}

/// Load and lay out a DBC file; `force_j1939` applies J1939 semantics whatever it says.
pub fn load_file_as(path: &Path, force_j1939: bool) -> Result<Vec<MessageDef>, DbcError> {
    let bytes = std::fs::read(path).map_err(|source| DbcError::Io {
        path: path.display().to_string(),
        source,
    })?;
    // DBC files are often cp1252; fall back to lossy decoding rather than refusing the file.
    let text = String::from_utf8(bytes)
        .unwrap_or_else(|e| e.into_bytes().iter().map(|&b| b as char).collect());
    parse_str_as(&text, &path.display().to_string(), force_j1939)
}

fn attr_str(v: Option<&can_dbc::AttributeValue>) -> Option<&str> {
    match v {
        Some(can_dbc::AttributeValue::String(s)) if !s.is_empty() => Some(s.as_str()),
        _ => None,
    }
}

/// Parse DBC text; `origin` names it in errors.
pub fn parse_str(text: &str, origin: &str) -> Result<Vec<MessageDef>, DbcError> {
    parse_str_as(text, origin, false)
}

/// Parse DBC text; `force_j1939` applies J1939 semantics whatever the text says.
pub fn parse_str_as(
    text: &str,
    origin: &str,
    force_j1939: bool,
) -> Result<Vec<MessageDef>, DbcError> {
    let dbc = can_dbc::Dbc::try_from(text).map_err(|reason| DbcError::Parse {
        origin: origin.to_string(),
        reason,
    })?;
    let protocol = dbc
        .attribute_values_database
        .iter()
        .find(|a| a.name == "ProtocolType")
        .map(|a| &a.value);
    let j1939 =
        force_j1939 || attr_str(protocol).is_some_and(|p| p.trim().eq_ignore_ascii_case("J1939"));
    let mut out = Vec::new();
    for m in &dbc.messages {
        if m.name == "VECTOR__INDEPENDENT_SIG_MSG" {
            continue;
        }
        // names over 32 characters live in the long-name attributes (as Vector tools write them)
        let msg_name = attr_str(dbc.message_attribute(m.id, "SystemMessageLongSymbol"))
            .unwrap_or(&m.name)
            .to_string();
        let merr = |reason: String| DbcError::Message {
            origin: origin.to_string(),
            message: msg_name.clone(),
            reason,
        };
        let (id, extended) = match m.id {
            can_dbc::MessageId::Standard(i) => (i as u32, false),
            can_dbc::MessageId::Extended(i) => (i, true),
        };
        if !extended && id > 0x7FF {
            return Err(merr(format!("standard id 0x{id:X} exceeds 11 bits")));
        }
        if m.size > 64 {
            return Err(merr(format!(
                "size {} is longer than a CAN FD frame (64 bytes)",
                m.size
            )));
        }
        let mut signals = Vec::new();
        let mut multiplexor = None;
        // (signal index, DBC multiplexed value) to resolve once all signals are known
        let mut muxed: Vec<(usize, u64)> = Vec::new();
        let mut short_names: Vec<&str> = Vec::new();
        for s in &m.signals {
            let serr = |reason: String| DbcError::Signal {
                origin: origin.to_string(),
                message: msg_name.clone(),
                signal: s.name.clone(),
                reason,
            };
            if s.size == 0 || s.size > 64 {
                return Err(serr(format!("size {} is not 1..=64 bits", s.size)));
            }
            let size = s.size as u8;
            let order = match s.byte_order {
                can_dbc::ByteOrder::LittleEndian => Order::Little,
                can_dbc::ByteOrder::BigEndian => Order::Big,
            };
            let bits = m.size * 8;
            if s.start_bit >= bits.max(1) {
                return Err(serr(format!(
                    "start bit {} is outside the {}-byte message",
                    s.start_bit, m.size
                )));
            }
            let lsb = match order {
                Order::Little => {
                    if s.start_bit + s.size > bits {
                        return Err(serr(format!(
                            "bits {}..{} exceed the {}-byte message",
                            s.start_bit,
                            s.start_bit + s.size,
                            m.size
                        )));
                    }
                    s.start_bit as u16
                }
                Order::Big => {
                    let msb_lin = (s.start_bit / 8) * 8 + (7 - s.start_bit % 8);
                    if msb_lin + s.size > bits {
                        return Err(serr(format!(
                            "Motorola signal from bit {} with {} bits exceeds the {}-byte message",
                            s.start_bit, s.size, m.size
                        )));
                    }
                    (msb_lin + s.size - 1) as u16
                }
            };
            let kind = match dbc.extended_value_type_for_signal(m.id, &s.name) {
                Some(can_dbc::SignalExtendedValueType::IEEEfloat32Bit) => {
                    if size != 32 {
                        return Err(serr("float32 signal must be 32 bits".into()));
                    }
                    Kind::F32
                }
                Some(can_dbc::SignalExtendedValueType::IEEEdouble64bit) => {
                    if size != 64 {
                        return Err(serr("float64 signal must be 64 bits".into()));
                    }
                    Kind::F64
                }
                _ => match s.value_type {
                    can_dbc::ValueType::Signed => Kind::Signed,
                    can_dbc::ValueType::Unsigned => Kind::Unsigned,
                },
            };
            if !s.factor.is_finite() || s.factor == 0.0 || !s.offset.is_finite() {
                return Err(serr(format!(
                    "factor {} / offset {} is not usable",
                    s.factor, s.offset
                )));
            }
            let (mux_value, is_multiplexor) = match s.multiplexer_indicator {
                can_dbc::MultiplexIndicator::Plain => (None, false),
                can_dbc::MultiplexIndicator::Multiplexor => (None, true),
                can_dbc::MultiplexIndicator::MultiplexedSignal(v) => (Some(v), false),
                can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => (Some(v), true),
            };
            let has_ext = dbc
                .extended_multiplex
                .iter()
                .any(|e| e.message_id == m.id && e.signal_name == s.name);
            if mux_value.is_some() || has_ext {
                muxed.push((signals.len(), mux_value.unwrap_or(0)));
            }
            // the top multiplexor: the first that is not itself multiplexed (a multiplexor that
            // SG_MUL_VAL_ multiplexes may be written `M` alone, as cantools writes it)
            if is_multiplexor && mux_value.is_none() && !has_ext && multiplexor.is_none() {
                multiplexor = Some(signals.len());
            }
            short_names.push(s.name.as_str());
            let sig_name = attr_str(dbc.signal_attribute(m.id, &s.name, "SystemSignalLongSymbol"))
                .unwrap_or(&s.name)
                .to_string();
            let role = match (s.name.as_str(), order, s.start_bit, size, m.size) {
                ("Counter", Order::Little, 56, 4, 8) => Role::Counter,
                ("Checksum", Order::Little, 60, 4, 8) => Role::Checksum,
                _ => Role::Plain,
            };
            let scale = Scale::new(s.factor, s.offset);
            let (min, max) = (num(&s.min), num(&s.max));
            signals.push(SignalDef {
                name: sig_name,
                unit: s.unit.clone(),
                start_bit: s.start_bit as u16,
                size,
                order,
                kind,
                scale,
                min,
                max,
                role,
                na_capable: j1939 && na_capable(size, kind, role, scale, min, max),
                mux_value,
                mux: None,
                is_multiplexor,
                mask: if size == 64 {
                    u64::MAX
                } else {
                    (1u64 << size) - 1
                },
                lsb,
            });
        }
        if multiplexor.is_none() && !muxed.is_empty() {
            return Err(merr("multiplexed signals without a multiplexor".into()));
        }
        // extended multiplexing: SG_MUL_VAL_ names each signal's multiplexor and its value ranges
        for &(i, v) in &muxed {
            let ext: Vec<&can_dbc::ExtendedMultiplex> = dbc
                .extended_multiplex
                .iter()
                .filter(|e| e.message_id == m.id && e.signal_name == short_names[i])
                .collect();
            let cond = if ext.is_empty() {
                let sel = multiplexor.unwrap_or(0);
                MuxCond {
                    selector: sel,
                    ranges: vec![(v, v)],
                }
            } else {
                let sel_name = &ext[0].multiplexor_signal_name;
                let sel = short_names.iter().position(|n| n == sel_name).ok_or_else(|| {
                    merr(format!("SG_MUL_VAL_ of {} names multiplexor {sel_name}, which the message does not have", short_names[i]))
                })?;
                let mut ranges = Vec::new();
                for e in &ext {
                    if &e.multiplexor_signal_name != sel_name {
                        return Err(merr(format!(
                            "signal {} is multiplexed by two signals",
                            short_names[i]
                        )));
                    }
                    ranges.extend(e.mappings.iter().map(|r| (r.min_value, r.max_value)));
                }
                MuxCond {
                    selector: sel,
                    ranges,
                }
            };
            if !signals[cond.selector].is_multiplexor || cond.selector == i {
                return Err(merr(format!(
                    "signal {} is multiplexed by {}, which is not a multiplexor",
                    short_names[i], short_names[cond.selector]
                )));
            }
            signals[i].mux = Some(cond);
        }
        // no circular or overlong multiplexor chains
        for (i, name) in short_names.iter().enumerate() {
            let (mut k, mut depth) = (i, 0);
            while let Some(c) = &signals[k].mux {
                depth += 1;
                if depth > MAX_MUX_DEPTH {
                    return Err(merr(format!(
                        "the multiplexor chain of signal {name} is circular or longer than {MAX_MUX_DEPTH}"
                    )));
                }
                k = c.selector;
            }
        }
        let counter = signals.iter().position(|s| s.role == Role::Counter);
        let checksum = signals.iter().position(|s| s.role == Role::Checksum);
        let tsc1 = match (counter, checksum) {
            (Some(c), Some(k)) => Some((c, k)),
            _ => {
                for s in signals.iter_mut() {
                    s.role = Role::Plain;
                    s.na_capable =
                        j1939 && na_capable(s.size, s.kind, s.role, s.scale, s.min, s.max);
                }
                None
            }
        };
        let mut template = [0u8; 64];
        let mut covered = [0u8; 64];
        for s in &signals {
            s.insert(&mut template, if s.na_capable { s.mask } else { 0 });
            s.insert(&mut covered, u64::MAX);
        }
        // Unused bits are 1 (J1939 convention).
        if j1939 {
            for (d, c) in template
                .iter_mut()
                .zip(covered.iter())
                .take(m.size as usize)
            {
                *d |= !c;
            }
        }
        out.push(MessageDef {
            name: msg_name.clone(),
            id,
            extended,
            size: m.size as u8,
            transmitter: m.transmitter.clone(),
            signals,
            multiplexor,
            tsc1,
            origin: origin.to_string(),
            j1939,
            template,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(sig: &str, size: u8) -> MessageDef {
        let text = format!("VERSION \"\"\n\nBS_:\n\nBU_: A\n\nBO_ 2566844672 M: {size} A\n{sig}\n");
        let mut v = parse_str_as(&text, "test", true).unwrap();
        v.remove(0)
    }

    #[test]
    fn exact_scales_print_as_decimals() {
        let s = Scale::new(0.05, 0.0);
        assert_eq!(s.to_phys(8160.0), 408.0);
        assert_eq!(
            format!("{}", Scale::new(0.01, -1.25).to_phys(126.0)),
            "0.01"
        );
        assert_eq!(Scale::new(0.001, 0.0).to_phys(3456.0), 3.456);
        assert!(matches!(
            Scale::new(0.4, 0.0),
            Scale::Rational { q: 5.0, p: 2.0, .. }
        ));
        assert!(matches!(Scale::new(1.0 / 3.0, 0.0), Scale::Float { .. }));
        assert_eq!(Scale::new(0.0078125, -256.0).to_raw(0.0), 32768.0);
    }

    #[test]
    fn intel_extract_insert_roundtrip_and_known_bits() {
        let m = one(" SG_ S : 12|10@1+ (1,0) [0|0] \"\" A", 8);
        let s = &m.signals[0];
        let mut d = [0u8; 64];
        s.insert(&mut d, 0x3FF);
        // bits 12..22: byte1 high nibble, byte2 all, nothing else.
        assert_eq!(&d[..4], &[0x00, 0xF0, 0x3F, 0x00]);
        assert_eq!(s.extract(&d), 0x3FF);
        s.insert(&mut d, 0x155);
        assert_eq!(s.extract(&d), 0x155);
    }

    #[test]
    fn insert_changes_exactly_the_signal_bits() {
        let mut rng = dogsync_base::rng::Rng::new(8);
        for _ in 0..3000 {
            let size = 1 + (rng.uniform() * 32.0) as u64;
            let start = (rng.uniform() * (64 - size + 1) as f64) as u64;
            let m = one(&format!(" SG_ S : {start}|{size}@1+ (1,0) [0|0] \"\" A"), 8);
            let s = &m.signals[0];
            let mut d = [0u8; 64];
            for b in d.iter_mut().take(8) {
                *b = (rng.uniform() * 256.0) as u8;
            }
            let before = u64::from_le_bytes(d[..8].try_into().unwrap());
            let raw = (rng.uniform() * 2f64.powi(size as i32)) as u64;
            s.insert(&mut d, raw);
            let after = u64::from_le_bytes(d[..8].try_into().unwrap());
            let field = s.mask << start;
            assert_eq!(after & !field, before & !field, "other bits untouched");
            assert_eq!((after & field) >> start, raw & s.mask);
            assert_eq!(s.extract(&d), raw & s.mask);
        }
    }

    #[test]
    fn motorola_matches_hand_layout() {
        // Motorola start bit 7 (MSB of byte 0), 16 bits: big-endian u16 in bytes 0..2.
        let m = one(" SG_ S : 7|16@0+ (1,0) [0|0] \"\" A", 8);
        let s = &m.signals[0];
        let mut d = [0u8; 64];
        d[0] = 0x12;
        d[1] = 0x34;
        assert_eq!(s.extract(&d), 0x1234);
        let mut e = [0u8; 64];
        s.insert(&mut e, 0xBEEF);
        assert_eq!(&e[..2], &[0xBE, 0xEF]);
        // Motorola 4 bits from start bit 3: low nibble of byte 0.
        let m = one(" SG_ S : 3|4@0+ (1,0) [0|0] \"\" A", 8);
        let mut d = [0u8; 64];
        d[0] = 0xA5;
        assert_eq!(m.signals[0].extract(&d), 0x5);
    }

    #[test]
    fn signed_and_not_available() {
        let m = one(" SG_ S : 0|8@1- (1,0) [0|0] \"\" A", 8);
        assert_eq!(m.signals[0].to_phys(0xFF), Some(-1.0));
        let m = one(" SG_ U : 0|8@1+ (1,0) [0|0] \"\" A", 8);
        assert_eq!(m.signals[0].to_phys(0xFF), None);
        assert_eq!(m.signals[0].to_phys(0xFE), Some(254.0));
        let m = one(" SG_ B : 0|3@1+ (1,0) [0|0] \"\" A", 8);
        assert_eq!(
            m.signals[0].to_phys(7),
            Some(7.0),
            "3-bit all ones is a value"
        );
        // A DBC range that includes the all-ones value makes it a value.
        let m = one(" SG_ F : 0|8@1+ (1,0) [0|255] \"\" A", 8);
        assert_eq!(m.signals[0].to_phys(0xFF), Some(255.0));
        let m = one(" SG_ F : 0|8@1+ (1,0) [0|250] \"\" A", 8);
        assert_eq!(m.signals[0].to_phys(0xFF), None);
    }

    #[test]
    fn fd_signal_beyond_8_bytes() {
        let m = one(" SG_ S : 100|20@1+ (1,0) [0|0] \"\" A", 16);
        let mut d = [0u8; 64];
        m.signals[0].insert(&mut d, 0xABCDE);
        assert_eq!(m.signals[0].extract(&d), 0xABCDE);
        let m = one(" SG_ S : 503|16@0+ (1,0) [0|0] \"\" A", 64);
        let mut d = [0u8; 64];
        m.signals[0].insert(&mut d, 0x1234);
        assert_eq!(&d[62..], &[0x12, 0x34]);
        assert_eq!(m.signals[0].extract(&d), 0x1234);
    }

    #[test]
    fn layout_errors_name_message_and_signal() {
        let text = "VERSION \"\"\n\nBS_:\n\nBU_: A\n\nBO_ 2566844672 M: 8 A\n SG_ Wide : 60|8@1+ (1,0) [0|0] \"\" A\n";
        let e = parse_str(text, "x.dbc").unwrap_err().to_string();
        assert!(
            e.contains("x.dbc") && e.contains("M") && e.contains("Wide"),
            "{e}"
        );
        let e = parse_str("BO_ garbage", "y.dbc").unwrap_err().to_string();
        assert!(e.contains("y.dbc"), "{e}");
    }

    #[test]
    fn a_parse_error_carries_the_parsers_error() {
        let text = "VERSION \"\"\n\nBS_:\n\nBU_: A\n\nBO_ x M: 8 A\n";
        let direct = can_dbc::Dbc::try_from(text).unwrap_err();
        let e = parse_str(text, "y.dbc").unwrap_err();
        assert_eq!(e.to_string(), format!("DBC y.dbc does not parse: {direct}"));
        match e {
            DbcError::Parse { origin, reason } => {
                assert_eq!(origin, "y.dbc");
                assert_eq!(reason, direct);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn range_and_width_checked_on_encode() {
        let m = one(" SG_ S : 0|8@1+ (0.4,0) [0|100] \"%\" A", 8);
        let s = &m.signals[0];
        assert_eq!(s.to_raw(50.0), Ok(125));
        assert!(s.to_raw(100.1).is_ok()); // within half a step
        assert_eq!(
            s.to_raw(101.0),
            Err(EncodeError::OutOfRange {
                value: 101.0,
                min: 0.0,
                max: 100.0
            })
        );
        assert_eq!(
            s.to_raw(101.0).unwrap_err().to_string(),
            "value 101 is outside the DBC range [0, 100]"
        );
        assert!(matches!(
            s.to_raw(f64::NAN),
            Err(EncodeError::NotFinite { value }) if value.is_nan()
        ));
        let m = one(" SG_ S : 0|8@1+ (1,0) [0|0] \"\" A", 8);
        assert_eq!(
            m.signals[0].to_raw(255.0),
            Err(EncodeError::NotAvailablePattern {
                value: 255.0,
                raw: 0xFF
            })
        );
        assert_eq!(
            m.signals[0].to_raw(256.0),
            Err(EncodeError::DoesNotFit {
                value: 256.0,
                raw: 256.0,
                bits: 8
            })
        );
        let m = one(" SG_ S : 0|8@1- (1,0) [0|0] \"\" A", 8);
        assert_eq!(m.signals[0].to_raw(-2.0), Ok(0xFE));
        assert!(m.signals[0].to_raw(-129.0).is_err());
    }

    const PLAIN: &str = "VERSION \"\"\n\nBS_:\n\nBU_: A\n\n";

    #[test]
    fn j1939_semantics_only_where_the_dbc_says_so() {
        let body = "BO_ 2566844672 M: 8 A\n SG_ Mode : 0|2@1+ (1,0) [0|0] \"\" A\n";
        let plain = parse_str(&format!("{PLAIN}{body}"), "t").unwrap();
        assert!(!plain[0].j1939 && !plain[0].signals[0].na_capable);
        assert_eq!(
            plain[0].signals[0].to_phys(3),
            Some(3.0),
            "all ones is a value without J1939"
        );
        assert_eq!(plain[0].template[1], 0, "unused bits 0 without J1939");
        let j = format!("{PLAIN}{body}BA_DEF_ \"ProtocolType\" STRING ;\nBA_DEF_DEF_ \"ProtocolType\" \"\";\nBA_ \"ProtocolType\" \"J1939\";\n");
        let j = parse_str(&j, "t").unwrap();
        assert!(j[0].j1939 && j[0].signals[0].na_capable);
        assert_eq!(j[0].signals[0].to_phys(3), None);
        let forced = parse_str_as(&format!("{PLAIN}{body}"), "t", true).unwrap();
        assert!(forced[0].j1939 && forced[0].signals[0].na_capable);
    }

    #[test]
    fn long_names_from_attributes() {
        let text = format!(
            "{PLAIN}BO_ 100 Short_Msg: 8 A\n SG_ Short_Sig : 0|8@1+ (1,0) [0|0] \"\" A\n\n\
BA_DEF_ BO_ \"SystemMessageLongSymbol\" STRING ;\nBA_DEF_ SG_ \"SystemSignalLongSymbol\" STRING ;\n\
BA_ \"SystemMessageLongSymbol\" BO_ 100 \"A_message_name_longer_than_32_characters\";\n\
BA_ \"SystemSignalLongSymbol\" SG_ 100 Short_Sig \"A_signal_name_longer_than_32_characters\";\n"
        );
        let m = parse_str(&text, "t").unwrap();
        assert_eq!(m[0].name, "A_message_name_longer_than_32_characters");
        assert_eq!(
            m[0].signals[0].name,
            "A_signal_name_longer_than_32_characters"
        );
    }

    #[test]
    fn extended_multiplexing_follows_sg_mul_val() {
        let text = format!(
            "{PLAIN}BO_ 2147483649 X: 8 A\n SG_ MUX_A M : 0|8@1+ (1,0) [0|0] \"\" A\n\
 SG_ MUX_B m2M : 8|8@1+ (1,0) [0|0] \"\" A\n SG_ b0 m0 : 16|8@1+ (1,0) [0|0] \"\" A\n\
 SG_ a1 m1 : 24|8@1+ (1,0) [0|0] \"\" A\n\n\
SG_MUL_VAL_ 2147483649 MUX_B MUX_A 2-2;\nSG_MUL_VAL_ 2147483649 b0 MUX_B 0-0, 5-7;\nSG_MUL_VAL_ 2147483649 a1 MUX_A 1-1;\n"
        );
        let m = &parse_str(&text, "t").unwrap()[0];
        let names = |d: [u8; 4]| -> Vec<&str> {
            let mut p = [0u8; 64];
            p[..4].copy_from_slice(&d);
            (0..m.signals.len())
                .filter(|&i| m.present(i, &p))
                .map(|i| m.signals[i].name.as_str())
                .collect()
        };
        assert_eq!(names([2, 6, 0, 0]), ["MUX_A", "MUX_B", "b0"]);
        assert_eq!(names([2, 0, 0, 0]), ["MUX_A", "MUX_B", "b0"]);
        assert_eq!(names([1, 6, 0, 0]), ["MUX_A", "a1"]);
        let mut p = [0u8; 64];
        p[0] = 2;
        p[1] = 3; // MUX_B = 3 selects nothing
        assert_eq!(
            m.unknown_mux(&p)
                .map(|(i, v)| (m.signals[i].name.as_str(), v)),
            Some(("MUX_B", 3))
        );
        p[0] = 9;
        assert_eq!(
            m.unknown_mux(&p)
                .map(|(i, v)| (m.signals[i].name.as_str(), v)),
            Some(("MUX_A", 9))
        );
    }

    #[test]
    fn sizes_that_are_not_can_lengths_travel_in_the_next_fd_length() {
        let m = parse_str(
            &format!("{PLAIN}BO_ 100 M10: 10 A\n SG_ S : 72|8@1+ (1,0) [0|0] \"\" A\n"),
            "t",
        )
        .unwrap();
        assert_eq!(m[0].size, 10);
        assert_eq!(frame_len(10), 12);
        assert_eq!(frame_len(8), 8);
        assert_eq!(frame_len(64), 64);
        assert!(parse_str(&format!("{PLAIN}BO_ 100 M: 65 A\n"), "t").is_err());
    }
}
