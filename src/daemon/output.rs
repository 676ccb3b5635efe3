//! What happens to each scan: pipeline, publish (humans, optional points), counters, and the
//! one-time systemd READY after the first processed scan.

use super::health::DaemonCounters;
use crate::ipc::{HumanPublisher, TrackPoint};
use crate::ouster::scan::LidarScan;
use crate::pipeline::Pipeline;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

pub struct Output {
    pub publisher: HumanPublisher,
    pub counters: DaemonCounters,
    points: Option<Vec<TrackPoint>>,
    ready_sent: bool,
    /// Log the first pipeline error of a streak only.
    error_logged: bool,
}

pub fn realtime_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl Output {
    pub fn new(publisher: HumanPublisher, points: bool) -> Output {
        Output {
            publisher,
            counters: DaemonCounters::default(),
            // Sized once for the largest slice the service takes: no allocation per scan.
            points: points.then(|| Vec::with_capacity(crate::ipc::MAX_POINTS)),
            ready_sent: false,
            error_logged: false,
        }
    }

    /// Whether READY went to systemd (after the first processed scan).
    pub fn ready_sent(&self) -> bool {
        self.ready_sent
    }

    /// Runs one scan through the pipeline and publishes the result. `dequeued` is when the
    /// packet that completed the scan left the queue; `received_ns` when the kernel got it
    /// (CLOCK_REALTIME), so the published latency includes the time spent queued.
    pub fn scan(
        &mut self,
        pipe: &mut Pipeline,
        scan: &LidarScan,
        dequeued: Instant,
        received_ns: u64,
    ) {
        let t0 = Instant::now();
        pipe.latency
            .decode
            .record((t0 - dequeued).as_nanos() as u64);
        let mut frame = match pipe.process(scan) {
            Ok(f) => *f,
            Err(e) => {
                self.counters.pipeline_errors += 1;
                if !self.error_logged {
                    tracing::error!(
                        "frame {}: {e} (scan skipped; further errors are counted)",
                        scan.frame_id
                    );
                    self.error_logged = true;
                }
                return;
            }
        };
        self.error_logged = false;
        let t1 = Instant::now();
        frame.latency_ns = realtime_ns().saturating_sub(received_ns);
        if self.publisher.publish_humans(&frame) {
            self.counters.frames_published += 1;
        } else {
            self.counters.publish_failures += 1;
        }
        if let Some(buf) = self.points.as_mut() {
            buf.clear();
            let p = pipe.perception();
            'fill: for t in p.people() {
                for [x, y, z] in p.track_points(t) {
                    if buf.len() == buf.capacity() {
                        break 'fill;
                    }
                    buf.push(TrackPoint {
                        x,
                        y,
                        z,
                        track_id: t.id,
                    });
                }
            }
            if !self.publisher.publish_points(buf) {
                self.counters.publish_failures += 1;
            }
        }
        self.counters.people = frame.n_persons as u64;
        let t2 = Instant::now();
        pipe.latency.publish.record((t2 - t1).as_nanos() as u64);
        pipe.latency.total.record((t2 - dequeued).as_nanos() as u64);
        if !self.ready_sent {
            self.ready_sent = true;
            tracing::info!("first scan processed (frame {}): ready", scan.frame_id);
            // Not under systemd (no NOTIFY_SOCKET), this does nothing.
            let status = format!("publishing frames of {}x{}", scan.h, scan.w);
            let states = [
                sd_notify::NotifyState::Ready,
                sd_notify::NotifyState::Status(&status),
            ];
            if let Err(e) = sd_notify::notify(&states) {
                tracing::warn!("sd_notify READY: {e}");
            }
        }
    }
}
