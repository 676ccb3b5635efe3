//! Shared by the pipeline allocation tests (each its own test binary, because the counter is
//! global): a counting global allocator and the bundled demo's scans.

use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::scan::LidarScan;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

pub struct Counting;
pub static ALLOCS: AtomicU64 = AtomicU64::new(0);
pub static LIVE: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        LIVE.fetch_add(l.size() as u64, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as u64, Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        LIVE.fetch_add(n as u64, Ordering::Relaxed);
        LIVE.fetch_sub(l.size() as u64, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

pub fn demo_scans(root: &std::path::Path) -> (SensorInfo, Vec<LidarScan>) {
    let cap = root.join("data/demo/walkway/capture.pcap");
    let info = SensorInfo::from_file(&cap.with_file_name("metadata.json")).unwrap();
    let mut set = SensorSet::new(vec![info.clone()], DecodeOptions::default()).unwrap();
    let mut reader = PcapReader::open(&cap).unwrap();
    let mut scans = Vec::new();
    while let Next::Datagram(d) = reader.next().unwrap() {
        set.push(&d, |_, ev| {
            if let SensorEvent::Scan(s) = ev {
                scans.push(s.clone())
            }
        });
    }
    (info, scans)
}
