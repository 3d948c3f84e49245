//! SAE J1939 identifiers (priority, PGN, PDU1/PDU2, DA, SA), the TSC1-style counter/checksum, and the
//! address claim (J1939-81, PGN 60928) as a sans-IO state machine.
//!
//! Implemented here rather than with the `j1939` crate, which is GPL-3.0-only (docs/can.md, "Licence choice for J1939").
//! Every function is total: no input makes it panic.

use super::frame::Frame;
use std::time::Duration;

/// Errors of the J1939 layer.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum J1939Error {
    /// A priority outside 0..=7.
    #[error("priority {0} is out of range 0..=7")]
    Priority(u8),
    /// A PGN wider than 18 bits.
    #[error("PGN 0x{0:X} is out of range (18 bits)")]
    Pgn(u32),
    /// A PDU1 PGN whose low byte is not 0.
    #[error("PGN 0x{pgn:X} is PDU1 (PF < 240), so its low byte must be 0, not 0x{low:02X}")]
    Pdu1LowByte {
        /// The PGN.
        pgn: u32,
        /// Its low byte.
        low: u8,
    },
    /// A destination address on a PDU2 (broadcast) PGN.
    #[error("PGN 0x{pgn:X} is PDU2 (broadcast), it cannot take destination address 0x{da:02X}")]
    Pdu2Destination {
        /// The PGN.
        pgn: u32,
        /// The destination address.
        da: u8,
    },
    /// A preferred address that cannot be claimed (0xFE, 0xFF).
    #[error("preferred address 0x{0:02X} cannot be claimed: 0xFE is the null and 0xFF the global address (a claimable address is 0x00–0xFD)")]
    NotClaimable(u8),
}

/// PGN of the address claimed / cannot claim message.
pub const PGN_ADDRESS_CLAIMED: u32 = 0xEE00;
/// PGN of the request message.
pub const PGN_REQUEST: u32 = 0xEA00;
/// Global (broadcast) destination address.
pub const ADDR_GLOBAL: u8 = 0xFF;
/// The null address, used by a node that could not claim one.
pub const ADDR_NULL: u8 = 0xFE;

/// A 29-bit J1939 identifier. Any `u32` maps to one (bits above 28 are dropped).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Id(u32);

impl Id {
    /// Interpret the low 29 bits of `raw`; never fails, never panics.
    #[inline]
    pub fn from_raw(raw: u32) -> Id {
        Id(raw & 0x1FFF_FFFF)
    }

    /// Build from parts. For a PDU1 PGN (PF < 240) `da` goes into PS; for PDU2 `da` must be 0xFF
    /// (broadcast) or equal to the PGN's group extension.
    pub fn new(priority: u8, pgn: u32, da: u8, sa: u8) -> Result<Id, J1939Error> {
        if priority > 7 {
            return Err(J1939Error::Priority(priority));
        }
        if pgn > 0x3FFFF {
            return Err(J1939Error::Pgn(pgn));
        }
        let pf = (pgn >> 8) & 0xFF;
        let ps = if pf < 240 {
            if pgn & 0xFF != 0 {
                return Err(J1939Error::Pdu1LowByte {
                    pgn,
                    low: (pgn & 0xFF) as u8,
                });
            }
            da as u32
        } else {
            if da != ADDR_GLOBAL && da as u32 != pgn & 0xFF {
                return Err(J1939Error::Pdu2Destination { pgn, da });
            }
            pgn & 0xFF
        };
        Ok(Id(((priority as u32) << 26)
            | ((pgn & 0x3FF00) << 8)
            | (ps << 8)
            | sa as u32))
    }

    /// The 29-bit value.
    #[inline]
    pub fn raw(self) -> u32 {
        self.0
    }
    /// Priority 0 (highest) ..= 7.
    #[inline]
    pub fn priority(self) -> u8 {
        (self.0 >> 26) as u8 & 7
    }
    /// Extended data page bit.
    #[inline]
    pub fn edp(self) -> bool {
        self.0 & (1 << 25) != 0
    }
    /// Data page bit.
    #[inline]
    pub fn dp(self) -> bool {
        self.0 & (1 << 24) != 0
    }
    /// PDU format byte.
    #[inline]
    pub fn pf(self) -> u8 {
        (self.0 >> 16) as u8
    }
    /// PDU specific byte (DA for PDU1, group extension for PDU2).
    #[inline]
    pub fn ps(self) -> u8 {
        (self.0 >> 8) as u8
    }
    /// Source address.
    #[inline]
    pub fn sa(self) -> u8 {
        self.0 as u8
    }
    /// PDU1 (destination-specific, PF < 240)?
    #[inline]
    pub fn is_pdu1(self) -> bool {
        self.pf() < 240
    }
    /// Parameter group number (18 bits; for PDU1 the DA byte is zero).
    #[inline]
    pub fn pgn(self) -> u32 {
        let pgn = (self.0 >> 8) & 0x3FFFF;
        if self.is_pdu1() {
            pgn & 0x3FF00
        } else {
            pgn
        }
    }
    /// Destination address: the PS byte for PDU1, global (0xFF) for PDU2.
    #[inline]
    pub fn da(self) -> u8 {
        if self.is_pdu1() {
            self.ps()
        } else {
            ADDR_GLOBAL
        }
    }
    /// The same identifier with another source address.
    #[inline]
    pub fn with_sa(self, sa: u8) -> Id {
        Id((self.0 & !0xFF) | sa as u32)
    }
}

/// TSC1-style checksum (J1939-71 SPN 4207) over bytes 0–6, the counter and the four id bytes:
/// `s = b0+…+b6 + counter + id0+id1+id2+id3; (((s >> 6) & 3) + (s >> 3) + s) & 7`.
/// Bytes missing from a short `data` count as 0.
#[inline]
pub fn tsc1_checksum(id: u32, data: &[u8], counter: u8) -> u8 {
    let mut s: u32 = data.iter().take(7).map(|&b| b as u32).sum();
    s += (counter & 0xF) as u32;
    s += id.to_le_bytes().iter().map(|&b| b as u32).sum::<u32>();
    ((((s >> 6) & 3) + (s >> 3) + s) & 7) as u8
}

/// A 64-bit J1939 NAME (J1939-81). Lower value = higher claim priority.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Name(pub u64);

impl Name {
    /// Assemble a NAME from its fields; each is masked to its width.
    #[allow(clippy::too_many_arguments)]
    pub fn from_fields(
        arbitrary_address_capable: bool,
        industry_group: u8,
        vehicle_system_instance: u8,
        vehicle_system: u8,
        function: u8,
        function_instance: u8,
        ecu_instance: u8,
        manufacturer_code: u16,
        identity_number: u32,
    ) -> Name {
        Name(
            ((arbitrary_address_capable as u64) << 63)
                | (((industry_group & 7) as u64) << 60)
                | (((vehicle_system_instance & 0xF) as u64) << 56)
                | (((vehicle_system & 0x7F) as u64) << 49)
                | ((function as u64) << 40)
                | (((function_instance & 0x1F) as u64) << 35)
                | (((ecu_instance & 7) as u64) << 32)
                | (((manufacturer_code & 0x7FF) as u64) << 21)
                | ((identity_number & 0x1F_FFFF) as u64),
        )
    }
    /// Arbitrary-address-capable bit (may pick another address on contention).
    pub fn arbitrary_address_capable(self) -> bool {
        self.0 >> 63 != 0
    }
    /// Identity number (21 bits).
    pub fn identity_number(self) -> u32 {
        (self.0 & 0x1F_FFFF) as u32
    }
    /// Manufacturer code (11 bits).
    pub fn manufacturer_code(self) -> u16 {
        ((self.0 >> 21) & 0x7FF) as u16
    }
    /// Function (8 bits).
    pub fn function(self) -> u8 {
        (self.0 >> 40) as u8
    }
}

/// State of an [`AddressClaimer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClaimState {
    /// `start` not yet called.
    Idle,
    /// Claim sent for `addr` at `since`; contention window (250 ms) open.
    Claiming {
        /// The address being claimed.
        addr: u8,
        /// When the claim was sent.
        since: Duration,
    },
    /// Address held.
    Claimed(u8),
    /// Lost every candidate address; sent Cannot Claim from the null address.
    CannotClaim,
}

/// Address claim procedure of one NAME (J1939-81) as a sans-IO state machine: feed it received frames
/// and the time, send what it returns (from [`AddressClaimer::handle`] at once, from
/// [`AddressClaimer::poll`] when due).
///
/// It keeps the claimants of the other addresses (the NAME last heard claiming each), so that an
/// alternative address is one nobody holds (else one a lower-priority NAME holds, never a
/// higher-priority one's): cleared at [`AddressClaimer::start`] and by a global request for the
/// address claim (every node answers it again), an entry freed when its NAME claims another address
/// or cannot claim. Reserved addresses ([`AddressClaimer::reserve`], e.g. the gearbox I/O unit's) are
/// never taken as alternatives.
#[derive(Debug, Clone)]
pub struct AddressClaimer {
    name: Name,
    preferred: u8,
    /// Candidate addresses tried in order when arbitrary-address capable.
    range: (u8, u8),
    state: ClaimState,
    /// The NAME last heard claiming each address (other NAMEs than ours).
    claimants: [Option<Name>; 256],
    /// Addresses never taken as alternatives.
    reserved: [bool; 256],
    /// A frame to send at a later time (the delayed Cannot Claim answer to a request).
    pending: Option<(Duration, Frame)>,
    /// Pseudo-random state for the Cannot Claim delay (seeded by the NAME).
    rand: u64,
}

/// Contention window after sending a claim.
pub const CLAIM_TIMEOUT: Duration = Duration::from_millis(250);

/// Longest delay of a Cannot Claim sent in answer to a request (J1939-81: a pseudo-random delay of
/// 0 to 153 ms, i.e. 0…255 × 0.6 ms, so that several nodes without an address do not collide).
pub const CANNOT_CLAIM_MAX_DELAY: Duration = Duration::from_micros(255 * 600);

fn claim_frame(name: Name, sa: u8) -> Frame {
    let id = Id::new(6, PGN_ADDRESS_CLAIMED, ADDR_GLOBAL, sa)
        .map(Id::raw)
        .unwrap_or(0x18EEFF00 | sa as u32);
    // The id is at most 29 bits and the data 8 bytes, so this cannot fail; fall back defensively.
    Frame::new_extended(id, &name.0.to_le_bytes()).unwrap_or_else(|_| {
        Frame::new_extended(0x18EEFFFE, &[0; 8]).expect("constant frame is valid")
    })
}

impl AddressClaimer {
    /// Claim `preferred` for `name`. If the NAME is arbitrary-address capable, addresses
    /// `range.0..=range.1` are tried next on contention (J1939 suggests 128..=247; 0xFE/0xFF in the
    /// range are skipped). A preferred address of 0xFE (null) or 0xFF (global) is an error.
    pub fn new(name: Name, preferred: u8, range: (u8, u8)) -> Result<AddressClaimer, J1939Error> {
        if preferred == ADDR_NULL || preferred == ADDR_GLOBAL {
            return Err(J1939Error::NotClaimable(preferred));
        }
        let mut reserved = [false; 256];
        reserved[ADDR_NULL as usize] = true;
        reserved[ADDR_GLOBAL as usize] = true;
        Ok(AddressClaimer {
            name,
            preferred,
            range,
            state: ClaimState::Idle,
            claimants: [None; 256],
            reserved,
            pending: None,
            // seeded by the NAME (splitmix64, non-zero): different NAMEs, different delays
            rand: {
                let mut z = name.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                (z ^ (z >> 31)) | 1
            },
        })
    }

    /// Never take these addresses as alternatives after losing the preferred one (e.g. the
    /// addresses of the gearbox I/O unit, the shift console and the engine).
    pub fn reserve(&mut self, addrs: &[u8]) {
        for &a in addrs {
            self.reserved[a as usize] = true;
        }
    }

    /// The next pseudo-random delay of a Cannot Claim answer: 0…255 × 0.6 ms (xorshift64).
    fn cannot_claim_delay(&mut self) -> Duration {
        let mut x = self.rand;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.rand = x;
        Duration::from_micros((x >> 56) * 600)
    }

    /// Current state.
    pub fn state(&self) -> ClaimState {
        self.state
    }

    /// The address we hold or are claiming, if any.
    pub fn address(&self) -> Option<u8> {
        match self.state {
            ClaimState::Claiming { addr, .. } | ClaimState::Claimed(addr) => Some(addr),
            _ => None,
        }
    }

    /// May the application transmit now? Addresses 0–127 and 248–253 may send right after the
    /// claim; others only after the 250 ms contention window (J1939-81 §4.5.2).
    pub fn may_transmit(&self) -> bool {
        match self.state {
            ClaimState::Claimed(_) => true,
            ClaimState::Claiming { addr, .. } => addr <= 127 || (248..=253).contains(&addr),
            _ => false,
        }
    }

    /// Begin: returns the Address Claimed frame to send.
    pub fn start(&mut self, now: Duration) -> Frame {
        self.claimants = [None; 256];
        self.pending = None;
        self.state = ClaimState::Claiming {
            addr: self.preferred,
            since: now,
        };
        claim_frame(self.name, self.preferred)
    }

    /// Advance time: finishes the contention window; returns a delayed frame that is due (the
    /// Cannot Claim answer to a request), to send now.
    pub fn poll(&mut self, now: Duration) -> Option<Frame> {
        if let ClaimState::Claiming { addr, since } = self.state {
            if now.saturating_sub(since) >= CLAIM_TIMEOUT {
                self.state = ClaimState::Claimed(addr);
            }
        }
        match self.pending {
            Some((due, f)) if now >= due => {
                self.pending = None;
                Some(f)
            }
            _ => None,
        }
    }

    /// When [`AddressClaimer::poll`] has a delayed frame to send, if it has one.
    pub fn due(&self) -> Option<Duration> {
        self.pending.map(|(t, _)| t)
    }

    /// Who claimed `addr` last (another NAME than ours), as far as this claimer heard.
    pub fn claimant(&self, addr: u8) -> Option<Name> {
        self.claimants[addr as usize]
    }

    /// Is `a` a usable alternative: in range terms free of reservations and of higher-priority
    /// claimants; `free_only`: nobody claims it.
    fn usable(&self, a: u8, free_only: bool) -> bool {
        if self.reserved[a as usize] {
            return false;
        }
        match self.claimants[a as usize] {
            None => true,
            Some(n) => !free_only && self.name < n,
        }
    }

    fn next_candidate(&self, after: u8) -> Option<u8> {
        let (lo, hi) = self.range;
        if lo > hi {
            return None;
        }
        let start = if (lo..=hi).contains(&after) {
            after as u32 + 1
        } else {
            lo as u32
        };
        let order = || {
            (start..=hi as u32)
                .chain(lo as u32..start.min(hi as u32 + 1))
                .map(|a| a as u8)
                .filter(move |&a| a != after)
        };
        // a free address first; else one a lower-priority NAME holds (it has to move)
        order()
            .find(|&a| self.usable(a, true))
            .or_else(|| order().find(|&a| self.usable(a, false)))
    }

    fn cannot_claim(&mut self) -> Frame {
        self.state = ClaimState::CannotClaim;
        claim_frame(self.name, ADDR_NULL)
    }

    /// Handle one received frame; returns a frame to send in response, if any.
    /// Reacts to Address Claimed (contention) and Request for PGN 60928.
    pub fn handle(&mut self, now: Duration, frame: &Frame) -> Option<Frame> {
        if !frame.is_extended() || !frame.is_data() {
            return None;
        }
        let id = Id::from_raw(frame.id());
        match id.pgn() {
            PGN_REQUEST => {
                let d = frame.data();
                if d.len() < 3 {
                    return None;
                }
                let requested = d[0] as u32 | (d[1] as u32) << 8 | (d[2] as u32) << 16;
                let for_us = id.da() == ADDR_GLOBAL || Some(id.da()) == self.address();
                if requested != PGN_ADDRESS_CLAIMED || !for_us {
                    return None;
                }
                if id.da() == ADDR_GLOBAL {
                    // every node answers a global request again: the table is rebuilt from that
                    self.claimants = [None; 256];
                }
                match self.state {
                    ClaimState::Idle => None,
                    ClaimState::CannotClaim => {
                        // J1939-81: after a pseudo-random delay of 0–153 ms (sent by `poll`)
                        if self.pending.is_none() {
                            let due = now + self.cannot_claim_delay();
                            self.pending = Some((due, claim_frame(self.name, ADDR_NULL)));
                        }
                        None
                    }
                    ClaimState::Claiming { addr, .. } | ClaimState::Claimed(addr) => {
                        Some(claim_frame(self.name, addr))
                    }
                }
            }
            PGN_ADDRESS_CLAIMED => {
                let d = frame.data();
                if d.len() < 8 {
                    return None;
                }
                let mut b = [0u8; 8];
                b.copy_from_slice(&d[..8]);
                let other = Name(u64::from_le_bytes(b));
                let sa = id.sa();
                if other == self.name {
                    return None; // our own claim looped back
                }
                // a NAME that claims an address (or cannot claim one) no longer holds its old one
                for c in self.claimants.iter_mut() {
                    if *c == Some(other) {
                        *c = None;
                    }
                }
                if sa == ADDR_NULL {
                    return None;
                }
                let ours = self.address();
                if ours != Some(sa) || other < self.name {
                    self.claimants[sa as usize] = Some(other);
                }
                let ours = ours?;
                if sa != ours {
                    return None;
                }
                if self.name < other {
                    // We win: defend the address by repeating our claim.
                    return Some(claim_frame(self.name, ours));
                }
                // We lose this address.
                if self.name.arbitrary_address_capable() {
                    if let Some(next) = self.next_candidate(ours) {
                        self.state = ClaimState::Claiming {
                            addr: next,
                            since: now,
                        };
                        return Some(claim_frame(self.name, next));
                    }
                }
                Some(self.cannot_claim())
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contract_ids_decompose_as_the_contract_says() {
        // (raw, priority, pgn, da, sa)
        let cases = [
            (0x0CF00400, 3, 61444, 0xFF, 0x00), // EEC1
            (0x18FEF100, 6, 65265, 0xFF, 0x00), // CCVS1
            (0x0C010305, 3, 256, 0x03, 0x05),   // TC1: PDU1 to DA 0x03
            (0x0CF00203, 3, 61442, 0xFF, 0x03), // ETC1
            (0x18F00503, 6, 61445, 0xFF, 0x03), // ETC2
            (0x0CFF1080, 3, 0xFF10, 0xFF, 0x80),
            (0x0CFF1180, 3, 0xFF11, 0xFF, 0x80),
            (0x0CFF2003, 3, 0xFF20, 0xFF, 0x03),
            (0x18FF2103, 6, 0xFF21, 0xFF, 0x03),
            (0x18EEFF03, 6, 60928, 0xFF, 0x03), // address claim to global
        ];
        for (raw, pri, pgn, da, sa) in cases {
            let id = Id::from_raw(raw);
            assert_eq!(
                (id.priority(), id.pgn(), id.da(), id.sa()),
                (pri, pgn, da, sa),
                "{raw:08X}"
            );
            assert_eq!(Id::new(pri, pgn, da, sa).unwrap().raw(), raw, "{raw:08X}");
        }
    }

    #[test]
    fn new_rejects_bad_parts() {
        assert_eq!(Id::new(8, 0xFF10, 0xFF, 0), Err(J1939Error::Priority(8)));
        assert_eq!(Id::new(0, 0x40000, 0xFF, 0), Err(J1939Error::Pgn(0x40000)));
        assert!(matches!(
            Id::new(0, 0x0101, 3, 0),
            Err(J1939Error::Pdu1LowByte { .. })
        ));
        assert!(matches!(
            Id::new(0, 0xFF10, 3, 0),
            Err(J1939Error::Pdu2Destination { .. })
        ));
    }

    #[test]
    fn from_raw_is_total_and_roundtrips_on_random_input() {
        let mut rng = dogsync_base::rng::Rng::new(7);
        for _ in 0..100_000 {
            let raw = (rng.uniform() * 4_294_967_296.0) as u32;
            let id = Id::from_raw(raw);
            assert_eq!(id.raw(), raw & 0x1FFF_FFFF);
            // Reassembling from the parts gives the same identifier.
            let again = Id::new(
                id.priority(),
                id.pgn() | ((id.edp() as u32) << 17),
                id.da(),
                id.sa(),
            );
            if let Ok(a) = again {
                assert_eq!(a.raw() & !(1 << 25), id.raw() & !(1 << 25));
            }
            assert!(id.pgn() <= 0x3FFFF);
        }
        for raw in [0, u32::MAX, 0x1FFF_FFFF, 0x2000_0000] {
            let _ = (Id::from_raw(raw).pgn(), Id::from_raw(raw).da());
        }
    }

    #[test]
    fn tsc1_checksum_matches_hand_computation() {
        // GBX_SENSORS example bytes from the contract: s = 435 + 411 = 846 -> (1 + 105 + 846) & 7 = 0.
        let data = [0xA0, 0x0F, 0x00, 0x00, 0xE0, 0x1F, 0x00];
        assert_eq!(tsc1_checksum(0x0CFF1080, &data, 5), 0);
        // s = 0+counter 1 + id bytes (0x03+0x20+0xFF+0x0C = 302) = 303: (0 + 37 + 303) & 7 = 340 & 7 = 4.
        assert_eq!(tsc1_checksum(0x0CFF2003, &[0; 7], 1), 4);
    }

    fn name(v: u64, arbitrary: bool) -> Name {
        Name(v | ((arbitrary as u64) << 63))
    }

    fn claim_from(n: Name, sa: u8) -> Frame {
        claim_frame(n, sa)
    }

    #[test]
    fn claim_without_contention_completes_after_250ms() {
        let mut c = AddressClaimer::new(name(1000, false), 0x03, (128, 247)).unwrap();
        let f = c.start(Duration::ZERO);
        assert_eq!(f.id(), 0x18EEFF03);
        assert_eq!(f.data(), &1000u64.to_le_bytes());
        assert!(c.may_transmit()); // address 3 < 128 may send at once
        assert_eq!(c.poll(Duration::from_millis(249)), None);
        assert!(matches!(c.state(), ClaimState::Claiming { addr: 3, .. }));
        assert_eq!(c.poll(Duration::from_millis(250)), None);
        assert_eq!(c.state(), ClaimState::Claimed(3));
    }

    #[test]
    fn contention_lower_name_wins() {
        // We have the higher-priority (lower) NAME: defend.
        let mut c = AddressClaimer::new(name(10, false), 0x03, (128, 247)).unwrap();
        c.start(Duration::ZERO);
        let resp = c.handle(Duration::from_millis(5), &claim_from(name(20, false), 0x03));
        assert_eq!(resp.map(|f| f.id()), Some(0x18EEFF03));
        assert!(matches!(c.state(), ClaimState::Claiming { addr: 3, .. }));

        // We have the lower priority, not arbitrary capable: cannot claim from 0xFE.
        let mut c = AddressClaimer::new(name(30, false), 0x03, (128, 247)).unwrap();
        c.start(Duration::ZERO);
        let resp = c
            .handle(Duration::from_millis(5), &claim_from(name(20, false), 0x03))
            .unwrap();
        assert_eq!(resp.id(), 0x18EEFFFE);
        assert_eq!(c.state(), ClaimState::CannotClaim);
        assert!(!c.may_transmit());
    }

    #[test]
    fn arbitrary_capable_moves_to_a_free_address() {
        let mut c = AddressClaimer::new(name(30, true), 0x03, (128, 130)).unwrap();
        c.start(Duration::ZERO);
        // Someone stronger already holds 128.
        assert_eq!(
            c.handle(Duration::from_millis(1), &claim_from(name(5, false), 128)),
            None
        );
        let resp = c
            .handle(Duration::from_millis(2), &claim_from(name(20, false), 0x03))
            .unwrap();
        assert_eq!(Id::from_raw(resp.id()).sa(), 129);
        // Lose 129 too -> 130; lose 130 -> nothing left -> cannot claim.
        let resp = c
            .handle(Duration::from_millis(3), &claim_from(name(21, false), 129))
            .unwrap();
        assert_eq!(Id::from_raw(resp.id()).sa(), 130);
        let resp = c
            .handle(Duration::from_millis(4), &claim_from(name(22, false), 130))
            .unwrap();
        assert_eq!(Id::from_raw(resp.id()).sa(), ADDR_NULL);
        assert_eq!(c.state(), ClaimState::CannotClaim);
    }

    #[test]
    fn answers_request_for_address_claim_and_ignores_own_echo() {
        let mut c = AddressClaimer::new(name(10, false), 0x03, (128, 247)).unwrap();
        let own = c.start(Duration::ZERO);
        assert_eq!(c.handle(Duration::from_millis(1), &own), None);
        assert_eq!(c.poll(Duration::from_secs(1)), None);
        let req = Frame::new_extended(0x18EAFF00, &[0x00, 0xEE, 0x00]).unwrap();
        assert_eq!(
            c.handle(Duration::from_secs(1), &req).map(|f| f.id()),
            Some(0x18EEFF03)
        );
        // A request for another PGN is not ours to answer.
        let req = Frame::new_extended(0x18EAFF00, &[0x00, 0xFE, 0x00]).unwrap();
        assert_eq!(c.handle(Duration::from_secs(1), &req), None);
        // After claiming, a weaker contender makes us defend, staying on 3.
        let resp = c.handle(Duration::from_secs(2), &claim_from(name(99, false), 3));
        assert_eq!(resp.map(|f| f.id()), Some(0x18EEFF03));
        assert_eq!(c.state(), ClaimState::Claimed(3));
    }

    #[test]
    fn null_and_global_preferred_addresses_are_refused() {
        for a in [ADDR_NULL, ADDR_GLOBAL] {
            let e = AddressClaimer::new(name(10, true), a, (128, 247)).unwrap_err();
            assert_eq!(e, J1939Error::NotClaimable(a));
            assert!(e.to_string().contains(&format!("0x{a:02X}")), "{e}");
        }
        let mut c = AddressClaimer::new(name(10, true), 0xFD, (250, 255)).unwrap();
        assert_eq!(c.start(Duration::ZERO).id(), 0x18EEFFFD);
        // Losing 0xFD (253): 0xFE/0xFF in the range are skipped, 250…252 tried, then none is left.
        let mut got = Vec::new();
        // (each address taken by another higher-priority ECU)
        for (k, lost) in [0xFDu8, 250, 251, 252].into_iter().enumerate() {
            let t = Duration::from_millis(k as u64 + 1);
            let r = c
                .handle(t, &claim_from(name(1 + k as u64, false), lost))
                .unwrap();
            got.push(Id::from_raw(r.id()).sa());
        }
        assert_eq!(got, [250, 251, 252, ADDR_NULL]);
        assert_eq!(c.state(), ClaimState::CannotClaim);
    }

    #[test]
    fn cannot_claim_answers_a_request_after_a_pseudo_random_delay_up_to_153_ms() {
        let mut c = AddressClaimer::new(name(30, false), 0x03, (128, 247)).unwrap();
        c.start(Duration::ZERO);
        // lost at once (not arbitrary capable): the Cannot Claim after contention goes out at once
        let r = c.handle(Duration::from_millis(5), &claim_from(name(20, false), 0x03));
        assert_eq!(r.map(|f| f.id()), Some(0x18EEFFFE));
        let req = Frame::new_extended(0x18EAFF10, &[0x00, 0xEE, 0x00]).unwrap();
        let mut delays = Vec::new();
        let mut t = Duration::from_secs(1);
        for _ in 0..200 {
            assert_eq!(c.handle(t, &req), None, "not at once");
            // a second request before the answer does not add a second answer
            assert_eq!(c.handle(t, &req), None);
            let due = c.due().expect("scheduled");
            let d = due - t;
            assert!(d <= CANNOT_CLAIM_MAX_DELAY, "{d:?}");
            if d > Duration::ZERO {
                assert_eq!(c.poll(due - Duration::from_micros(1)), None);
            }
            let f = c.poll(due).expect("due");
            assert_eq!((f.id(), f.data()), (0x18EEFFFE, &30u64.to_le_bytes()[..]));
            assert_eq!(c.poll(due + Duration::from_millis(200)), None, "once");
            delays.push(d.as_micros() as u64);
            t = due + Duration::from_millis(500);
        }
        assert_eq!(CANNOT_CLAIM_MAX_DELAY, Duration::from_micros(153_000));
        let (lo, hi) = (delays.iter().min().unwrap(), delays.iter().max().unwrap());
        assert!(
            *lo < 20_000 && *hi > 130_000,
            "spread over 0–153 ms: {lo} … {hi} µs"
        );
        assert!(delays.iter().all(|d| d % 600 == 0), "multiples of 0.6 ms");
        // another NAME draws another sequence
        let first = |n: u64| {
            let mut c = AddressClaimer::new(name(n, false), 0x03, (128, 247)).unwrap();
            c.start(Duration::ZERO);
            c.handle(Duration::from_millis(5), &claim_from(name(20, false), 0x03));
            c.handle(Duration::from_secs(1), &req);
            c.due().unwrap() - Duration::from_secs(1)
        };
        assert_eq!(first(30).as_micros() as u64, delays[0]);
        let mut other: Vec<Duration> = (40..60).map(first).collect();
        other.sort();
        other.dedup();
        assert!(
            other.len() >= 10,
            "20 NAMEs, {} distinct first delays",
            other.len()
        );
    }

    #[test]
    fn alternatives_skip_reserved_and_claimed_addresses_and_the_table_follows_moves() {
        let mut c = AddressClaimer::new(name(30, true), 0x03, (128, 247)).unwrap();
        c.reserve(&[0x80]);
        c.start(Duration::ZERO);
        // a stronger NAME sits on 0x81, a weaker one on 0x82
        c.handle(Duration::from_millis(1), &claim_from(name(5, false), 0x81));
        c.handle(Duration::from_millis(1), &claim_from(name(99, true), 0x82));
        assert_eq!(c.claimant(0x81), Some(name(5, false)));
        // the strong one moves to 0x90: 0x81 is free again
        c.handle(Duration::from_millis(2), &claim_from(name(5, false), 0x90));
        assert_eq!(
            (c.claimant(0x81), c.claimant(0x90)),
            (None, Some(name(5, false)))
        );
        let r = c
            .handle(Duration::from_millis(3), &claim_from(name(20, false), 0x03))
            .unwrap();
        assert_eq!(
            Id::from_raw(r.id()).sa(),
            0x81,
            "not the reserved 0x80, 0x81 free again"
        );
        // a global request clears the table (everyone answers again)
        let req = Frame::new_extended(0x18EAFF10, &[0x00, 0xEE, 0x00]).unwrap();
        assert!(c.handle(Duration::from_millis(4), &req).is_some());
        assert_eq!((c.claimant(0x82), c.claimant(0x90)), (None, None));
        // a NAME that cannot claim holds nothing
        c.handle(Duration::from_millis(5), &claim_from(name(77, false), 0x84));
        c.handle(
            Duration::from_millis(6),
            &claim_from(name(77, false), ADDR_NULL),
        );
        assert_eq!(c.claimant(0x84), None);
        // a start forgets everything
        c.handle(Duration::from_millis(7), &claim_from(name(78, false), 0x85));
        c.start(Duration::from_millis(8));
        assert_eq!(c.claimant(0x85), None);
    }

    #[test]
    fn a_weaker_contender_on_our_address_is_not_its_claimant_and_an_address_held_by_one_is_the_last_resort(
    ) {
        let mut c = AddressClaimer::new(name(30, true), 0x03, (128, 129)).unwrap();
        c.start(Duration::ZERO);
        assert!(c
            .handle(Duration::from_millis(1), &claim_from(name(99, true), 0x03))
            .is_some());
        assert_eq!(c.claimant(0x03), None, "we defended it");
        // 128 weaker-held, 129 free: 129 first; losing 129, 128 (the weaker must move)
        c.handle(Duration::from_millis(2), &claim_from(name(98, true), 128));
        let r = c
            .handle(Duration::from_millis(3), &claim_from(name(1, false), 0x03))
            .unwrap();
        assert_eq!(Id::from_raw(r.id()).sa(), 129);
        let r = c
            .handle(Duration::from_millis(4), &claim_from(name(2, false), 129))
            .unwrap();
        assert_eq!(Id::from_raw(r.id()).sa(), 128);
    }

    #[test]
    fn handle_never_panics_on_random_frames() {
        let mut rng = dogsync_base::rng::Rng::new(11);
        let mut c = AddressClaimer::new(name(500, true), 0x03, (0, 255)).unwrap();
        c.start(Duration::ZERO);
        for i in 0..50_000u64 {
            let raw = (rng.uniform() * 536_870_912.0) as u32;
            let len = (rng.uniform() * 9.0) as usize;
            let mut d = [0u8; 8];
            for b in d.iter_mut() {
                *b = (rng.uniform() * 256.0) as u8;
            }
            // Bias towards the interesting PGNs.
            let raw = match i % 3 {
                0 => (raw & 0x1C0000FF) | 0x00EE0000 | ((raw >> 8) & 0xFF) << 8,
                1 => (raw & 0x1C00FFFF) | 0x00EA0000,
                _ => raw,
            };
            if let Ok(f) = Frame::new_extended(raw & 0x1FFF_FFFF, &d[..len]) {
                let _ = c.handle(Duration::from_millis(i), &f);
                let _ = c.poll(Duration::from_millis(i));
            }
        }
    }
}
