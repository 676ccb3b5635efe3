//! Packet sources: pcap/pcapng replay and live UDP, both yielding UDP datagrams.
//!
//! A source hands out one datagram at a time, borrowed from a buffer it owns and reuses, so
//! that steady-state reading allocates nothing. Which sensor and which stream (lidar or IMU)
//! a datagram belongs to is decided by [`route::SensorRouter`] from its source address and
//! destination port.

pub mod ipv4;
pub mod pcap;
pub mod pcap_write;
pub mod route;
pub mod udp;
pub mod wire;

use std::net::SocketAddr;

/// One UDP datagram as it arrived, borrowed from the source's reusable buffer.
#[derive(Debug, Clone, Copy)]
pub struct Datagram<'a> {
    /// Capture timestamp (pcap record time, or the receive time for live UDP), ns since epoch.
    pub timestamp_ns: u64,
    pub src: SocketAddr,
    pub dst: SocketAddr,
    pub payload: &'a [u8],
}

/// What a source says when asked for the next datagram.
#[derive(Debug)]
pub enum Next<'a> {
    Datagram(Datagram<'a>),
    /// Nothing arrived within the source's poll timeout (live sources only).
    Idle,
    /// The capture is exhausted (file sources only).
    End,
}

/// A source of UDP datagrams.
pub trait DatagramSource {
    fn next(&mut self) -> Result<Next<'_>, CaptureError>;
    /// Counters of what the source saw and dropped below the UDP layer.
    fn stats(&self) -> &SourceStats;
}

/// Counters kept by every source. Per-reason drop counters say why something never became a
/// datagram; nothing is dropped silently.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct SourceStats {
    /// Link-layer frames (pcap records) or datagrams (UDP) seen.
    pub frames: u64,
    /// UDP datagrams handed out.
    pub datagrams: u64,
    /// Frames that were not IPv4/IPv6 UDP (ARP, TCP, ...).
    pub non_udp: u64,
    /// Frames whose headers were malformed or cut short.
    pub malformed: u64,
    /// IP fragments that never completed a datagram: IPv4 fragments timed out, evicted,
    /// contradicting each other or left over at the end of a capture, and every IPv6
    /// fragment (IPv6 fragments are not reassembled).
    pub fragments_dropped: u64,
    /// Datagrams the kernel dropped before we read them (live UDP, where reported).
    pub kernel_drops: u64,
    /// Datagrams larger than the receive buffer (truncated by the kernel, dropped by us).
    pub oversize: u64,
    /// A truncated final record in a capture file.
    pub truncated: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a pcap or pcapng file: {detail}")]
    Format { path: String, detail: String },
    #[error("{path}: corrupt capture at byte offset {offset}: {detail}")]
    Corrupt {
        path: String,
        offset: u64,
        detail: String,
    },
    #[error("{path}: unsupported link type {linktype}")]
    LinkType { path: String, linktype: u32 },
    #[error("udp socket {addr}: {detail}")]
    Socket { addr: String, detail: String },
}
