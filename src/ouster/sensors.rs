//! A set of sensors fed from one datagram source: routing plus one decoder per sensor.

use super::decoder::{DecodeOptions, DecodeStats, SensorDecoder};
use super::metadata::SensorInfo;
use super::packet::ImuRepr;
use super::packet::LidarProfile;
use super::scan::LidarScan;
use crate::capture::Datagram;
use crate::capture::route::{RouteStats, SensorEndpoint, SensorRouter, Stream};

/// What decoding a datagram produced.
pub enum SensorEvent<'a> {
    Scan(&'a LidarScan),
    Imu(&'a ImuRepr),
}

pub struct SensorSet {
    router: SensorRouter,
    decoders: Vec<SensorDecoder>,
}

#[derive(Debug, thiserror::Error)]
#[error("too many sensors (at most {})", crate::capture::route::MAX_SENSORS)]
pub struct TooManySensors;

impl SensorSet {
    /// One decoder per metadata. Sensors sharing ports are told apart by serial number.
    pub fn new(
        infos: Vec<SensorInfo>,
        options: DecodeOptions,
    ) -> Result<SensorSet, TooManySensors> {
        let mut router = SensorRouter::new();
        let mut decoders = Vec::with_capacity(infos.len());
        for info in infos {
            let format = info.packet_format();
            let serial_field = match (info.profile, format.header) {
                (LidarProfile::Legacy, _) | (_, None) => None,
                (_, Some(h)) => Some((h.prod_sn.offset, h.prod_sn.bytes)),
            };
            router
                .add(SensorEndpoint {
                    lidar_port: info.udp_port_lidar,
                    imu_port: info.udp_port_imu,
                    addr: None,
                    serial: info.prod_sn,
                    serial_field,
                })
                .ok_or(TooManySensors)?;
            decoders.push(SensorDecoder::new(info, options));
        }
        Ok(SensorSet { router, decoders })
    }

    pub fn len(&self) -> usize {
        self.decoders.len()
    }

    pub fn is_empty(&self) -> bool {
        self.decoders.is_empty()
    }

    pub fn decoder(&self, i: usize) -> &SensorDecoder {
        &self.decoders[i]
    }

    pub fn route_stats(&self) -> RouteStats {
        self.router.stats
    }

    pub fn stats(&self, i: usize) -> DecodeStats {
        self.decoders[i].stats()
    }

    /// Routes and decodes one datagram; `on_event(sensor, event)` receives what it produced.
    /// Rejected packets are counted in the decoder's statistics, never surfaced as errors.
    pub fn push(&mut self, d: &Datagram<'_>, mut on_event: impl FnMut(usize, SensorEvent<'_>)) {
        let Some(r) = self.router.route(d) else {
            return;
        };
        let dec = &mut self.decoders[r.sensor];
        // Rejections are counted by the decoder; the Err carries nothing more to act on.
        let _ = match r.stream {
            Stream::Lidar => dec.lidar(d.payload, |s| on_event(r.sensor, SensorEvent::Scan(s))),
            Stream::Imu => dec.imu(d.payload, |s| on_event(r.sensor, SensorEvent::Imu(s))),
        };
    }

    /// Reads a finite source (a capture) to its end, then releases the scans in progress.
    /// Idle polls (live sources) are skipped, so use this for files.
    pub fn run_to_end<S: crate::capture::DatagramSource>(
        &mut self,
        source: &mut S,
        on_event: impl FnMut(usize, SensorEvent<'_>),
    ) -> Result<(), crate::capture::CaptureError> {
        let never = std::sync::atomic::AtomicBool::new(false);
        self.run_until(source, &never, on_event).map(|_| ())
    }

    /// `run_to_end` that also stops once `stop` is set (a signal): the scans in progress are
    /// released either way. Returns whether it stopped early.
    pub fn run_until<S: crate::capture::DatagramSource>(
        &mut self,
        source: &mut S,
        stop: &std::sync::atomic::AtomicBool,
        mut on_event: impl FnMut(usize, SensorEvent<'_>),
    ) -> Result<bool, crate::capture::CaptureError> {
        let mut stopped = false;
        loop {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                stopped = true;
                break;
            }
            match source.next()? {
                crate::capture::Next::Datagram(d) => self.push(&d, &mut on_event),
                crate::capture::Next::Idle => continue,
                crate::capture::Next::End => break,
            }
        }
        self.flush(on_event);
        Ok(stopped)
    }

    /// Releases every sensor's scan in progress.
    pub fn flush(&mut self, mut on_event: impl FnMut(usize, SensorEvent<'_>)) {
        for (i, dec) in self.decoders.iter_mut().enumerate() {
            dec.flush(|s| on_event(i, SensorEvent::Scan(s)));
        }
    }
}
