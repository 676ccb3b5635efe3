//! Writes UDP datagrams to a classic pcap file, as a capture on an Ethernet port would show
//! them: each wrapped in Ethernet + IPv4 (or IPv6) + UDP, and IPv4 datagrams above the MTU
//! split into fragments laid out the way Linux's `ip_fragment` does it. The simulator writes
//! its captures with this; tests use [`FrameBuilder`] to make hostile ones.

use std::fs::File;
use std::io::{self, Write};
use std::net::{IpAddr, SocketAddr};
use std::path::Path;

use super::CaptureError;
use super::ipv4::{Ipv4Header, Ipv4Packet};
use super::pcap::linktype;
use super::wire::{
    EthernetFrame, IPPROTO_UDP, Ipv6Packet, UdpPacket, checksum_add, checksum_fold, ethertype,
};

/// Timestamp resolution of the written file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TsResolution {
    /// The classic format every tool reads; timestamps lose their sub-microsecond part.
    Micro,
    /// Nanosecond pcap (magic a1b23c4d): timestamps round-trip exactly.
    Nano,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    pub resolution: TsResolution,
    /// Largest IP packet on the simulated link; IPv4 datagrams above it are fragmented.
    pub mtu: usize,
    pub src_mac: [u8; 6],
    pub dst_mac: [u8; 6],
    pub ttl: u8,
    /// Identification of the first datagram; each datagram takes the next.
    pub first_ident: u16,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            resolution: TsResolution::Nano,
            mtu: 1500,
            // Locally administered, so they can never clash with a real vendor's.
            src_mac: [0x02, 0x4c, 0x48, 0x50, 0x53, 0x01],
            dst_mac: [0x02, 0x4c, 0x48, 0x50, 0x53, 0x02],
            ttl: 64,
            first_ident: 1,
        }
    }
}

/// The largest UDP payload over IPv4 (65535 - 20 - 8) and over IPv6 (65535 - 8).
pub const MAX_UDP_PAYLOAD_V4: usize = 65507;
pub const MAX_UDP_PAYLOAD_V6: usize = 65527;
const ETH: usize = 14;
const IP4: usize = 20;
const IP6: usize = 40;
const UDP: usize = 8;

fn invalid(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

/// Turns UDP datagrams into Ethernet frames, reusing one frame buffer.
pub struct FrameBuilder {
    options: WriterOptions,
    ident: u16,
    frame: Vec<u8>,
}

impl FrameBuilder {
    pub fn new(options: WriterOptions) -> io::Result<Self> {
        // 68 is the smallest MTU IPv4 allows (RFC 791).
        if !(68..=65535).contains(&options.mtu) {
            return Err(invalid(format!(
                "MTU {} is outside 68..=65535",
                options.mtu
            )));
        }
        let frame = Vec::with_capacity(ETH + IP6 + UDP + MAX_UDP_PAYLOAD_V6);
        Ok(FrameBuilder {
            options,
            ident: options.first_ident,
            frame,
        })
    }

    /// Calls `emit` with each frame of one datagram, in order; returns how many there were.
    pub fn frames(
        &mut self,
        src: SocketAddr,
        dst: SocketAddr,
        payload: &[u8],
        mut emit: impl FnMut(&[u8]) -> io::Result<()>,
    ) -> io::Result<usize> {
        match (src.ip(), dst.ip()) {
            (IpAddr::V4(s), IpAddr::V4(d)) => {
                self.frames_v4(s, d, src.port(), dst.port(), payload, &mut emit)
            }
            (IpAddr::V6(s), IpAddr::V6(d)) => {
                if payload.len() > MAX_UDP_PAYLOAD_V6 {
                    return Err(invalid(format!(
                        "UDP payload of {} bytes is over the IPv6 limit",
                        payload.len()
                    )));
                }
                let udp_len = UDP + payload.len();
                self.start_frame(ethertype::IPV6, IP6 + udp_len);
                let mut pseudo = checksum_add(0, &s.octets());
                pseudo = checksum_add(pseudo, &d.octets());
                pseudo = checksum_add(pseudo, &(udp_len as u32).to_be_bytes());
                pseudo = checksum_add(pseudo, &[0, 0, 0, IPPROTO_UDP]);
                let ip = &mut self.frame[ETH..];
                // IPv6 is written unfragmented whatever the MTU: Ouster sensors send IPv4.
                Ipv6Packet::new_unchecked(&mut *ip).emit_header(
                    udp_len as u16,
                    IPPROTO_UDP,
                    self.options.ttl,
                    s,
                    d,
                );
                let udp = &mut ip[IP6..];
                UdpPacket::new_unchecked(&mut *udp).emit_header(
                    src.port(),
                    dst.port(),
                    udp_len as u16,
                );
                udp[UDP..].copy_from_slice(payload);
                UdpPacket::new_unchecked(udp).fill_checksum(pseudo);
                emit(&self.frame)?;
                Ok(1)
            }
            _ => Err(invalid(format!(
                "source {src} and destination {dst} are of different IP versions"
            ))),
        }
    }

    fn start_frame(&mut self, ethertype: u16, ip_len: usize) {
        self.frame.clear();
        self.frame.resize(ETH + ip_len, 0);
        let mut eth = EthernetFrame::new_unchecked(&mut self.frame[..]);
        eth.set_dst_addr(self.options.dst_mac);
        eth.set_src_addr(self.options.src_mac);
        eth.set_ethertype(ethertype);
    }

    fn frames_v4(
        &mut self,
        src: std::net::Ipv4Addr,
        dst: std::net::Ipv4Addr,
        sport: u16,
        dport: u16,
        payload: &[u8],
        emit: &mut impl FnMut(&[u8]) -> io::Result<()>,
    ) -> io::Result<usize> {
        if payload.len() > MAX_UDP_PAYLOAD_V4 {
            return Err(invalid(format!(
                "UDP payload of {} bytes is over the IPv4 limit",
                payload.len()
            )));
        }
        let udp_len = UDP + payload.len();
        let mut udp_header = [0u8; UDP];
        UdpPacket::new_unchecked(&mut udp_header[..]).emit_header(sport, dport, udp_len as u16);
        let mut sum = checksum_add(0, &src.octets());
        sum = checksum_add(sum, &dst.octets());
        sum = checksum_add(sum, &[0, IPPROTO_UDP]);
        sum = checksum_add(sum, &(udp_len as u16).to_be_bytes());
        sum = checksum_add(sum, &udp_header);
        let c = checksum_fold(checksum_add(sum, payload));
        udp_header[6..8].copy_from_slice(&(if c == 0 { 0xffff } else { c }).to_be_bytes());

        let ident = self.ident;
        self.ident = self.ident.wrapping_add(1);
        // Linux: every fragment but the last carries (mtu - header) rounded down to 8 bytes.
        let per_fragment = (self.options.mtu - IP4) & !7;
        let fragmented = udp_len > self.options.mtu - IP4;
        let mut offset = 0;
        let mut count = 0;
        while offset < udp_len {
            let len = (udp_len - offset).min(if fragmented { per_fragment } else { udp_len });
            let more = offset + len < udp_len;
            self.start_frame(ethertype::IPV4, IP4 + len);
            let header = Ipv4Header {
                src,
                dst,
                protocol: IPPROTO_UDP,
                ttl: self.options.ttl,
                ident,
                // Linux sets DF on datagrams that fit (path MTU discovery), never on fragments.
                dont_frag: !fragmented,
                more_frags: more,
                frag_offset: offset,
                total_len: (IP4 + len) as u16,
            };
            Ipv4Packet::new_unchecked(&mut self.frame[ETH..]).emit_header(&header);
            // This fragment's share of the UDP header followed by the payload.
            let data = &mut self.frame[ETH + IP4..];
            let end = offset + len;
            let h_end = end.min(UDP);
            if offset < UDP {
                data[..h_end - offset].copy_from_slice(&udp_header[offset..h_end]);
            }
            let p_start = offset.max(UDP);
            data[p_start - offset..].copy_from_slice(&payload[p_start - UDP..end - UDP]);
            emit(&self.frame)?;
            offset = end;
            count += 1;
        }
        Ok(count)
    }
}

/// Buffers a file's bytes and writes them in whole 2 MiB pieces at 2 MiB offsets (the last
/// one shorter), where `BufWriter` writes whatever it holds when the next write does not
/// fit, at any offset.
///
/// Why: file systems with large folios (ext4 and xfs on recent Linux) keep each aligned
/// 2 MiB written in one piece as one 2 MiB page-cache folio, which a reader's mapping then
/// takes with one page-table entry instead of 512 (`capture::pcap`'s reader maps captures).
/// Measured with `examples/pcap_profile` on one capture (RNG19, 52 MB, ext4, Linux 6.18):
/// written in 64 KiB pieces it replays at 94-130k packets/s, in aligned 2 MiB pieces at
/// 116-163k. Elsewhere it is a plain buffered writer.
pub struct ChunkWriter<W: Write> {
    out: W,
    buf: Vec<u8>,
    /// Bytes written to `out` so far: the next piece ends at the next multiple of CHUNK.
    offset: u64,
}

impl<W: Write> ChunkWriter<W> {
    pub const CHUNK: usize = 2 << 20;

    pub fn new(out: W) -> Self {
        ChunkWriter {
            out,
            buf: Vec::with_capacity(Self::CHUNK),
            offset: 0,
        }
    }

    /// How many bytes the buffer takes before the piece it holds ends on a CHUNK boundary.
    fn room(&self) -> usize {
        let into = (self.offset % Self::CHUNK as u64) as usize + self.buf.len();
        Self::CHUNK - into
    }

    fn write_buffer(&mut self) -> io::Result<()> {
        self.out.write_all(&self.buf)?;
        self.offset += self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }
}

impl<W: Write> Write for ChunkWriter<W> {
    fn write(&mut self, data: &[u8]) -> io::Result<usize> {
        let n = data.len().min(self.room());
        self.buf.extend_from_slice(&data[..n]);
        if self.room() == 0 {
            self.write_buffer()?;
        }
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        if !self.buf.is_empty() {
            self.write_buffer()?;
        }
        self.out.flush()
    }
}

impl<W: Write> Drop for ChunkWriter<W> {
    /// Writes what is buffered, as `BufWriter` does (errors are lost here: call `flush`).
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

/// Writes classic pcap with Ethernet framing.
pub struct PcapWriter<W: Write = ChunkWriter<File>> {
    name: String,
    out: W,
    builder: FrameBuilder,
    nanos: bool,
    frames: u64,
}

/// Snap length written in the header: tcpdump's default, above any frame written here.
const SNAPLEN: u32 = 262_144;

impl PcapWriter {
    /// Creates (or truncates) `path` and writes the file header.
    pub fn create(path: impl AsRef<Path>, options: WriterOptions) -> Result<Self, CaptureError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let file = File::create(path).map_err(|source| CaptureError::Io {
            path: name.clone(),
            source,
        })?;
        Self::new(name, ChunkWriter::new(file), options)
    }
}

impl<W: Write> PcapWriter<W> {
    /// Writes the file header to `out`; `name` stands for it in error messages.
    pub fn new(
        name: impl Into<String>,
        mut out: W,
        options: WriterOptions,
    ) -> Result<Self, CaptureError> {
        let name = name.into();
        let nanos = options.resolution == TsResolution::Nano;
        let res = (|| {
            let builder = FrameBuilder::new(options)?;
            let magic: u32 = if nanos { 0xa1b2_3c4d } else { 0xa1b2_c3d4 };
            let mut h = Vec::with_capacity(24);
            h.extend_from_slice(&magic.to_le_bytes());
            h.extend_from_slice(&2u16.to_le_bytes());
            h.extend_from_slice(&4u16.to_le_bytes());
            h.extend_from_slice(&[0; 8]); // thiszone, sigfigs
            h.extend_from_slice(&SNAPLEN.to_le_bytes());
            h.extend_from_slice(&linktype::ETHERNET.to_le_bytes());
            out.write_all(&h)?;
            Ok(builder)
        })();
        match res {
            Ok(builder) => Ok(PcapWriter {
                name,
                out,
                builder,
                nanos,
                frames: 0,
            }),
            Err(source) => Err(CaptureError::Io { path: name, source }),
        }
    }

    fn io_err(&self, source: io::Error) -> CaptureError {
        CaptureError::Io {
            path: self.name.clone(),
            source,
        }
    }

    /// Writes one datagram (as one or more frames, all with the same timestamp).
    pub fn write_udp(
        &mut self,
        timestamp_ns: u64,
        src: SocketAddr,
        dst: SocketAddr,
        payload: &[u8],
    ) -> Result<(), CaptureError> {
        let nanos = self.nanos;
        let out = &mut self.out;
        match self.builder.frames(src, dst, payload, |f| {
            write_record(out, nanos, timestamp_ns, f)
        }) {
            Ok(n) => {
                self.frames += n as u64;
                Ok(())
            }
            Err(e) => Err(self.io_err(e)),
        }
    }

    /// Writes one link-layer frame as it is (for hand-made or reordered frames).
    pub fn write_frame(&mut self, timestamp_ns: u64, frame: &[u8]) -> Result<(), CaptureError> {
        match write_record(&mut self.out, self.nanos, timestamp_ns, frame) {
            Ok(()) => {
                self.frames += 1;
                Ok(())
            }
            Err(e) => Err(self.io_err(e)),
        }
    }

    /// Records written so far.
    pub fn frames_written(&self) -> u64 {
        self.frames
    }

    /// Flushes and hands back the output.
    pub fn finish(mut self) -> Result<W, CaptureError> {
        match self.out.flush() {
            Ok(()) => Ok(self.out),
            Err(e) => Err(self.io_err(e)),
        }
    }
}

fn write_record<W: Write>(
    out: &mut W,
    nanos: bool,
    timestamp_ns: u64,
    frame: &[u8],
) -> io::Result<()> {
    let sec = u32::try_from(timestamp_ns / 1_000_000_000).map_err(|_| {
        invalid(format!(
            "timestamp {timestamp_ns} ns is past what pcap can hold (year 2106)"
        ))
    })?;
    let sub = (timestamp_ns % 1_000_000_000) as u32;
    let frac = if nanos { sub } else { sub / 1000 };
    let len = frame.len() as u32;
    let mut h = [0u8; 16];
    h[0..4].copy_from_slice(&sec.to_le_bytes());
    h[4..8].copy_from_slice(&frac.to_le_bytes());
    h[8..12].copy_from_slice(&len.to_le_bytes());
    h[12..16].copy_from_slice(&len.to_le_bytes());
    out.write_all(&h)?;
    out.write_all(frame)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::wire::checksum_add;

    fn v4(a: &str) -> SocketAddr {
        a.parse().unwrap()
    }

    fn frames_of(payload_len: usize, mtu: usize) -> Vec<Vec<u8>> {
        let mut b = FrameBuilder::new(WriterOptions {
            mtu,
            first_ident: 0x1234,
            ..Default::default()
        })
        .unwrap();
        let payload: Vec<u8> = (0..payload_len).map(|i| (i * 7) as u8).collect();
        let mut out = Vec::new();
        b.frames(v4("192.0.2.10:7502"), v4("192.0.2.1:7502"), &payload, |f| {
            out.push(f.to_vec());
            Ok(())
        })
        .unwrap();
        out
    }

    /// A sink that keeps the size of every write it is given.
    #[derive(Default)]
    struct Pieces {
        bytes: Vec<u8>,
        sizes: Vec<usize>,
    }

    impl Write for Pieces {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            self.bytes.extend_from_slice(b);
            self.sizes.push(b.len());
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn chunk_writer_writes_whole_aligned_pieces_and_loses_nothing() {
        const C: usize = ChunkWriter::<Pieces>::CHUNK;
        let data: Vec<u8> = (0..(5 * C + C / 2)).map(|i| (i * 31 % 251) as u8).collect();
        let mut w = ChunkWriter::new(Pieces::default());
        // Writes of odd sizes (records), some larger than a piece, and a flush part way.
        let mut at = 0;
        let mut flushed = false;
        for n in [1000, 24_930, C + 77, 3 * C].into_iter().cycle() {
            if at == data.len() {
                break;
            }
            let n = n.min(data.len() - at);
            w.write_all(&data[at..at + n]).unwrap();
            at += n;
            if !flushed && at > 3 * C {
                w.flush().unwrap();
                flushed = true;
            }
        }
        w.flush().unwrap();
        let out = std::mem::take(&mut w.out);
        assert_eq!(out.bytes, data, "every byte, in order");
        // Every piece ends on a CHUNK boundary but the one the flush cut short and the last;
        // none is larger than a CHUNK.
        let mut end = 0;
        let mut unaligned = 0;
        for n in &out.sizes {
            end += n;
            unaligned += usize::from(end % C != 0);
            assert!(*n <= C, "pieces {:?}", out.sizes);
        }
        assert_eq!(unaligned, 2, "pieces {:?}", out.sizes);
        assert!(out.sizes.len() >= 6);
    }

    #[test]
    fn chunk_writer_flushes_on_drop() {
        let mut sink = Vec::new();
        {
            let mut w = ChunkWriter::new(&mut sink);
            w.write_all(b"pcap").unwrap();
        }
        assert_eq!(sink, b"pcap");
    }

    #[test]
    fn fragments_are_laid_out_like_linux() {
        // 24896-byte lidar payload + 8-byte UDP header at MTU 1500: 16 x 1480 + 1224.
        let frames = frames_of(24896, 1500);
        assert_eq!(frames.len(), 17);
        let mut reassembled = Vec::new();
        for (k, f) in frames.iter().enumerate() {
            let ip = Ipv4Packet::new_checked(&f[14..]).unwrap();
            assert!(ip.verify_checksum(), "fragment {k} header checksum");
            assert_eq!(ip.ident(), 0x1234);
            assert_eq!(ip.frag_offset(), k * 1480);
            assert_eq!(ip.more_frags(), k < 16);
            assert!(!ip.dont_frag());
            assert_eq!(
                usize::from(ip.total_len()),
                if k < 16 { 1500 } else { 20 + 1224 }
            );
            assert_eq!(f.len(), 14 + usize::from(ip.total_len()));
            reassembled.extend_from_slice(ip.payload());
        }
        // The UDP checksum covers the whole datagram: summing it with the pseudo-header is 0.
        let mut sum = checksum_add(0, &[192, 0, 2, 10, 192, 0, 2, 1, 0, 17]);
        sum = checksum_add(sum, &(reassembled.len() as u16).to_be_bytes());
        assert_eq!(checksum_fold(checksum_add(sum, &reassembled)), 0);
        assert_eq!(u16::from_be_bytes([reassembled[4], reassembled[5]]), 24904);
    }

    #[test]
    fn a_datagram_that_fits_is_one_packet_with_df() {
        let f = frames_of(1472, 1500);
        assert_eq!(f.len(), 1);
        let ip = Ipv4Packet::new_checked(&f[0][14..]).unwrap();
        assert!(ip.dont_frag() && !ip.is_fragment());
        assert_eq!(ip.total_len(), 1500);
        let f = frames_of(1473, 1500);
        assert_eq!(
            f.iter().map(|f| f.len() - 14).collect::<Vec<_>>(),
            vec![1500, 21]
        );
        // Odd MTUs round each fragment down to 8 bytes: (1400 - 20) & !7 = 1376.
        let f = frames_of(3000, 1400);
        assert_eq!(
            f.iter().map(|f| f.len() - 34).collect::<Vec<_>>(),
            vec![1376, 1376, 256]
        );
        assert_eq!(frames_of(0, 1500).len(), 1);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let mut b = FrameBuilder::new(WriterOptions::default()).unwrap();
        let ok = |_: &[u8]| Ok(());
        assert!(
            b.frames(v4("1.2.3.4:1"), v4("1.2.3.5:2"), &vec![0; 65508], ok)
                .is_err()
        );
        assert!(
            b.frames(v4("1.2.3.4:1"), "[::1]:2".parse().unwrap(), &[], ok)
                .is_err()
        );
        assert!(
            FrameBuilder::new(WriterOptions {
                mtu: 67,
                ..Default::default()
            })
            .is_err()
        );
        let mut w = PcapWriter::new("mem", Vec::new(), WriterOptions::default()).unwrap();
        assert!(
            w.write_udp(u64::MAX, v4("1.2.3.4:1"), v4("1.2.3.5:2"), &[])
                .is_err()
        );
    }
}
