//! Zero-copy views of the link, IPv6 and UDP headers found in captures (IPv4 is in
//! [`super::ipv4`]), in the style of smoltcp: a struct over `T: AsRef<[u8]>`, a `field` module
//! of byte ranges, and `new_checked` that validates lengths once so that the accessors can
//! index without further checks.

use std::net::Ipv6Addr;

/// Why a header could not be read. Both are counted as `malformed` by the sources.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireError {
    /// The buffer is shorter than the header or than the length the header claims.
    Truncated,
    /// A field holds an impossible value (wrong version, length below the header size).
    Malformed,
}

pub type Field = core::ops::Range<usize>;

pub(crate) fn be16(b: &[u8], f: Field) -> u16 {
    u16::from_be_bytes([b[f.start], b[f.start + 1]])
}

fn put16(b: &mut [u8], f: Field, v: u16) {
    b[f].copy_from_slice(&v.to_be_bytes());
}

/// Ones'-complement sum of `data` added to `acc` (RFC 1071), not yet folded.
pub fn checksum_add(mut acc: u32, data: &[u8]) -> u32 {
    let mut chunks = data.chunks_exact(2);
    for c in &mut chunks {
        acc = acc.wrapping_add(u32::from(u16::from_be_bytes([c[0], c[1]])));
    }
    if let [last] = chunks.remainder() {
        acc = acc.wrapping_add(u32::from(*last) << 8);
    }
    acc
}

/// Folds a sum from [`checksum_add`] into the 16-bit one's-complement checksum.
pub fn checksum_fold(mut acc: u32) -> u16 {
    while acc > 0xffff {
        acc = (acc & 0xffff) + (acc >> 16);
    }
    !(acc as u16)
}

pub mod ethertype {
    pub const IPV4: u16 = 0x0800;
    pub const IPV6: u16 = 0x86dd;
    pub const ARP: u16 = 0x0806;
    /// 802.1Q, 802.1ad (QinQ outer tag) and the pre-standard QinQ value.
    pub const VLAN_TAGS: [u16; 3] = [0x8100, 0x88a8, 0x9100];
}

/// An Ethernet II frame. VLAN tags are handled by [`EthernetFrame::network`].
#[derive(Debug, Clone)]
pub struct EthernetFrame<T: AsRef<[u8]>> {
    buffer: T,
}

mod eth {
    use super::Field;
    pub const DST: Field = 0..6;
    pub const SRC: Field = 6..12;
    pub const ETHERTYPE: Field = 12..14;
    pub const HEADER_LEN: usize = 14;
    pub const VLAN_TAG_LEN: usize = 4;
}

impl<T: AsRef<[u8]>> EthernetFrame<T> {
    pub const HEADER_LEN: usize = eth::HEADER_LEN;

    pub const fn new_unchecked(buffer: T) -> Self {
        EthernetFrame { buffer }
    }

    pub fn new_checked(buffer: T) -> Result<Self, WireError> {
        if buffer.as_ref().len() < eth::HEADER_LEN {
            return Err(WireError::Truncated);
        }
        Ok(EthernetFrame { buffer })
    }

    pub fn dst_addr(&self) -> [u8; 6] {
        let mut a = [0; 6];
        a.copy_from_slice(&self.buffer.as_ref()[eth::DST]);
        a
    }

    pub fn src_addr(&self) -> [u8; 6] {
        let mut a = [0; 6];
        a.copy_from_slice(&self.buffer.as_ref()[eth::SRC]);
        a
    }

    pub fn ethertype(&self) -> u16 {
        be16(self.buffer.as_ref(), eth::ETHERTYPE)
    }

    pub fn into_inner(self) -> T {
        self.buffer
    }
}

impl<T: AsRef<[u8]> + ?Sized> EthernetFrame<&T> {
    /// The ethertype and offset of the network-layer packet, looking through any number of
    /// stacked VLAN tags (a switch mirror port often adds one, QinQ two).
    pub fn network(&self) -> Result<(u16, usize), WireError> {
        skip_vlan_tags(self.buffer.as_ref(), self.ethertype(), eth::HEADER_LEN)
    }
}

/// Follows VLAN tags starting at `offset` (where the tag's TCI would begin).
pub(crate) fn skip_vlan_tags(
    frame: &[u8],
    mut ethertype: u16,
    mut offset: usize,
) -> Result<(u16, usize), WireError> {
    while ethertype::VLAN_TAGS.contains(&ethertype) {
        let end = offset + eth::VLAN_TAG_LEN;
        if frame.len() < end {
            return Err(WireError::Truncated);
        }
        ethertype = be16(frame, offset + 2..end);
        offset = end;
    }
    Ok((ethertype, offset))
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> EthernetFrame<T> {
    pub fn set_dst_addr(&mut self, a: [u8; 6]) {
        self.buffer.as_mut()[eth::DST].copy_from_slice(&a);
    }

    pub fn set_src_addr(&mut self, a: [u8; 6]) {
        self.buffer.as_mut()[eth::SRC].copy_from_slice(&a);
    }

    pub fn set_ethertype(&mut self, v: u16) {
        put16(self.buffer.as_mut(), eth::ETHERTYPE, v);
    }
}

/// Offsets of the protocol field in Linux "cooked" captures (`tcpdump -i any`).
pub mod cooked {
    use super::Field;
    /// LINKTYPE_LINUX_SLL: 16-byte header, protocol last.
    pub const SLL_PROTOCOL: Field = 14..16;
    pub const SLL_HEADER_LEN: usize = 16;
    /// LINKTYPE_LINUX_SLL2: 20-byte header, protocol first.
    pub const SLL2_PROTOCOL: Field = 0..2;
    pub const SLL2_HEADER_LEN: usize = 20;
}

/// An IPv6 packet (fixed header; extension headers are walked by [`Ipv6Packet::upper_layer`]).
#[derive(Debug, Clone)]
pub struct Ipv6Packet<T: AsRef<[u8]>> {
    buffer: T,
}

mod ip6 {
    use super::Field;
    pub const VER_TC_FLOW: Field = 0..4;
    pub const PAYLOAD_LEN: Field = 4..6;
    pub const NEXT_HEADER: usize = 6;
    pub const HOP_LIMIT: usize = 7;
    pub const SRC_ADDR: Field = 8..24;
    pub const DST_ADDR: Field = 24..40;
    pub const HEADER_LEN: usize = 40;
}

/// Where an IPv6 packet's upper-layer data lies, after its extension headers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ipv6Upper {
    /// Protocol number and the byte range of its data within the IPv6 packet.
    Protocol(u8, Field),
    /// A real (non-atomic) fragment: IPv6 fragments are not reassembled.
    Fragment,
}

pub const IPPROTO_UDP: u8 = 17;

impl<T: AsRef<[u8]>> Ipv6Packet<T> {
    pub const HEADER_LEN: usize = ip6::HEADER_LEN;

    pub const fn new_unchecked(buffer: T) -> Self {
        Ipv6Packet { buffer }
    }

    /// Checks the version and that the buffer holds the payload length the header claims
    /// (bytes past it, such as Ethernet padding, are allowed and ignored).
    pub fn new_checked(buffer: T) -> Result<Self, WireError> {
        let p = Ipv6Packet { buffer };
        let b = p.buffer.as_ref();
        if b.len() < ip6::HEADER_LEN {
            return Err(WireError::Truncated);
        }
        if b[0] >> 4 != 6 {
            return Err(WireError::Malformed);
        }
        if b.len() < p.total_len() {
            return Err(WireError::Truncated);
        }
        Ok(p)
    }

    pub fn payload_len(&self) -> u16 {
        be16(self.buffer.as_ref(), ip6::PAYLOAD_LEN)
    }

    /// Header plus payload; a jumbogram (payload length 0) is not supported and reads as 40.
    pub fn total_len(&self) -> usize {
        ip6::HEADER_LEN + usize::from(self.payload_len())
    }

    pub fn next_header(&self) -> u8 {
        self.buffer.as_ref()[ip6::NEXT_HEADER]
    }

    pub fn hop_limit(&self) -> u8 {
        self.buffer.as_ref()[ip6::HOP_LIMIT]
    }

    pub fn src_addr(&self) -> Ipv6Addr {
        addr16(&self.buffer.as_ref()[ip6::SRC_ADDR])
    }

    pub fn dst_addr(&self) -> Ipv6Addr {
        addr16(&self.buffer.as_ref()[ip6::DST_ADDR])
    }

    /// Walks the extension headers (bounded, so a crafted chain cannot loop for long) to
    /// the upper-layer protocol.
    pub fn upper_layer(&self) -> Result<Ipv6Upper, WireError> {
        const HOP_BY_HOP: u8 = 0;
        const ROUTING: u8 = 43;
        const FRAGMENT: u8 = 44;
        const AUTH: u8 = 51;
        const DEST_OPTS: u8 = 60;
        let b = self.buffer.as_ref();
        let end = self.total_len();
        let mut next = self.next_header();
        let mut at = ip6::HEADER_LEN;
        for _ in 0..8 {
            let hdr_len = match next {
                HOP_BY_HOP | ROUTING | DEST_OPTS | FRAGMENT | AUTH => {
                    if at + 8 > end {
                        return Err(WireError::Truncated);
                    }
                    match next {
                        FRAGMENT => 8,
                        AUTH => (usize::from(b[at + 1]) + 2) * 4,
                        _ => (usize::from(b[at + 1]) + 1) * 8,
                    }
                }
                proto => return Ok(Ipv6Upper::Protocol(proto, at..end)),
            };
            if next == FRAGMENT {
                let off_flags = be16(b, at + 2..at + 4);
                // An atomic fragment (offset 0, no more fragments) is a whole datagram.
                if off_flags & 0xfff9 != 0 {
                    return Ok(Ipv6Upper::Fragment);
                }
            }
            if at + hdr_len > end {
                return Err(WireError::Truncated);
            }
            next = b[at];
            at += hdr_len;
        }
        Err(WireError::Malformed)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Ipv6Packet<T> {
    /// Writes a fixed header with no extension headers.
    pub fn emit_header(
        &mut self,
        payload_len: u16,
        next: u8,
        hops: u8,
        src: Ipv6Addr,
        dst: Ipv6Addr,
    ) {
        let b = self.buffer.as_mut();
        b[ip6::VER_TC_FLOW].copy_from_slice(&[0x60, 0, 0, 0]);
        put16(b, ip6::PAYLOAD_LEN, payload_len);
        b[ip6::NEXT_HEADER] = next;
        b[ip6::HOP_LIMIT] = hops;
        b[ip6::SRC_ADDR].copy_from_slice(&src.octets());
        b[ip6::DST_ADDR].copy_from_slice(&dst.octets());
    }
}

fn addr16(b: &[u8]) -> Ipv6Addr {
    let mut a = [0; 16];
    a.copy_from_slice(b);
    Ipv6Addr::from(a)
}

/// A UDP datagram (header and payload).
#[derive(Debug, Clone)]
pub struct UdpPacket<T: AsRef<[u8]>> {
    buffer: T,
}

mod udp {
    use super::Field;
    pub const SRC_PORT: Field = 0..2;
    pub const DST_PORT: Field = 2..4;
    pub const LENGTH: Field = 4..6;
    pub const CHECKSUM: Field = 6..8;
    pub const HEADER_LEN: usize = 8;
}

impl<T: AsRef<[u8]>> UdpPacket<T> {
    pub const HEADER_LEN: usize = udp::HEADER_LEN;

    pub const fn new_unchecked(buffer: T) -> Self {
        UdpPacket { buffer }
    }

    /// Checks that the length field covers the header and fits the buffer (bytes past it
    /// are allowed: IP payload padding).
    pub fn new_checked(buffer: T) -> Result<Self, WireError> {
        let p = UdpPacket { buffer };
        let b = p.buffer.as_ref();
        if b.len() < udp::HEADER_LEN {
            return Err(WireError::Truncated);
        }
        let len = usize::from(p.len());
        if len < udp::HEADER_LEN {
            return Err(WireError::Malformed);
        }
        if len > b.len() {
            return Err(WireError::Truncated);
        }
        Ok(p)
    }

    pub fn src_port(&self) -> u16 {
        be16(self.buffer.as_ref(), udp::SRC_PORT)
    }

    pub fn dst_port(&self) -> u16 {
        be16(self.buffer.as_ref(), udp::DST_PORT)
    }

    /// The length field: header plus payload.
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> u16 {
        be16(self.buffer.as_ref(), udp::LENGTH)
    }

    pub fn checksum(&self) -> u16 {
        be16(self.buffer.as_ref(), udp::CHECKSUM)
    }

    /// Byte range of the payload within the buffer.
    pub fn payload_range(&self) -> Field {
        udp::HEADER_LEN..usize::from(self.len())
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> UdpPacket<&'a T> {
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[self.payload_range()]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> UdpPacket<T> {
    pub fn emit_header(&mut self, src_port: u16, dst_port: u16, len: u16) {
        let b = self.buffer.as_mut();
        put16(b, udp::SRC_PORT, src_port);
        put16(b, udp::DST_PORT, dst_port);
        put16(b, udp::LENGTH, len);
        put16(b, udp::CHECKSUM, 0);
    }

    /// Fills the checksum given the pseudo-header sum (addresses, protocol, length).
    pub fn fill_checksum(&mut self, pseudo_sum: u32) {
        let len = usize::from(self.len());
        let b = self.buffer.as_mut();
        put16(b, udp::CHECKSUM, 0);
        let c = checksum_fold(checksum_add(pseudo_sum, &b[..len]));
        // 0 means "no checksum" in UDP, so a computed 0 is sent as all ones.
        put16(b, udp::CHECKSUM, if c == 0 { 0xffff } else { c });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksum_matches_rfc1071_example() {
        // RFC 1071 section 3's worked example sums to 0xddf2 (checksum is its complement).
        let data = [0x00, 0x01, 0xf2, 0x03, 0xf4, 0xf5, 0xf6, 0xf7];
        assert_eq!(checksum_fold(checksum_add(0, &data)), !0xddf2);
    }

    #[test]
    fn vlan_tags_are_skipped_and_a_cut_tag_is_an_error() {
        let mut f = vec![0u8; 14];
        f[12..14].copy_from_slice(&0x88a8u16.to_be_bytes());
        f.extend_from_slice(&[0, 5, 0x81, 0x00, 0, 7, 0x08, 0x00]);
        let eth = EthernetFrame::new_checked(&f[..]).unwrap();
        assert_eq!(eth.network(), Ok((ethertype::IPV4, 22)));
        let cut = EthernetFrame::new_checked(&f[..20]).unwrap();
        assert_eq!(cut.network(), Err(WireError::Truncated));
    }

    #[test]
    fn udp_length_field_is_validated() {
        let mut d = [0u8; 12];
        UdpPacket::new_unchecked(&mut d[..]).emit_header(1, 2, 12);
        assert_eq!(UdpPacket::new_checked(&d[..]).unwrap().payload().len(), 4);
        UdpPacket::new_unchecked(&mut d[..]).emit_header(1, 2, 13);
        assert_eq!(
            UdpPacket::new_checked(&d[..]).err(),
            Some(WireError::Truncated)
        );
        UdpPacket::new_unchecked(&mut d[..]).emit_header(1, 2, 7);
        assert_eq!(
            UdpPacket::new_checked(&d[..]).err(),
            Some(WireError::Malformed)
        );
    }

    #[test]
    fn ipv6_walks_extension_headers_and_flags_fragments() {
        let mut p = [0u8; 40 + 8 + 8 + 8];
        Ipv6Packet::new_unchecked(&mut p[..]).emit_header(
            24,
            0,
            64,
            Ipv6Addr::LOCALHOST,
            Ipv6Addr::LOCALHOST,
        );
        p[40] = 44; // hop-by-hop -> fragment
        p[48] = IPPROTO_UDP; // fragment -> UDP, offset 0, M=0: atomic
        let v = Ipv6Packet::new_checked(&p[..]).unwrap();
        assert_eq!(
            v.upper_layer(),
            Ok(Ipv6Upper::Protocol(IPPROTO_UDP, 56..64))
        );
        p[51] = 1; // M flag set: a real fragment
        let v = Ipv6Packet::new_checked(&p[..]).unwrap();
        assert_eq!(v.upper_layer(), Ok(Ipv6Upper::Fragment));
        assert!(Ipv6Packet::new_checked(&p[..50]).is_err());
    }
}
