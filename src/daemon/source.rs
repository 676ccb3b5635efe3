//! The socket reader thread: live UDP -> pooled buffers -> a bounded channel to the pipeline.
//!
//! The reader never waits on the pipeline. A datagram is copied into a buffer taken from a
//! fixed pool (a second channel holding the free buffers); when the pool is empty or the queue
//! full, the datagram is dropped and counted as a queue overflow, so a slow scan costs packets,
//! never a full socket buffer. Buffers go back to the pool after decoding, so the steady state
//! allocates nothing (a buffer grows once to the largest datagram it carried).

use crate::capture::udp::UdpSource;
use crate::capture::{DatagramSource, Next};
use crossbeam::channel::{self, Receiver, Sender, TrySendError};
use std::net::IpAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::thread::JoinHandle;
use std::time::Duration;

/// Which of the sensor's streams a datagram arrived on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    Lidar,
    Imu,
}

/// One datagram in a pooled buffer.
pub struct Packet {
    pub buf: Vec<u8>,
    pub stream: Stream,
    pub timestamp_ns: u64,
}

/// What the reader counted; read by the pipeline thread for stats.
#[derive(Default)]
pub struct ReaderCounters {
    pub datagrams: AtomicU64,
    /// From an address other than the sensor's (with `sensor.source_filter`).
    pub foreign: AtomicU64,
    /// Dropped because the pipeline was behind (pool empty or queue full).
    pub queue_overflows: AtomicU64,
    /// Datagrams the kernel dropped (socket receive buffer full).
    pub kernel_drops: AtomicU64,
    /// Longer than the receive buffer.
    pub oversize: AtomicU64,
    /// recvmsg/poll failures (the reader carries on after each).
    pub socket_errors: AtomicU64,
}

pub struct ReaderSettings {
    pub lidar_port: u16,
    pub imu_port: u16,
    /// Keep only datagrams from this address.
    pub only_from: Option<IpAddr>,
    pub queue_packets: usize,
}

/// The pipeline side of the reader: packets in, buffers back.
pub struct ReaderHandle {
    pub packets: Receiver<Packet>,
    free: Sender<Vec<u8>>,
    pub counters: Arc<ReaderCounters>,
    thread: Option<JoinHandle<()>>,
}

/// A fresh buffer's capacity: a 128-beam RNG19 lidar packet (~25 KB) fits without growing.
const INITIAL_BUFFER: usize = 32 << 10;

/// Starts the reader thread on an already bound source. It stops when `stop` is set (within
/// the source's poll timeout) or when the pipeline side is dropped.
pub fn spawn(
    mut source: UdpSource,
    settings: ReaderSettings,
    stop: Arc<AtomicBool>,
) -> std::io::Result<ReaderHandle> {
    let n = settings.queue_packets;
    let (tx, rx) = channel::bounded::<Packet>(n);
    let (free_tx, free_rx) = channel::bounded::<Vec<u8>>(n);
    for _ in 0..n {
        // Cannot fail: the pool channel has room for exactly n buffers.
        let _ = free_tx.try_send(Vec::with_capacity(INITIAL_BUFFER));
    }
    let counters = Arc::new(ReaderCounters::default());
    let c = counters.clone();
    // The reader returns a buffer itself when the queue is full.
    let free_back = free_tx.clone();
    let thread = std::thread::Builder::new()
        .name("livehps-udp".into())
        .spawn(move || {
            let mut logged_error = false;
            while !stop.load(Relaxed) {
                // Read before next(): the datagram borrows the source. One datagram stale at most.
                let st = *source.stats();
                c.kernel_drops.store(st.kernel_drops, Relaxed);
                c.oversize.store(st.oversize, Relaxed);
                let next = source.next();
                let d = match next {
                    Ok(Next::Datagram(d)) => d,
                    Ok(Next::Idle) => continue,
                    Ok(Next::End) => break,
                    Err(e) => {
                        // ICMP errors and the like surface here; they are no reason to stop.
                        c.socket_errors.fetch_add(1, Relaxed);
                        if !logged_error {
                            tracing::warn!("{e} (counted; further socket errors are only counted)");
                            logged_error = true;
                        }
                        std::thread::sleep(Duration::from_millis(10));
                        continue;
                    }
                };
                c.datagrams.fetch_add(1, Relaxed);
                let port = d.dst.port();
                let stream = if port == settings.lidar_port {
                    Stream::Lidar
                } else if port == settings.imu_port {
                    Stream::Imu
                } else {
                    c.foreign.fetch_add(1, Relaxed);
                    continue;
                };
                if settings
                    .only_from
                    .is_some_and(|ip| !same_ip(ip, d.src.ip()))
                {
                    c.foreign.fetch_add(1, Relaxed);
                    continue;
                }
                let Ok(mut buf) = free_rx.try_recv() else {
                    c.queue_overflows.fetch_add(1, Relaxed);
                    continue;
                };
                buf.clear();
                buf.extend_from_slice(d.payload);
                let p = Packet {
                    buf,
                    stream,
                    timestamp_ns: d.timestamp_ns,
                };
                match tx.try_send(p) {
                    Ok(()) => {}
                    Err(TrySendError::Full(p)) => {
                        c.queue_overflows.fetch_add(1, Relaxed);
                        let _ = free_back.try_send(p.buf);
                    }
                    Err(TrySendError::Disconnected(_)) => break,
                }
            }
        })?;
    Ok(ReaderHandle {
        packets: rx,
        free: free_tx,
        counters,
        thread: Some(thread),
    })
}

/// IPv4 and IPv4-mapped IPv6 forms of one address are the same sender.
fn same_ip(a: IpAddr, b: IpAddr) -> bool {
    a.to_canonical() == b.to_canonical()
}

impl ReaderHandle {
    /// Returns a packet's buffer to the pool.
    pub fn recycle(&self, buf: Vec<u8>) {
        // The pool has room for every buffer there is, so this never fails while the reader
        // runs; after it stopped, a lost buffer no longer matters.
        let _ = self.free.try_send(buf);
    }

    /// Waits for the reader thread to finish (after `stop` was set).
    pub fn join(&mut self) {
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                tracing::error!("the UDP reader thread panicked");
            }
        }
    }
}
