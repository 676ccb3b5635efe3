//! Steady-state decoding allocates nothing: packets -> validation (CRC, serial, init id) ->
//! scan assembly -> XYZ, for every profile. A counting global allocator proves it.

use livehps::ouster::decoder::{DecodeOptions, SensorDecoder};
use livehps::ouster::emit::PacketEmitter;
use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::synthetic_sensor;
use livehps::ouster::packet::{LidarProfile, PixelRepr};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn decode_assemble_and_project_allocate_nothing_per_packet() {
    for profile in LidarProfile::ALL {
        let info = synthetic_sensor("OS-1-64", 64, "1024x10", profile).unwrap();
        // Two frames of packets, prepared up front; frame ids are patched in place so the
        // stream never repeats a frame.
        let mut em = PacketEmitter::new(&info);
        let mut packets = Vec::new();
        em.emit_frame(
            0,
            |m| m as u64,
            |m, b| PixelRepr {
                range: (1000 + m * 8 + b) as u32 & !7,
                ..Default::default()
            },
            |p| packets.push(p.to_vec()),
        );
        let mut dec = SensorDecoder::new(info.clone(), DecodeOptions::default());
        let lut = XyzLut::new(&info, false);
        let mut points = vec![[0f32; 3]; info.columns_per_frame * info.pixels_per_column];
        let mut scans = 0u64;
        let mut run = |dec: &mut SensorDecoder,
                       packets: &mut [Vec<u8>],
                       frame: u32,
                       points: &mut [[f32; 3]]| {
            for p in packets.iter_mut() {
                set_frame_id(p, profile, frame, &info);
                dec.lidar(p, |s| {
                    lut.project(&s.range, points);
                    scans += 1;
                })
                .unwrap();
            }
        };
        for f in 0..3 {
            run(&mut dec, &mut packets, f, &mut points);
        }
        let before = ALLOCS.load(Ordering::Relaxed);
        for f in 3..23 {
            run(&mut dec, &mut packets, f, &mut points);
        }
        let after = ALLOCS.load(Ordering::Relaxed);
        assert_eq!(
            after - before,
            0,
            "{profile:?}: {} allocations in 20 frames",
            after - before
        );
        assert_eq!(scans, 23, "{profile:?}");
        assert_eq!(dec.stats().dropped(), 0);
    }
}

/// Rewrites a packet's frame id (and CRC) through the packet view.
fn set_frame_id(
    p: &mut [u8],
    _profile: LidarProfile,
    frame: u32,
    info: &livehps::ouster::metadata::SensorInfo,
) {
    use livehps::ouster::packet::{ColumnRepr, LidarHeaderRepr, LidarPacket};
    let fmt = info.packet_format();
    let mut pkt = LidarPacket::new_unchecked(p, &fmt);
    let mut h = LidarHeaderRepr::parse(&pkt);
    h.frame_id = frame;
    h.emit(&mut pkt);
    for i in 0..fmt.columns_per_packet {
        let mut c = ColumnRepr::parse(&pkt.column(i));
        c.frame_id = frame as u16;
        c.emit(&mut pkt.column_mut(i));
    }
    pkt.fill_crc();
}
