//! IPv4 header view and fragment reassembly.
//!
//! Ouster lidar packets (up to ~25 KB) exceed a 1500-byte MTU, so a capture taken on the wire
//! holds each one as 17 or so IPv4 fragments. [`Reassembler`] puts them back together in a
//! fixed set of preallocated slots, so steady-state replay allocates nothing.

use std::net::Ipv4Addr;

use super::wire::{Field, WireError, be16, checksum_add, checksum_fold};

/// An IPv4 packet.
#[derive(Debug, Clone)]
pub struct Ipv4Packet<T: AsRef<[u8]>> {
    buffer: T,
}

mod field {
    use super::Field;
    pub const VER_IHL: usize = 0;
    pub const LENGTH: Field = 2..4;
    pub const IDENT: Field = 4..6;
    pub const FLG_OFF: Field = 6..8;
    pub const TTL: usize = 8;
    pub const PROTOCOL: usize = 9;
    pub const CHECKSUM: Field = 10..12;
    pub const SRC_ADDR: Field = 12..16;
    pub const DST_ADDR: Field = 16..20;
}

const FLAG_DF: u16 = 0x4000;
const FLAG_MF: u16 = 0x2000;
const OFFSET_MASK: u16 = 0x1fff;

impl<T: AsRef<[u8]>> Ipv4Packet<T> {
    /// Header without options.
    pub const HEADER_LEN: usize = 20;

    pub const fn new_unchecked(buffer: T) -> Self {
        Ipv4Packet { buffer }
    }

    /// Checks version, header length and that the buffer holds the total length the header
    /// claims. Bytes past it (Ethernet padding, a trailing FCS) are allowed and ignored.
    pub fn new_checked(buffer: T) -> Result<Self, WireError> {
        let p = Ipv4Packet { buffer };
        let b = p.buffer.as_ref();
        if b.len() < Self::HEADER_LEN {
            return Err(WireError::Truncated);
        }
        if p.version() != 4 || p.header_len() < Self::HEADER_LEN {
            return Err(WireError::Malformed);
        }
        let total = usize::from(p.total_len());
        // A capture taken on the sending host with segmentation offload can show 0 here.
        if total < p.header_len() {
            return Err(WireError::Malformed);
        }
        if b.len() < total {
            return Err(WireError::Truncated);
        }
        Ok(p)
    }

    pub fn version(&self) -> u8 {
        self.buffer.as_ref()[field::VER_IHL] >> 4
    }

    pub fn header_len(&self) -> usize {
        usize::from(self.buffer.as_ref()[field::VER_IHL] & 0x0f) * 4
    }

    pub fn total_len(&self) -> u16 {
        be16(self.buffer.as_ref(), field::LENGTH)
    }

    pub fn ident(&self) -> u16 {
        be16(self.buffer.as_ref(), field::IDENT)
    }

    fn flags_offset(&self) -> u16 {
        be16(self.buffer.as_ref(), field::FLG_OFF)
    }

    pub fn dont_frag(&self) -> bool {
        self.flags_offset() & FLAG_DF != 0
    }

    pub fn more_frags(&self) -> bool {
        self.flags_offset() & FLAG_MF != 0
    }

    /// Fragment offset in bytes (the header stores 8-byte units).
    pub fn frag_offset(&self) -> usize {
        usize::from(self.flags_offset() & OFFSET_MASK) * 8
    }

    pub fn is_fragment(&self) -> bool {
        self.more_frags() || self.frag_offset() != 0
    }

    pub fn ttl(&self) -> u8 {
        self.buffer.as_ref()[field::TTL]
    }

    pub fn protocol(&self) -> u8 {
        self.buffer.as_ref()[field::PROTOCOL]
    }

    pub fn checksum(&self) -> u16 {
        be16(self.buffer.as_ref(), field::CHECKSUM)
    }

    pub fn src_addr(&self) -> Ipv4Addr {
        addr4(&self.buffer.as_ref()[field::SRC_ADDR])
    }

    pub fn dst_addr(&self) -> Ipv4Addr {
        addr4(&self.buffer.as_ref()[field::DST_ADDR])
    }

    /// Whether the header checksum is right. Readers do not insist on it: captures taken on
    /// the sending host with checksum offload hold packets whose checksum was never filled.
    pub fn verify_checksum(&self) -> bool {
        let h = &self.buffer.as_ref()[..self.header_len()];
        checksum_fold(checksum_add(0, h)) == 0
    }

    /// Byte range of the payload (this fragment's data, for a fragment).
    pub fn payload_range(&self) -> Field {
        self.header_len()..usize::from(self.total_len())
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> Ipv4Packet<&'a T> {
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[self.payload_range()]
    }
}

/// What [`Ipv4Packet::emit_header`] writes.
#[derive(Debug, Clone, Copy)]
pub struct Ipv4Header {
    pub src: Ipv4Addr,
    pub dst: Ipv4Addr,
    pub protocol: u8,
    pub ttl: u8,
    pub ident: u16,
    pub dont_frag: bool,
    pub more_frags: bool,
    /// Bytes; must be a multiple of 8.
    pub frag_offset: usize,
    /// Header plus this packet's payload.
    pub total_len: u16,
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Ipv4Packet<T> {
    /// Writes a 20-byte header (no options) with a correct checksum.
    pub fn emit_header(&mut self, h: &Ipv4Header) {
        debug_assert!(h.frag_offset.is_multiple_of(8));
        let mut fo = (h.frag_offset / 8) as u16 & OFFSET_MASK;
        if h.dont_frag {
            fo |= FLAG_DF;
        }
        if h.more_frags {
            fo |= FLAG_MF;
        }
        let b = self.buffer.as_mut();
        b[field::VER_IHL] = 0x45;
        b[1] = 0;
        b[field::LENGTH].copy_from_slice(&h.total_len.to_be_bytes());
        b[field::IDENT].copy_from_slice(&h.ident.to_be_bytes());
        b[field::FLG_OFF].copy_from_slice(&fo.to_be_bytes());
        b[field::TTL] = h.ttl;
        b[field::PROTOCOL] = h.protocol;
        b[field::CHECKSUM].copy_from_slice(&[0, 0]);
        b[field::SRC_ADDR].copy_from_slice(&h.src.octets());
        b[field::DST_ADDR].copy_from_slice(&h.dst.octets());
        let c = checksum_fold(checksum_add(0, &b[..20]));
        b[field::CHECKSUM].copy_from_slice(&c.to_be_bytes());
    }
}

fn addr4(b: &[u8]) -> Ipv4Addr {
    Ipv4Addr::new(b[0], b[1], b[2], b[3])
}

/// Fragments belong together when these match (RFC 791).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FragmentKey {
    pub src: Ipv4Addr,
    pub dst: Ipv4Addr,
    pub protocol: u8,
    pub ident: u16,
}

impl FragmentKey {
    pub fn of<T: AsRef<[u8]>>(p: &Ipv4Packet<T>) -> Self {
        FragmentKey {
            src: p.src_addr(),
            dst: p.dst_addr(),
            protocol: p.protocol(),
            ident: p.ident(),
        }
    }
}

/// What became of a fragment handed to [`Reassembler::push`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Stored; the datagram is not complete yet.
    Pending,
    /// The datagram is complete; read it with [`Reassembler::datagram`] before the next push.
    Complete(Completed),
    /// The fragment contradicted what was already held (overlapping bytes that differ, two
    /// different ends), so the whole datagram was dropped and its fragments counted.
    Conflict,
    /// The fragment itself is impossible: past the 65535-byte limit, or a middle fragment
    /// whose length is not a multiple of 8.
    Malformed,
}

/// A completed datagram's slot, valid until the next [`Reassembler::push`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Completed {
    slot: usize,
    len: usize,
    /// Capture time of the fragment that completed it (when a kernel would have delivered it).
    pub timestamp_ns: u64,
}

impl Completed {
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> usize {
        self.len
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Free,
    Busy,
    /// Handed out; freed on the next push so the caller can still borrow it.
    Done,
}

struct Slot {
    state: State,
    key: FragmentKey,
    /// Order of creation, for evicting the oldest (capture timestamps may run backwards).
    seq: u64,
    first_ts: u64,
    /// Set by the fragment with MF=0.
    total: Option<usize>,
    /// Highest byte end seen, to catch data beyond a later-learned total.
    max_end: usize,
    fragments: u64,
    blocks_have: usize,
    /// One bit per 8-byte block received.
    have: Box<[u64]>,
    data: Box<[u8]>,
}

impl Slot {
    fn has(&self, block: usize) -> bool {
        self.have[block / 64] & (1 << (block % 64)) != 0
    }

    fn mark(&mut self, block: usize) {
        self.have[block / 64] |= 1 << (block % 64);
    }

    /// Bits of blocks `b0..b1` as (word, mask) pairs.
    fn words(b0: usize, b1: usize) -> impl Iterator<Item = (usize, u64)> {
        let last = b1.saturating_sub(1) / 64;
        (b0 / 64..=last).filter(move |_| b0 < b1).map(move |wi| {
            let lo = if wi == b0 / 64 { b0 % 64 } else { 0 };
            let hi = if wi == last { (b1 - 1) % 64 + 1 } else { 64 };
            let mask = if hi - lo == 64 {
                !0
            } else {
                ((1u64 << (hi - lo)) - 1) << lo
            };
            (wi, mask)
        })
    }

    /// Whether none of blocks `b0..b1` has been received.
    fn none_of(&self, b0: usize, b1: usize) -> bool {
        Self::words(b0, b1).all(|(wi, mask)| self.have[wi] & mask == 0)
    }

    fn mark_all(&mut self, b0: usize, b1: usize) {
        for (wi, mask) in Self::words(b0, b1) {
            self.have[wi] |= mask;
        }
    }
}

/// Reassembles IPv4 fragments in a fixed number of preallocated slots.
///
/// Out-of-order fragments and exact duplicates are fine. Overlaps are accepted when the
/// overlapping bytes agree and drop the datagram when they differ (Linux drops on any
/// overlap since 2018; agreeing overlaps appear in merged or mirrored captures and are
/// harmless). A datagram still incomplete when its slot is needed, when `timeout_ns` of
/// capture time has passed since its first fragment, or at [`Reassembler::flush`], is
/// dropped and its fragments counted in [`Reassembler::dropped`].
pub struct Reassembler {
    slots: Vec<Slot>,
    timeout_ns: u64,
    seq: u64,
    dropped: u64,
}

impl Reassembler {
    pub const DEFAULT_SLOTS: usize = 8;
    /// Linux's default `net.ipv4.ipfrag_time`.
    pub const DEFAULT_TIMEOUT_NS: u64 = 30_000_000_000;
    /// The largest IPv4 payload: 65535 minus a 20-byte header.
    pub const MAX_DATAGRAM: usize = 65535 - 20;

    /// All memory is allocated here: `slots` x 64 KiB plus an 1 KiB bitmap each.
    pub fn new(slots: usize, timeout_ns: u64) -> Self {
        let blocks = Self::MAX_DATAGRAM.div_ceil(8);
        let slots = (0..slots.max(1))
            .map(|_| Slot {
                state: State::Free,
                key: FragmentKey {
                    src: Ipv4Addr::UNSPECIFIED,
                    dst: Ipv4Addr::UNSPECIFIED,
                    protocol: 0,
                    ident: 0,
                },
                seq: 0,
                first_ts: 0,
                total: None,
                max_end: 0,
                fragments: 0,
                blocks_have: 0,
                have: vec![0u64; blocks.div_ceil(64)].into_boxed_slice(),
                data: vec![0u8; Self::MAX_DATAGRAM].into_boxed_slice(),
            })
            .collect();
        Reassembler {
            slots,
            timeout_ns,
            seq: 0,
            dropped: 0,
        }
    }

    /// Fragments that never became part of a completed datagram.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Datagrams currently waiting for fragments.
    pub fn pending(&self) -> usize {
        self.slots.iter().filter(|s| s.state == State::Busy).count()
    }

    /// The bytes of a completed datagram (the IP payload: UDP header and data).
    pub fn datagram(&self, c: &Completed) -> &[u8] {
        &self.slots[c.slot].data[..c.len]
    }

    /// Drops every incomplete datagram (end of capture).
    pub fn flush(&mut self) {
        for i in 0..self.slots.len() {
            if self.slots[i].state == State::Busy {
                self.drop_slot(i);
            }
        }
    }

    /// Adds one fragment: `offset` in bytes, `more` the MF flag, `data` its payload.
    pub fn push(
        &mut self,
        timestamp_ns: u64,
        key: FragmentKey,
        offset: usize,
        more: bool,
        data: &[u8],
    ) -> Outcome {
        // One pass over the slots: free the one handed out last time, expire the timed out,
        // and find the datagram this fragment belongs to (a slot still busy after the check).
        let mut found = None;
        for i in 0..self.slots.len() {
            let s = &self.slots[i];
            match s.state {
                State::Done => self.slots[i].state = State::Free,
                State::Busy if timestamp_ns.saturating_sub(s.first_ts) > self.timeout_ns => {
                    self.drop_slot(i)
                }
                State::Busy if found.is_none() && s.key == key => found = Some(i),
                _ => {}
            }
        }
        let end = offset + data.len();
        if end > Self::MAX_DATAGRAM || (more && !data.len().is_multiple_of(8)) {
            return Outcome::Malformed;
        }
        let i = match found {
            Some(i) => i,
            None => self.take_slot(key, timestamp_ns),
        };
        let conflict = {
            let s = &mut self.slots[i];
            s.fragments += 1;
            Self::store(s, offset, more, data)
        };
        if conflict {
            self.drop_slot(i);
            return Outcome::Conflict;
        }
        let s = &mut self.slots[i];
        match s.total {
            Some(total) if s.blocks_have == total.div_ceil(8) => {
                s.state = State::Done;
                Outcome::Complete(Completed {
                    slot: i,
                    len: total,
                    timestamp_ns,
                })
            }
            _ => Outcome::Pending,
        }
    }

    /// Copies a fragment in; true if it contradicts what the slot holds.
    fn store(s: &mut Slot, offset: usize, more: bool, data: &[u8]) -> bool {
        let end = offset + data.len();
        if !more {
            if s.total.is_some_and(|t| t != end) || s.max_end > end {
                return true;
            }
            s.total = Some(end);
        } else if s.total.is_some_and(|t| end > t) {
            return true;
        }
        s.max_end = s.max_end.max(end);
        // The usual case, a fragment over bytes not seen yet: one copy, bits set word-wise.
        let (b0, b1) = (offset / 8, end.div_ceil(8));
        if offset.is_multiple_of(8) && s.none_of(b0, b1) {
            s.data[offset..end].copy_from_slice(data);
            s.mark_all(b0, b1);
            s.blocks_have += b1 - b0;
            return false;
        }
        let mut at = offset;
        while at < end {
            let block = at / 8;
            let block_end = (at + 8).min(end);
            let src = &data[at - offset..block_end - offset];
            if s.has(block) {
                if s.data[at..block_end] != *src {
                    return true;
                }
            } else {
                s.data[at..block_end].copy_from_slice(src);
                s.mark(block);
                s.blocks_have += 1;
            }
            at = block_end;
        }
        false
    }

    /// A free slot, or the oldest one evicted.
    fn take_slot(&mut self, key: FragmentKey, timestamp_ns: u64) -> usize {
        let i = match self.slots.iter().position(|s| s.state == State::Free) {
            Some(i) => i,
            None => {
                let oldest = (0..self.slots.len())
                    .min_by_key(|&i| self.slots[i].seq)
                    .unwrap_or(0);
                self.drop_slot(oldest);
                oldest
            }
        };
        self.seq += 1;
        let s = &mut self.slots[i];
        s.state = State::Busy;
        s.key = key;
        s.seq = self.seq;
        s.first_ts = timestamp_ns;
        s.total = None;
        s.max_end = 0;
        s.fragments = 0;
        s.blocks_have = 0;
        s.have.fill(0);
        i
    }

    fn drop_slot(&mut self, i: usize) {
        let s = &mut self.slots[i];
        self.dropped += s.fragments;
        s.state = State::Free;
        s.fragments = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(ident: u16) -> FragmentKey {
        FragmentKey {
            src: Ipv4Addr::new(10, 0, 0, 1),
            dst: Ipv4Addr::new(10, 0, 0, 2),
            protocol: 17,
            ident,
        }
    }

    fn pattern(n: usize, seed: u8) -> Vec<u8> {
        (0..n)
            .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
            .collect()
    }

    /// Pushes `data` as fragments of `size` bytes in the given order; returns the outcomes.
    fn push_all(
        r: &mut Reassembler,
        id: u16,
        data: &[u8],
        size: usize,
        order: &[usize],
    ) -> Vec<Outcome> {
        let n = data.len().div_ceil(size);
        order
            .iter()
            .map(|&k| {
                let off = k * size;
                let end = (off + size).min(data.len());
                r.push(1000 + k as u64, key(id), off, k + 1 < n, &data[off..end])
            })
            .collect()
    }

    #[test]
    fn header_round_trips_and_checksum_verifies() {
        let mut b = [0u8; 28];
        let h = Ipv4Header {
            src: Ipv4Addr::new(192, 0, 2, 7),
            dst: Ipv4Addr::new(192, 0, 2, 9),
            protocol: 17,
            ttl: 64,
            ident: 0xbeef,
            dont_frag: false,
            more_frags: true,
            frag_offset: 1480,
            total_len: 28,
        };
        Ipv4Packet::new_unchecked(&mut b[..]).emit_header(&h);
        let p = Ipv4Packet::new_checked(&b[..]).unwrap();
        assert!(p.verify_checksum());
        assert_eq!(
            (p.src_addr(), p.dst_addr(), p.ident(), p.frag_offset()),
            (h.src, h.dst, 0xbeef, 1480)
        );
        assert!(p.more_frags() && !p.dont_frag() && p.is_fragment());
        assert_eq!(p.payload().len(), 8);
        assert_eq!(
            Ipv4Packet::new_checked(&b[..27]).err(),
            Some(WireError::Truncated)
        );
        b[0] = 0x65;
        assert_eq!(
            Ipv4Packet::new_checked(&b[..]).err(),
            Some(WireError::Malformed)
        );
    }

    #[test]
    fn out_of_order_and_duplicate_fragments_complete_once() {
        let mut r = Reassembler::new(4, Reassembler::DEFAULT_TIMEOUT_NS);
        let data = pattern(24896 + 8, 3);
        let out = push_all(
            &mut r,
            1,
            &data,
            1480,
            &[
                16, 3, 0, 3, 1, 2, 4, 5, 6, 7, 8, 9, 10, 11, 12, 15, 14, 13, 16,
            ],
        );
        let done: Vec<_> = out
            .iter()
            .filter_map(|o| match o {
                Outcome::Complete(c) => Some(*c),
                _ => None,
            })
            .collect();
        assert_eq!(done.len(), 1, "{out:?}");
        assert_eq!(r.datagram(&done[0]), &data[..]);
        assert_eq!(
            done[0].timestamp_ns, 1013,
            "completion time is the completing fragment's"
        );
        // The trailing duplicate of the last fragment started a new, never-completed datagram.
        assert_eq!(*out.last().unwrap(), Outcome::Pending);
        r.flush();
        assert_eq!(r.dropped(), 1);
    }

    #[test]
    fn block_ranges_set_and_test_the_same_bits_as_single_blocks() {
        let mut r = Reassembler::new(1, Reassembler::DEFAULT_TIMEOUT_NS);
        let s = &mut r.slots[0];
        for (b0, b1) in [
            (0, 1),
            (3, 64),
            (60, 70),
            (64, 128),
            (0, 8190),
            (5, 5),
            (127, 200),
        ] {
            s.have.fill(0);
            s.mark_all(b0, b1);
            for b in 0..8190 {
                assert_eq!(s.has(b), (b0..b1).contains(&b), "{b0}..{b1}: block {b}");
            }
            assert!(s.none_of(b1, 8190) && (b0 == b1 || !s.none_of(b0, b0 + 1)));
            assert!(b0 == 0 || s.none_of(0, b0));
            assert!(b0 == b1 || !s.none_of(0, b1));
        }
    }

    #[test]
    fn conflicting_overlap_drops_the_datagram_and_counts_its_fragments() {
        let mut r = Reassembler::new(2, Reassembler::DEFAULT_TIMEOUT_NS);
        let data = pattern(4000, 0);
        assert_eq!(r.push(0, key(9), 0, true, &data[..1480]), Outcome::Pending);
        let mut bad = data[8..1488].to_vec();
        bad[100] ^= 1;
        assert_eq!(r.push(0, key(9), 8, true, &bad), Outcome::Conflict);
        assert_eq!(r.dropped(), 2);
        // An agreeing overlap is fine.
        let out = push_all(&mut r, 10, &data, 1480, &[0, 1, 2]);
        assert!(matches!(out[2], Outcome::Complete(_)));
        assert!(matches!(
            r.push(0, key(11), 0, true, &data[..1480]),
            Outcome::Pending
        ));
        assert_eq!(
            r.push(0, key(11), 8, true, &data[8..1488]),
            Outcome::Pending
        );
        // Two different final fragments contradict each other.
        assert_eq!(
            r.push(0, key(11), 2960, false, &data[2960..3000]),
            Outcome::Pending
        );
        assert_eq!(
            r.push(0, key(11), 2960, false, &data[2960..3008]),
            Outcome::Conflict
        );
    }

    #[test]
    fn full_slots_evict_the_oldest_and_timeouts_expire() {
        let mut r = Reassembler::new(2, 1_000);
        let data = pattern(3000, 1);
        r.push(0, key(1), 0, true, &data[..1480]);
        r.push(1, key(2), 0, true, &data[..1480]);
        r.push(2, key(3), 0, true, &data[..1480]); // evicts 1
        assert_eq!(r.dropped(), 1);
        // 2 and 3 are still there: completing them works.
        assert!(matches!(
            r.push(3, key(2), 1480, false, &data[1480..]),
            Outcome::Complete(_)
        ));
        assert!(matches!(
            r.push(4, key(3), 1480, false, &data[1480..]),
            Outcome::Complete(_)
        ));
        r.push(10, key(4), 0, true, &data[..1480]);
        r.push(2_000, key(5), 0, true, &data[..1480]); // key 4 timed out
        assert_eq!(r.dropped(), 2);
        assert_eq!(r.pending(), 1);
    }

    #[test]
    fn impossible_fragments_are_rejected() {
        let mut r = Reassembler::new(1, Reassembler::DEFAULT_TIMEOUT_NS);
        assert_eq!(
            r.push(0, key(1), 65528, false, &[0; 16]),
            Outcome::Malformed
        );
        assert_eq!(r.push(0, key(1), 0, true, &[0; 13]), Outcome::Malformed);
        assert_eq!(r.pending(), 0);
    }
}
