//! A CAN frame value: 11- or 29-bit identifier, up to 8 (classic) or 64 (FD) data bytes, RTR/error/FD flags.
//!
//! Plain `Copy` data, no I/O. Every constructor validates, so a `Frame` is always well-formed:
//! the identifier fits its width, the length is a legal CAN/CAN FD length, bytes past the length are zero.

/// Errors building a [`Frame`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The identifier does not fit its format (11 or 29 bits).
    #[error("identifier 0x{id:X} does not fit in {bits} bits")]
    IdTooLarge {
        /// The identifier.
        id: u32,
        /// Bits of its format (11 or 29).
        bits: u8,
    },
    /// More than 8 data bytes in a classic frame.
    #[error("{len} data bytes is too long for a classic CAN frame (max 8)")]
    ClassicTooLong {
        /// Data bytes given.
        len: usize,
    },
    /// A length CAN FD does not have.
    #[error("{len} data bytes is not a CAN FD length (0-8, 12, 16, 20, 24, 32, 48, 64)")]
    BadFdLength {
        /// Data bytes given.
        len: usize,
    },
    /// A remote request with a DLC above 8.
    #[error("remote request DLC {dlc} is larger than 8")]
    BadRtrDlc {
        /// The DLC given.
        dlc: u8,
    },
}

/// Maximum payload of a CAN FD frame.
pub const MAX_FD_LEN: usize = 64;
/// Largest 11-bit identifier.
pub const MAX_STD_ID: u32 = 0x7FF;
/// Largest 29-bit identifier.
pub const MAX_EXT_ID: u32 = 0x1FFF_FFFF;

/// Flag bits of a [`Frame`].
pub mod flags {
    /// 29-bit identifier.
    pub const EXTENDED: u8 = 0x01;
    /// Remote transmission request (classic only, no data).
    pub const RTR: u8 = 0x02;
    /// Error frame (id holds the error class bits, see linux/can/error.h).
    pub const ERROR: u8 = 0x04;
    /// CAN FD frame.
    pub const FD: u8 = 0x08;
    /// CAN FD bit-rate switch.
    pub const BRS: u8 = 0x10;
    /// CAN FD error-state indicator.
    pub const ESI: u8 = 0x20;
}

/// One CAN or CAN FD frame.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    id: u32,
    flags: u8,
    /// Payload length in bytes (0 for RTR).
    len: u8,
    /// DLC as sent: the requested length for RTR, the length otherwise.
    dlc: u8,
    data: [u8; MAX_FD_LEN],
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Frame(")?;
        if self.is_extended() {
            write!(f, "{:08X}", self.id)?;
        } else {
            write!(f, "{:03X}", self.id)?;
        }
        if self.is_error() {
            write!(f, " ERR")?;
        }
        if self.is_rtr() {
            write!(f, " RTR dlc={}", self.dlc)?;
        }
        if self.is_fd() {
            write!(f, " FD")?;
        }
        write!(f, " [")?;
        for (i, b) in self.data().iter().enumerate() {
            if i > 0 {
                write!(f, " ")?;
            }
            write!(f, "{b:02X}")?;
        }
        write!(f, "])")
    }
}

/// `true` if `len` is a legal CAN FD payload length.
pub fn is_fd_len(len: usize) -> bool {
    matches!(len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
}

const FD_DLC: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// CAN FD DLC of a payload length (the smallest DLC whose length holds `len` bytes; 15 above 64).
pub fn len_to_dlc(len: usize) -> u8 {
    FD_DLC.iter().position(|&l| l >= len).unwrap_or(15) as u8
}

impl Frame {
    fn build(id: u32, flags: u8, data: &[u8]) -> Frame {
        let mut d = [0u8; MAX_FD_LEN];
        d[..data.len()].copy_from_slice(data);
        Frame {
            id,
            flags,
            len: data.len() as u8,
            dlc: data.len() as u8,
            data: d,
        }
    }

    fn check_id(id: u32, extended: bool) -> Result<(), FrameError> {
        let (max, bits) = if extended {
            (MAX_EXT_ID, 29)
        } else {
            (MAX_STD_ID, 11)
        };
        if id > max {
            return Err(FrameError::IdTooLarge { id, bits });
        }
        Ok(())
    }

    /// Classic data frame with a 29-bit identifier.
    pub fn new_extended(id: u32, data: &[u8]) -> Result<Frame, FrameError> {
        Self::new(id, true, data)
    }

    /// Classic data frame with an 11-bit identifier.
    pub fn new_standard(id: u32, data: &[u8]) -> Result<Frame, FrameError> {
        Self::new(id, false, data)
    }

    /// Classic data frame.
    pub fn new(id: u32, extended: bool, data: &[u8]) -> Result<Frame, FrameError> {
        Self::check_id(id, extended)?;
        if data.len() > 8 {
            return Err(FrameError::ClassicTooLong { len: data.len() });
        }
        Ok(Self::build(
            id,
            if extended { flags::EXTENDED } else { 0 },
            data,
        ))
    }

    /// CAN FD data frame; `brs`/`esi` are the FD flags.
    pub fn new_fd(
        id: u32,
        extended: bool,
        data: &[u8],
        brs: bool,
        esi: bool,
    ) -> Result<Frame, FrameError> {
        Self::check_id(id, extended)?;
        if !is_fd_len(data.len()) {
            return Err(FrameError::BadFdLength { len: data.len() });
        }
        let mut f = flags::FD;
        if extended {
            f |= flags::EXTENDED;
        }
        if brs {
            f |= flags::BRS;
        }
        if esi {
            f |= flags::ESI;
        }
        Ok(Self::build(id, f, data))
    }

    /// Remote transmission request with the requested `dlc` (0..=8).
    pub fn new_remote(id: u32, extended: bool, dlc: u8) -> Result<Frame, FrameError> {
        Self::check_id(id, extended)?;
        if dlc > 8 {
            return Err(FrameError::BadRtrDlc { dlc });
        }
        let mut fr = Self::build(
            id,
            flags::RTR | if extended { flags::EXTENDED } else { 0 },
            &[],
        );
        fr.dlc = dlc;
        Ok(fr)
    }

    /// Error frame: `class` is the error class mask (29 bits, CAN_ERR_* of linux/can/error.h),
    /// `data` the up to 8 error detail bytes.
    pub fn new_error(class: u32, data: &[u8]) -> Result<Frame, FrameError> {
        Self::check_id(class, true)?;
        if data.len() > 8 {
            return Err(FrameError::ClassicTooLong { len: data.len() });
        }
        Ok(Self::build(class, flags::ERROR | flags::EXTENDED, data))
    }

    /// Identifier without flags (for error frames: the error class bits).
    #[inline]
    pub fn id(&self) -> u32 {
        self.id
    }
    /// 29-bit identifier?
    #[inline]
    pub fn is_extended(&self) -> bool {
        self.flags & flags::EXTENDED != 0
    }
    /// Remote transmission request?
    #[inline]
    pub fn is_rtr(&self) -> bool {
        self.flags & flags::RTR != 0
    }
    /// Error frame?
    #[inline]
    pub fn is_error(&self) -> bool {
        self.flags & flags::ERROR != 0
    }
    /// CAN FD frame?
    #[inline]
    pub fn is_fd(&self) -> bool {
        self.flags & flags::FD != 0
    }
    /// CAN FD bit-rate switch flag.
    #[inline]
    pub fn brs(&self) -> bool {
        self.flags & flags::BRS != 0
    }
    /// CAN FD error-state-indicator flag.
    #[inline]
    pub fn esi(&self) -> bool {
        self.flags & flags::ESI != 0
    }
    /// `true` for an ordinary data frame (not RTR, not error).
    #[inline]
    pub fn is_data(&self) -> bool {
        self.flags & (flags::RTR | flags::ERROR) == 0
    }
    /// All flag bits (see [`flags`]).
    #[inline]
    pub fn flags(&self) -> u8 {
        self.flags
    }
    /// Payload bytes (empty for RTR).
    #[inline]
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
    /// The whole 64-byte buffer, zero past [`Frame::len`].
    #[inline]
    pub fn padded(&self) -> &[u8; MAX_FD_LEN] {
        &self.data
    }
    /// Payload length in bytes.
    #[inline]
    pub fn len(&self) -> usize {
        self.len as usize
    }
    /// No payload bytes?
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// DLC: payload length, or the requested length of an RTR.
    #[inline]
    pub fn dlc(&self) -> u8 {
        self.dlc
    }
    /// Replace the payload keeping id and flags; the length must be legal for the frame kind.
    pub fn with_data(&self, data: &[u8]) -> Result<Frame, FrameError> {
        if self.is_fd() {
            Frame::new_fd(self.id, self.is_extended(), data, self.brs(), self.esi())
        } else if self.is_error() {
            Frame::new_error(self.id, data)
        } else {
            Frame::new(self.id, self.is_extended(), data)
        }
    }
    /// Mutable payload bytes (length fixed).
    #[inline]
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..self.len as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dlc_of_lengths() {
        assert_eq!(len_to_dlc(8), 8);
        assert_eq!(len_to_dlc(12), 9);
        assert_eq!(len_to_dlc(64), 15);
    }

    #[test]
    fn constructors_validate_ids_and_lengths() {
        assert!(Frame::new_standard(0x7FF, &[1]).is_ok());
        assert_eq!(
            Frame::new_standard(0x800, &[]),
            Err(FrameError::IdTooLarge {
                id: 0x800,
                bits: 11
            })
        );
        assert!(Frame::new_extended(0x1FFF_FFFF, &[0; 8]).is_ok());
        assert!(Frame::new_extended(0x2000_0000, &[]).is_err());
        assert_eq!(
            Frame::new_extended(1, &[0; 9]),
            Err(FrameError::ClassicTooLong { len: 9 })
        );
        assert!(Frame::new_fd(1, true, &[0; 12], true, false).is_ok());
        assert_eq!(
            Frame::new_fd(1, true, &[0; 13], false, false),
            Err(FrameError::BadFdLength { len: 13 })
        );
        assert!(Frame::new_remote(1, false, 9).is_err());
    }

    #[test]
    fn accessors_report_what_was_built() {
        let f = Frame::new_fd(0x123, false, &[0xAA; 64], true, true).unwrap();
        assert!(f.is_fd() && f.brs() && f.esi() && !f.is_extended());
        assert_eq!(f.len(), 64);
        assert_eq!(f.data()[63], 0xAA);
        let r = Frame::new_remote(0x10, true, 5).unwrap();
        assert!(r.is_rtr() && r.is_empty());
        assert_eq!(r.dlc(), 5);
        let e = Frame::new_error(0x20, &[0, 4, 0, 0, 0, 0, 0, 0]).unwrap();
        assert!(e.is_error() && !e.is_data());
        let d = Frame::new_extended(0x0CFF1080, &[1, 2, 3]).unwrap();
        assert_eq!(d.padded()[3..], [0u8; 61]);
        assert_eq!(d.with_data(&[9; 8]).unwrap().data(), &[9; 8]);
    }

    #[test]
    fn every_fd_length_is_accepted_exactly_once() {
        let ok: Vec<usize> = (0..=64).filter(|&n| is_fd_len(n)).collect();
        assert_eq!(
            ok,
            vec![0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]
        );
    }
}
