//! Steady-state replay of a fragmented capture allocates nothing: the reader reuses its
//! record buffer and reassembly slots. Its own test binary, because it replaces the global
//! allocator with one that counts.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};

use livehps::capture::pcap::PcapReader;
use livehps::capture::pcap_write::{PcapWriter, WriterOptions};
use livehps::capture::{DatagramSource, Next};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Only this test's thread is counted: the harness may allocate on its own threads.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steady_state_pcap_reading_allocates_nothing_per_packet() {
    let path = std::env::temp_dir().join(format!("livehps-alloc-{}.pcap", std::process::id()));
    let lidar_src: SocketAddr = "192.0.2.10:7502".parse().unwrap();
    let lidar_dst: SocketAddr = "192.0.2.1:7502".parse().unwrap();
    let imu_src: SocketAddr = "192.0.2.10:7503".parse().unwrap();
    let imu_dst: SocketAddr = "192.0.2.1:7503".parse().unwrap();
    let lidar: Vec<u8> = (0..24896).map(|i| i as u8).collect();
    let mut w = PcapWriter::create(&path, WriterOptions::default()).unwrap();
    let n = 400u64;
    for k in 0..n {
        // 17 fragments per lidar packet, an unfragmented IMU packet every tenth.
        w.write_udp(k * 781_250, lidar_src, lidar_dst, &lidar)
            .unwrap();
        if k % 10 == 0 {
            w.write_udp(k * 781_250 + 1, imu_src, imu_dst, &[0x5a; 48])
                .unwrap();
        }
    }
    w.finish().unwrap();

    let mut r = PcapReader::open(&path).unwrap();
    let mut seen = 0u64;
    let mut bytes = 0usize;
    let mut read = |r: &mut PcapReader, count: Option<u64>| loop {
        if count.is_some_and(|c| seen >= c) {
            return;
        }
        match r.next().unwrap() {
            Next::Datagram(d) => {
                seen += 1;
                bytes += d.payload.len();
            }
            Next::End => return,
            Next::Idle => unreachable!(),
        }
    };
    read(&mut r, Some(50));
    COUNTING.with(|c| c.set(true));
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    read(&mut r, None);
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(false));
    std::fs::remove_file(&path).ok();

    assert_eq!(seen, n + n / 10, "every datagram read");
    assert_eq!(bytes, n as usize * 24896 + (n / 10) as usize * 48);
    let s = r.stats();
    assert_eq!(
        (s.datagrams, s.frames, s.fragments_dropped, s.malformed),
        (n + n / 10, n * 17 + n / 10, 0, 0)
    );
    assert_eq!(
        after - before,
        0,
        "allocations while reading {} datagrams after warm-up",
        seen - 50
    );
}
