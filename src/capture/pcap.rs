//! Capture-file replay: classic pcap and pcapng, decoded down to UDP datagrams.
//!
//! Every UDP datagram is delivered, whatever its port; choosing which ones matter (lidar or
//! IMU, which sensor) is the router's job, so a capture with an unexpected port layout still
//! replays. Frames that are not UDP are counted in `non_udp` and skipped.
//!
//! A capture file is memory-mapped where the system allows it and its records read where they
//! lie; other inputs (pipes, `from_reader`) are read into one record buffer (see `input`).
//! The reader reuses that buffer and the reassembly slots: a datagram borrows from the
//! mapping, the buffer or a slot until the next call, and steady-state reading allocates
//! nothing.

use std::fs::File;
use std::io::{BufReader, Read};
use std::net::{IpAddr, SocketAddr};
use std::ops::Range;
use std::path::Path;

use super::ipv4::{Completed, FragmentKey, Ipv4Packet, Outcome, Reassembler};
use super::wire::{
    EthernetFrame, IPPROTO_UDP, Ipv6Packet, Ipv6Upper, UdpPacket, WireError, be16, cooked,
    ethertype, skip_vlan_tags,
};
use super::{CaptureError, Datagram, DatagramSource, Next, SourceStats};

/// The largest record (or pcapng packet block) accepted. Link-layer frames are at most
/// ~64 KiB even on loopback, so a bigger length field means a corrupt file, and capping it
/// keeps a garbage length from turning into a huge allocation or read.
pub const MAX_RECORD: usize = 256 * 1024;

/// pcapng blocks that are parsed rather than skipped: the block body must fit the buffer.
const MAX_BLOCK: usize = MAX_RECORD + 64;

/// LINKTYPE_* values understood (see tcpdump.org/linktypes.html).
pub mod linktype {
    /// BSD loopback: 4-byte address family in the capturing host's byte order.
    pub const NULL: u32 = 0;
    pub const ETHERNET: u32 = 1;
    /// Raw IP, version from the first nibble.
    pub const RAW: u32 = 101;
    /// OpenBSD loopback: address family in network byte order.
    pub const LOOP: u32 = 108;
    pub const LINUX_SLL: u32 = 113;
    pub const IPV4: u32 = 228;
    pub const IPV6: u32 = 229;
    pub const LINUX_SLL2: u32 = 276;
    pub const SUPPORTED: [u32; 8] = [NULL, ETHERNET, RAW, LOOP, LINUX_SLL, IPV4, IPV6, LINUX_SLL2];
}

/// How a [`PcapReader`] reassembles fragments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PcapOptions {
    /// Datagrams reassembled at once; more in flight evict the oldest.
    pub reassembly_slots: usize,
    /// Capture time after which an incomplete datagram is dropped.
    pub reassembly_timeout_ns: u64,
}

impl Default for PcapOptions {
    fn default() -> Self {
        PcapOptions {
            reassembly_slots: Reassembler::DEFAULT_SLOTS,
            reassembly_timeout_ns: Reassembler::DEFAULT_TIMEOUT_NS,
        }
    }
}

const PCAPNG_SHB: u32 = 0x0a0d_0d0a;
const PCAPNG_BYTE_ORDER: u32 = 0x1a2b_3c4d;
const BLOCK_IDB: u32 = 1;
const BLOCK_OPB: u32 = 2;
const BLOCK_SPB: u32 = 3;
const BLOCK_EPB: u32 = 6;
/// A pcapng section may define this many interfaces; more means a corrupt file.
const MAX_INTERFACES: usize = 1024;

#[derive(Debug, Clone, Copy)]
struct Iface {
    linktype: u32,
    /// Timestamp units per second (if_tsresol; 10^6 when absent).
    units_per_sec: u128,
    /// if_tsoffset, seconds added to every timestamp.
    offset_s: i64,
}

#[derive(Debug)]
enum Format {
    Classic {
        big_endian: bool,
        nanos: bool,
        linktype: u32,
    },
    Ng {
        big_endian: bool,
        ifaces: Vec<Iface>,
    },
}

/// The packet data of the current record: `record[start..start + len]`.
struct Record {
    timestamp_ns: u64,
    linktype: u32,
    start: usize,
    len: usize,
}

fn rd16(big: bool, b: &[u8], at: usize) -> u16 {
    let v = [b[at], b[at + 1]];
    if big {
        u16::from_be_bytes(v)
    } else {
        u16::from_le_bytes(v)
    }
}

fn rd32(big: bool, b: &[u8], at: usize) -> u32 {
    let v = [b[at], b[at + 1], b[at + 2], b[at + 3]];
    if big {
        u32::from_be_bytes(v)
    } else {
        u32::from_le_bytes(v)
    }
}

/// Reads UDP datagrams from a pcap or pcapng capture. See the module docs.
pub struct PcapReader<R = BufReader<File>> {
    name: String,
    /// The bytes, and the current record among them.
    input: Input<R>,
    /// Bytes consumed so far, for error messages that say where a file is corrupt.
    offset: u64,
    format: Format,
    reasm: Reassembler,
    stats: SourceStats,
    /// IPv6 fragments seen (not reassembled), reported within `fragments_dropped`.
    ipv6_fragments: u64,
    ended: bool,
    /// Simple packet blocks carry no time: they get the previous record's.
    last_ts: u64,
}

impl PcapReader {
    /// Opens a capture file and reads its header.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, CaptureError> {
        Self::open_with(path, PcapOptions::default())
    }

    pub fn open_with(path: impl AsRef<Path>, options: PcapOptions) -> Result<Self, CaptureError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let file = File::open(path).map_err(|source| CaptureError::Io {
            path: name.clone(),
            source,
        })?;
        Self::with_input(name, Input::file(file, MAX_BLOCK), options)
    }
}

impl<R: Read> PcapReader<R> {
    /// Reads a capture from any byte stream; `name` stands for it in error messages.
    pub fn from_reader(name: impl Into<String>, input: R) -> Result<Self, CaptureError> {
        Self::from_reader_with(name, input, PcapOptions::default())
    }

    pub fn from_reader_with(
        name: impl Into<String>,
        input: R,
        options: PcapOptions,
    ) -> Result<Self, CaptureError> {
        Self::with_input(name.into(), Input::stream(input, MAX_BLOCK), options)
    }

    fn with_input(
        name: String,
        input: Input<R>,
        options: PcapOptions,
    ) -> Result<Self, CaptureError> {
        let mut r = PcapReader {
            name,
            input,
            offset: 0,
            format: Format::Ng {
                big_endian: false,
                ifaces: Vec::new(),
            },
            reasm: Reassembler::new(options.reassembly_slots, options.reassembly_timeout_ns),
            stats: SourceStats::default(),
            ipv6_fragments: 0,
            ended: false,
            last_ts: 0,
        };
        r.read_file_header()?;
        Ok(r)
    }

    /// The name given at open (the path, for files).
    pub fn name(&self) -> &str {
        &self.name
    }

    fn format_err(&self, detail: impl Into<String>) -> CaptureError {
        CaptureError::Format {
            path: self.name.clone(),
            detail: detail.into(),
        }
    }

    fn corrupt(&self, offset: u64, detail: impl Into<String>) -> CaptureError {
        CaptureError::Corrupt {
            path: self.name.clone(),
            offset,
            detail: detail.into(),
        }
    }

    /// Makes the next `n` bytes (at most [`MAX_BLOCK`]) the current record, `record()`;
    /// returns how many arrived (fewer at the end of the input).
    fn read_record(&mut self, n: usize) -> Result<usize, CaptureError> {
        let n = self
            .input
            .read_record(n, MAX_BLOCK)
            .map_err(|source| CaptureError::Io {
                path: self.name.clone(),
                source,
            })?;
        self.offset += n as u64;
        Ok(n)
    }

    /// The current record's bytes.
    fn record(&self) -> &[u8] {
        self.input.record()
    }

    fn read_array<const N: usize>(&mut self) -> Result<([u8; N], usize), CaptureError> {
        let mut b = [0u8; N];
        let n = self.input.read(&mut b).map_err(|source| CaptureError::Io {
            path: self.name.clone(),
            source,
        })?;
        self.offset += n as u64;
        Ok((b, n))
    }

    fn skip(&mut self, n: u64) -> Result<u64, CaptureError> {
        let got = self.input.skip(n).map_err(|source| CaptureError::Io {
            path: self.name.clone(),
            source,
        })?;
        self.offset += got;
        Ok(got)
    }

    fn read_file_header(&mut self) -> Result<(), CaptureError> {
        let (magic, n) = self.read_array::<4>()?;
        if n < 4 {
            return Err(self.format_err(format!(
                "file is {n} bytes long, too short for a capture header"
            )));
        }
        let (big_endian, nanos) = match magic {
            [0xd4, 0xc3, 0xb2, 0xa1] => (false, false),
            [0xa1, 0xb2, 0xc3, 0xd4] => (true, false),
            [0x4d, 0x3c, 0xb2, 0xa1] => (false, true),
            [0xa1, 0xb2, 0x3c, 0x4d] => (true, true),
            [0x0a, 0x0d, 0x0d, 0x0a] => {
                return match self.next_ng_block(Some(magic))? {
                    NgBlock::Section => Ok(()),
                    _ => Err(self.format_err("pcapng section header block cut short")),
                };
            }
            m => {
                return Err(self.format_err(format!(
                    "unrecognised magic number {:02x}{:02x}{:02x}{:02x}",
                    m[0], m[1], m[2], m[3]
                )));
            }
        };
        let (h, n) = self.read_array::<20>()?;
        if n < 20 {
            return Err(self.format_err(format!(
                "pcap file header cut short ({} of 24 bytes)",
                4 + n
            )));
        }
        let (major, minor) = (rd16(big_endian, &h, 0), rd16(big_endian, &h, 2));
        if major != 2 {
            return Err(self.format_err(format!("unsupported pcap version {major}.{minor}")));
        }
        // The upper bits of this field carry FCS information; the link type is the low 16.
        let linktype = rd32(big_endian, &h, 16) & 0xffff;
        if !linktype::SUPPORTED.contains(&linktype) {
            return Err(CaptureError::LinkType {
                path: self.name.clone(),
                linktype,
            });
        }
        self.format = Format::Classic {
            big_endian,
            nanos,
            linktype,
        };
        Ok(())
    }

    /// The next packet record, or `None` at the end (counting a cut-short final record).
    fn next_record(&mut self) -> Result<Option<Record>, CaptureError> {
        match self.format {
            Format::Classic {
                big_endian,
                nanos,
                linktype,
            } => self.next_classic(big_endian, nanos, linktype),
            Format::Ng { .. } => loop {
                match self.next_ng_block(None)? {
                    NgBlock::Packet(r) => return Ok(Some(r)),
                    NgBlock::End => return Ok(None),
                    NgBlock::Section | NgBlock::Other => {}
                }
            },
        }
    }

    fn next_classic(
        &mut self,
        big: bool,
        nanos: bool,
        linktype: u32,
    ) -> Result<Option<Record>, CaptureError> {
        let at = self.offset;
        let (h, n) = self.read_array::<16>()?;
        if n < 16 {
            self.stats.truncated += u64::from(n > 0);
            return Ok(None);
        }
        let incl = rd32(big, &h, 8) as usize;
        if incl > MAX_RECORD {
            return Err(self.corrupt(
                at,
                format!("record claims {incl} captured bytes (limit {MAX_RECORD})"),
            ));
        }
        if self.read_record(incl)? < incl {
            self.stats.truncated += 1;
            return Ok(None);
        }
        let (sec, frac) = (u64::from(rd32(big, &h, 0)), u64::from(rd32(big, &h, 4)));
        let frac_ns = if nanos { frac } else { frac * 1000 };
        let timestamp_ns = sec.saturating_mul(1_000_000_000).saturating_add(frac_ns);
        Ok(Some(Record {
            timestamp_ns,
            linktype,
            start: 0,
            len: incl,
        }))
    }

    /// Reads one pcapng block. `shb_magic` is given when the caller already read the first
    /// four bytes of a section header block (at the start of the file).
    fn next_ng_block(&mut self, shb_magic: Option<[u8; 4]>) -> Result<NgBlock, CaptureError> {
        let at = self.offset - if shb_magic.is_some() { 4 } else { 0 };
        let mut head = [0u8; 8];
        let n = match shb_magic {
            Some(m) => {
                head[..4].copy_from_slice(&m);
                let (rest, n) = self.read_array::<4>()?;
                head[4..].copy_from_slice(&rest);
                4 + n
            }
            None => {
                let (h, n) = self.read_array::<8>()?;
                head = h;
                n
            }
        };
        if n < 8 {
            self.stats.truncated += u64::from(n > 0);
            return Ok(NgBlock::End);
        }
        let cur_big = match &self.format {
            Format::Ng { big_endian, .. } => *big_endian,
            Format::Classic { .. } => false,
        };
        // The section header's type reads the same in both byte orders.
        if rd32(false, &head, 0) == PCAPNG_SHB {
            return self.read_section_header(at, head);
        }
        let (kind, len) = (rd32(cur_big, &head, 0), rd32(cur_big, &head, 4) as usize);
        if len < 12 || !len.is_multiple_of(4) {
            return Err(self.corrupt(
                at,
                format!("pcapng block of type {kind:#x} has impossible length {len}"),
            ));
        }
        if !matches!(kind, BLOCK_IDB | BLOCK_EPB | BLOCK_SPB | BLOCK_OPB) {
            // Statistics, name resolution, custom blocks, ...: not needed, and possibly big.
            let want = (len - 8) as u64;
            if self.skip(want)? < want {
                self.stats.truncated += 1;
                return Ok(NgBlock::End);
            }
            return Ok(NgBlock::Other);
        }
        if len > MAX_BLOCK {
            return Err(self.corrupt(
                at,
                format!("pcapng block of type {kind:#x} claims {len} bytes (limit {MAX_BLOCK})"),
            ));
        }
        let body = len - 8;
        if self.read_record(body)? < body {
            self.stats.truncated += 1;
            return Ok(NgBlock::End);
        }
        let trailer = rd32(cur_big, self.record(), body - 4) as usize;
        if trailer != len {
            return Err(self.corrupt(
                at,
                format!("pcapng block length {len} does not match its trailing copy {trailer}"),
            ));
        }
        let body = body - 4;
        match kind {
            BLOCK_IDB => self
                .read_interface(at, cur_big, body)
                .map(|()| NgBlock::Other),
            _ => self.read_packet_block(at, cur_big, kind, body),
        }
    }

    fn read_section_header(&mut self, at: u64, head: [u8; 8]) -> Result<NgBlock, CaptureError> {
        let (bom, n) = self.read_array::<4>()?;
        if n < 4 {
            self.stats.truncated += 1;
            return Ok(NgBlock::End);
        }
        let big = match (u32::from_le_bytes(bom), u32::from_be_bytes(bom)) {
            (PCAPNG_BYTE_ORDER, _) => false,
            (_, PCAPNG_BYTE_ORDER) => true,
            _ => {
                return Err(self.corrupt(
                    at,
                    format!("pcapng section header with bad byte-order magic {bom:02x?}"),
                ));
            }
        };
        let len = rd32(big, &head, 4) as usize;
        if len < 28 || !len.is_multiple_of(4) || len > MAX_BLOCK {
            return Err(self.corrupt(
                at,
                format!("pcapng section header has impossible length {len}"),
            ));
        }
        let rest = len - 12;
        if self.read_record(rest)? < rest {
            self.stats.truncated += 1;
            return Ok(NgBlock::End);
        }
        let (major, minor) = (rd16(big, self.record(), 0), rd16(big, self.record(), 2));
        if major != 1 {
            return Err(self.format_err(format!("unsupported pcapng version {major}.{minor}")));
        }
        let trailer = rd32(big, self.record(), rest - 4) as usize;
        if trailer != len {
            return Err(self.corrupt(
                at,
                format!("pcapng block length {len} does not match its trailing copy {trailer}"),
            ));
        }
        // A new section starts afresh: its own byte order and interface numbering.
        match &mut self.format {
            Format::Ng { big_endian, ifaces } => {
                *big_endian = big;
                ifaces.clear();
            }
            f => {
                *f = Format::Ng {
                    big_endian: big,
                    ifaces: Vec::new(),
                }
            }
        }
        Ok(NgBlock::Section)
    }

    fn read_interface(&mut self, at: u64, big: bool, body: usize) -> Result<(), CaptureError> {
        if body < 8 {
            return Err(self.corrupt(at, "pcapng interface block too short"));
        }
        let b = &self.record()[..body];
        let linktype = u32::from(rd16(big, b, 0));
        let mut iface = Iface {
            linktype,
            units_per_sec: 1_000_000,
            offset_s: 0,
        };
        let mut o = 8;
        while o + 4 <= body {
            let (code, olen) = (rd16(big, b, o), usize::from(rd16(big, b, o + 2)));
            o += 4;
            if code == 0 || o + olen > body {
                break;
            }
            match (code, olen) {
                (9, 1..) => {
                    let v = b[o];
                    iface.units_per_sec = if v & 0x80 != 0 {
                        1u128 << (v & 0x7f)
                    } else if v <= 38 {
                        10u128.pow(u32::from(v))
                    } else {
                        return Err(self.corrupt(
                            at,
                            format!("pcapng interface has impossible if_tsresol {v}"),
                        ));
                    };
                }
                (14, 8) => {
                    let mut v = [0u8; 8];
                    v.copy_from_slice(&b[o..o + 8]);
                    iface.offset_s = if big {
                        i64::from_be_bytes(v)
                    } else {
                        i64::from_le_bytes(v)
                    };
                }
                _ => {}
            }
            o += olen.div_ceil(4) * 4;
        }
        if !linktype::SUPPORTED.contains(&linktype) {
            return Err(CaptureError::LinkType {
                path: self.name.clone(),
                linktype,
            });
        }
        let name = self.name.clone();
        if let Format::Ng { ifaces, .. } = &mut self.format {
            if ifaces.len() >= MAX_INTERFACES {
                return Err(CaptureError::Corrupt {
                    path: name,
                    offset: at,
                    detail: "too many pcapng interfaces".into(),
                });
            }
            ifaces.push(iface);
        }
        Ok(())
    }

    fn read_packet_block(
        &mut self,
        at: u64,
        big: bool,
        kind: u32,
        body: usize,
    ) -> Result<NgBlock, CaptureError> {
        let b = &self.record()[..body];
        let (iface_id, start, caplen, ticks): (usize, usize, usize, _) = match kind {
            BLOCK_SPB if body >= 4 => (0, 4, (rd32(big, b, 0) as usize).min(body - 4), None),
            BLOCK_EPB | BLOCK_OPB if body >= 20 => {
                let id = if kind == BLOCK_EPB {
                    rd32(big, b, 0) as usize
                } else {
                    usize::from(rd16(big, b, 0))
                };
                let ticks = (u64::from(rd32(big, b, 4)) << 32) | u64::from(rd32(big, b, 8));
                (id, 20, rd32(big, b, 12) as usize, Some(ticks))
            }
            _ => {
                return Err(
                    self.corrupt(at, format!("pcapng packet block of type {kind} too short"))
                );
            }
        };
        if start.saturating_add(caplen) > body {
            return Err(self.corrupt(
                at,
                format!("pcapng packet block's captured length {caplen} exceeds the block"),
            ));
        }
        let iface = match &self.format {
            Format::Ng { ifaces, .. } => ifaces.get(iface_id).copied(),
            Format::Classic { .. } => None,
        };
        let Some(iface) = iface else {
            // One bad reference should not end a long replay: count the frame and move on.
            self.stats.frames += 1;
            self.stats.malformed += 1;
            return Ok(NgBlock::Other);
        };
        let timestamp_ns = match ticks {
            Some(t) => {
                let ns = i128::try_from(u128::from(t) * 1_000_000_000 / iface.units_per_sec)
                    .unwrap_or(i128::MAX);
                let ns = ns.saturating_add(i128::from(iface.offset_s) * 1_000_000_000);
                ns.clamp(0, i128::from(u64::MAX)) as u64
            }
            None => self.last_ts,
        };
        Ok(NgBlock::Packet(Record {
            timestamp_ns,
            linktype: iface.linktype,
            start,
            len: caplen,
        }))
    }

    fn sync_stats(&mut self) {
        self.stats.fragments_dropped = self.reasm.dropped() + self.ipv6_fragments;
    }

    fn finish(&mut self) {
        self.ended = true;
        self.reasm.flush();
        self.sync_stats();
    }
}

enum NgBlock {
    Packet(Record),
    Section,
    Other,
    End,
}

impl<R: Read> DatagramSource for PcapReader<R> {
    fn next(&mut self) -> Result<Next<'_>, CaptureError> {
        loop {
            if self.ended {
                return Ok(Next::End);
            }
            let rec = match self.next_record() {
                Ok(Some(rec)) => rec,
                Ok(None) => {
                    self.finish();
                    return Ok(Next::End);
                }
                Err(e) => {
                    self.finish();
                    return Err(e);
                }
            };
            self.stats.frames += 1;
            self.last_ts = rec.timestamp_ns;
            let frame = &self.input.record()[rec.start..rec.start + rec.len];
            let decoded = decode(rec.linktype, frame, rec.timestamp_ns, &mut self.reasm);
            let (src, dst, payload) = match decoded {
                Ok(Decoded::Whole { src, dst, payload }) => {
                    let s = rec.start + payload.start;
                    (src, dst, &self.input.record()[s..rec.start + payload.end])
                }
                Ok(Decoded::Reassembled {
                    src,
                    dst,
                    done,
                    payload,
                }) => {
                    self.sync_stats();
                    (src, dst, &self.reasm.datagram(&done)[payload])
                }
                Ok(Decoded::Pending) => {
                    self.sync_stats();
                    continue;
                }
                Ok(Decoded::NotUdp) => {
                    self.stats.non_udp += 1;
                    continue;
                }
                Ok(Decoded::Ipv6Fragment) => {
                    self.ipv6_fragments += 1;
                    self.sync_stats();
                    continue;
                }
                Err(_) => {
                    self.stats.malformed += 1;
                    self.sync_stats();
                    continue;
                }
            };
            self.stats.datagrams += 1;
            return Ok(Next::Datagram(Datagram {
                timestamp_ns: rec.timestamp_ns,
                src,
                dst,
                payload,
            }));
        }
    }

    fn stats(&self) -> &SourceStats {
        &self.stats
    }
}

/// What one frame turned out to be. Payload ranges index the frame or the reassembled bytes.
enum Decoded {
    Whole {
        src: SocketAddr,
        dst: SocketAddr,
        payload: Range<usize>,
    },
    Reassembled {
        src: SocketAddr,
        dst: SocketAddr,
        done: Completed,
        payload: Range<usize>,
    },
    /// A fragment was stored (or dropped, which the reassembler counts).
    Pending,
    NotUdp,
    Ipv6Fragment,
}

#[derive(Clone, Copy)]
enum Net {
    V4,
    V6,
}

/// The network-layer protocol and where it starts, or `None` for anything but IP.
fn network(linktype: u32, frame: &[u8]) -> Result<Option<(Net, usize)>, WireError> {
    let by_ethertype = |et_off: Result<(u16, usize), WireError>| {
        et_off.map(|(et, off)| match et {
            ethertype::IPV4 => Some((Net::V4, off)),
            ethertype::IPV6 => Some((Net::V6, off)),
            _ => None,
        })
    };
    let need = |n: usize| {
        if frame.len() < n {
            Err(WireError::Truncated)
        } else {
            Ok(())
        }
    };
    match linktype {
        linktype::ETHERNET => by_ethertype(EthernetFrame::new_checked(frame)?.network()),
        linktype::LINUX_SLL => {
            need(cooked::SLL_HEADER_LEN)?;
            by_ethertype(skip_vlan_tags(
                frame,
                be16(frame, cooked::SLL_PROTOCOL),
                cooked::SLL_HEADER_LEN,
            ))
        }
        linktype::LINUX_SLL2 => {
            need(cooked::SLL2_HEADER_LEN)?;
            by_ethertype(skip_vlan_tags(
                frame,
                be16(frame, cooked::SLL2_PROTOCOL),
                cooked::SLL2_HEADER_LEN,
            ))
        }
        linktype::RAW => {
            need(1)?;
            match frame[0] >> 4 {
                4 => Ok(Some((Net::V4, 0))),
                6 => Ok(Some((Net::V6, 0))),
                _ => Err(WireError::Malformed),
            }
        }
        linktype::IPV4 => Ok(Some((Net::V4, 0))),
        linktype::IPV6 => Ok(Some((Net::V6, 0))),
        linktype::NULL | linktype::LOOP => {
            need(4)?;
            let raw = [frame[0], frame[1], frame[2], frame[3]];
            // NULL uses the capturing host's byte order, which the file does not record;
            // the family is small, so whichever reading is small is the right one.
            let fam = u32::from_le_bytes(raw).min(u32::from_be_bytes(raw));
            Ok(match fam {
                2 => Some((Net::V4, 4)),
                // AF_INET6 on BSDs, macOS and others.
                24 | 28 | 30 => Some((Net::V6, 4)),
                _ => None,
            })
        }
        _ => Ok(None),
    }
}

fn decode(
    linktype: u32,
    frame: &[u8],
    ts: u64,
    reasm: &mut Reassembler,
) -> Result<Decoded, WireError> {
    let Some((net, off)) = network(linktype, frame)? else {
        return Ok(Decoded::NotUdp);
    };
    let packet = &frame[off..];
    match net {
        Net::V4 => {
            let ip = Ipv4Packet::new_checked(packet)?;
            if ip.protocol() != IPPROTO_UDP {
                return Ok(Decoded::NotUdp);
            }
            let (src_ip, dst_ip) = (IpAddr::V4(ip.src_addr()), IpAddr::V4(ip.dst_addr()));
            if !ip.is_fragment() {
                let udp = UdpPacket::new_checked(ip.payload())?;
                let base = off + ip.header_len();
                let p = udp.payload_range();
                return Ok(Decoded::Whole {
                    src: SocketAddr::new(src_ip, udp.src_port()),
                    dst: SocketAddr::new(dst_ip, udp.dst_port()),
                    payload: base + p.start..base + p.end,
                });
            }
            match reasm.push(
                ts,
                FragmentKey::of(&ip),
                ip.frag_offset(),
                ip.more_frags(),
                ip.payload(),
            ) {
                Outcome::Pending | Outcome::Conflict => Ok(Decoded::Pending),
                Outcome::Malformed => Err(WireError::Malformed),
                Outcome::Complete(done) => {
                    let udp = UdpPacket::new_checked(reasm.datagram(&done))?;
                    Ok(Decoded::Reassembled {
                        src: SocketAddr::new(src_ip, udp.src_port()),
                        dst: SocketAddr::new(dst_ip, udp.dst_port()),
                        done,
                        payload: udp.payload_range(),
                    })
                }
            }
        }
        Net::V6 => {
            let ip = Ipv6Packet::new_checked(packet)?;
            match ip.upper_layer()? {
                Ipv6Upper::Fragment => Ok(Decoded::Ipv6Fragment),
                Ipv6Upper::Protocol(IPPROTO_UDP, r) => {
                    let udp = UdpPacket::new_checked(&packet[r.clone()])?;
                    let p = udp.payload_range();
                    let base = off + r.start;
                    Ok(Decoded::Whole {
                        src: SocketAddr::new(IpAddr::V6(ip.src_addr()), udp.src_port()),
                        dst: SocketAddr::new(IpAddr::V6(ip.dst_addr()), udp.dst_port()),
                        payload: base + p.start..base + p.end,
                    })
                }
                Ipv6Upper::Protocol(..) => Ok(Decoded::NotUdp),
            }
        }
    }
}

mod input;
use input::Input;

#[cfg(test)]
mod tests;
