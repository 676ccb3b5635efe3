//! The daemon's hold on one sensor: its metadata, the decoder built from it, the pipeline, and
//! the decision of when to re-read the metadata.
//!
//! A sensor that restarts comes back with a new init_id; one that changes profile or beam
//! count sends packets of another size. Either way the decoder rejects everything it gets.
//! A mode change that keeps the packet layout (512x10 -> 1024x10 on the same profile, and a
//! firmware that keeps its init_id) is accepted packet by packet but does not fit the
//! geometry: columns past the frame width, packets of a frame already complete, or scans
//! with nothing in the second half of the frame ([`Fit`]). When rejected or misfitting packets keep
//! arriving and no good scan has come for `input.resync_after_s` (or right away after a
//! silence), the metadata is read again (file or HTTP) and the decoder rebuilt; the pipeline
//! too if the geometry changed. Nothing here ever ends the daemon: while no usable metadata
//! can be had, it retries every `input.metadata_retry_s` and counts what it drops.

use super::config::{Config, MetadataSource};
use super::health::add;
use crate::ouster::decoder::{DecodeOptions, DecodeStats, SensorDecoder};
use crate::ouster::metadata::SensorInfo;
use crate::ouster::packet::PacketError;
use crate::ouster::packet::lidar::LidarPacket;
use crate::ouster::scan::{Fields, LidarScan};
use crate::pipeline::{Pipeline, PipelineConfig};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone)]
struct MetaSource {
    kind: MetadataSource,
    host: String,
    file: Option<PathBuf>,
    timeout: Duration,
}

impl MetaSource {
    fn name(&self) -> String {
        match (self.kind, &self.file) {
            (MetadataSource::File, Some(f)) => f.display().to_string(),
            _ => format!("http://{}/api/v1/sensor/metadata", self.host),
        }
    }

    fn read(&self) -> Result<SensorInfo, String> {
        match (self.kind, &self.file) {
            (MetadataSource::File, Some(f)) => SensorInfo::from_file(f).map_err(|e| e.to_string()),
            _ => SensorInfo::fetch(&self.host, self.timeout).map_err(|e| e.to_string()),
        }
    }
}

/// Whether the accepted packets fit the decoder's geometry. Ouster's modes are 512, 1024 and
/// 2048 columns: a narrower sensor than the decoder never sends a column of the frame's
/// second half; a wider one sends columns past the width, or more packets per frame than a
/// scan takes (the rest arrive after it was released: late). A scan is good when it has a
/// column in the second half (where the column window reaches there) and no packet since
/// the previous scan misfit. Loss does not look like this: 10% loss, or the queue shedding
/// whole runs of packets, still leaves columns in both halves of most scans.
pub struct Fit {
    /// Misfit packets and narrow scans since the last good scan.
    pub suspect: u64,
    /// Scans released since the last good one.
    pub scans_since_good: u64,
    /// A misfit since the previous scan was released.
    since_scan: bool,
    pub last_good: Instant,
    /// Assembler anomalies (bad measurement ids + late packets) seen so far.
    anomalies: u64,
}

impl Fit {
    pub fn new(now: Instant) -> Fit {
        Fit {
            suspect: 0,
            scans_since_good: 0,
            since_scan: false,
            last_good: now,
            anomalies: 0,
        }
    }

    /// Decodes one lidar datagram with `dec`, watching the fit; `on_scan` gets each scan.
    pub fn decode(
        &mut self,
        dec: &mut SensorDecoder,
        bytes: &[u8],
        now: Instant,
        mut on_scan: impl FnMut(&LidarScan),
    ) -> Result<(), PacketError> {
        let window = dec.info().column_window;
        dec.lidar(bytes, |s| {
            self.scan(narrow(s, window), now);
            on_scan(s)
        })?;
        let a = dec.stats().assembly;
        self.packet(a.bad_measurement_ids + a.late_packets);
        Ok(())
    }

    /// After each accepted packet: the assembler's running count of columns past the frame
    /// width and packets of frames already released.
    fn packet(&mut self, anomalies: u64) {
        if anomalies > self.anomalies {
            self.suspect += 1;
            self.since_scan = true;
        }
        self.anomalies = anomalies;
    }

    /// For each scan released: whether it was narrow.
    fn scan(&mut self, narrow: bool, now: Instant) {
        if narrow || self.since_scan {
            self.suspect += u64::from(narrow);
            self.scans_since_good += 1;
        } else {
            self.suspect = 0;
            self.scans_since_good = 0;
            self.last_good = now;
        }
        self.since_scan = false;
    }

    /// Whether the stream has stopped fitting: misfits, and no good scan among the last
    /// [`MISFIT_SCANS`] nor for `after`. Counting scans as well as time keeps a scan that
    /// was slow to process (the network's first run) from passing for a gap in the data.
    pub fn misfits(&self, now: Instant, after: Duration) -> bool {
        self.suspect > 0 && self.scans_since_good >= MISFIT_SCANS && now - self.last_good >= after
    }
}

/// Scans in a row that must misfit before the metadata is re-read (a mode change misfits
/// every scan; loss now and then one).
pub const MISFIT_SCANS: u64 = 3;

/// A scan with columns, none of them in the second half of the frame, where the column
/// window (first, last measurement id; it may wrap) expects some.
fn narrow(s: &LidarScan, (a, b): (usize, usize)) -> bool {
    let in_window = |m: usize| {
        if a <= b {
            (a..=b).contains(&m)
        } else {
            m >= a || m <= b
        }
    };
    let mut expected = false;
    for m in s.w / 2..s.w.min(s.received.len()) {
        if in_window(m) {
            if s.received[m] {
                return false;
            }
            expected = true;
        }
    }
    expected && s.valid_columns > 0
}

/// Events of the link, for the health counters.
#[derive(Debug, Default, Clone, Copy)]
pub struct LinkCounters {
    /// Installs whose metadata had another geometry or profile than the running one.
    pub mode_changes: u64,
    /// Successful metadata reads after the first.
    pub metadata_reloads: u64,
    pub metadata_failures: u64,
}

/// A failure that must end the daemon: the first pipeline could not be built (bad model or
/// body model file), which no retry will fix.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Fatal(pub String);

pub struct Link {
    source: MetaSource,
    pipeline_cfg: PipelineConfig,
    lidar_port: u16,
    resync_after: Duration,
    retry: Duration,
    pub info: Option<SensorInfo>,
    decoder: Option<SensorDecoder>,
    pub pipeline: Option<Pipeline>,
    /// Totals of the decoders already replaced.
    retired: DecodeStats,
    last_accepted: Instant,
    /// Lidar packets rejected since the last accepted one.
    rejected: u64,
    last_error: Option<PacketError>,
    observed_init_id: Option<u32>,
    observed_size: usize,
    after_silence: bool,
    next_attempt: Instant,
    /// The last attempt changed nothing: log further ones at debug level only.
    quiet: bool,
    /// A pipeline being built off the pipeline thread (loading the network can take
    /// seconds): signals, the watchdog and the stream go on meanwhile.
    building: Option<Build>,
    /// Decoders installed: the first, then one per resync.
    pub installs: u64,
    /// A metadata read in flight, off the pipeline thread: an HTTP read may take twice
    /// `sensor.http_timeout_s` (connect, then response), which must not starve the watchdog.
    fetching: Option<std::thread::JoinHandle<Result<SensorInfo, String>>>,
    fit: Fit,
    pub counters: LinkCounters,
}

struct Build {
    thread: std::thread::JoinHandle<Result<Pipeline, String>>,
    info: SensorInfo,
    /// The metadata (and decoder) change with it; otherwise only tunables do (SIGHUP).
    new_sensor: bool,
}

fn spawn_build(
    info: &SensorInfo,
    cfg: &PipelineConfig,
) -> Result<std::thread::JoinHandle<Result<Pipeline, String>>, String> {
    let (info, cfg) = (info.clone(), cfg.clone());
    std::thread::Builder::new()
        .name("livehps-build".into())
        .spawn(move || Pipeline::new(&info, &cfg).map_err(|e| e.to_string()))
        .map_err(|e| format!("cannot start a thread: {e}"))
}

fn describe(i: &SensorInfo) -> String {
    format!(
        "{} sn {} {} {} {}x{} init_id {}",
        i.prod_line,
        i.prod_sn,
        i.lidar_mode,
        i.profile.name(),
        i.pixels_per_column,
        i.columns_per_frame,
        i.init_id
    )
}

impl Link {
    pub fn new(cfg: &Config) -> Link {
        let now = Instant::now();
        Link {
            source: MetaSource {
                kind: cfg.sensor.metadata,
                host: cfg.sensor.host.clone(),
                file: cfg.sensor.metadata_file.clone(),
                timeout: cfg.http_timeout(),
            },
            pipeline_cfg: cfg.pipeline.clone(),
            lidar_port: cfg.input.lidar_port,
            resync_after: Duration::from_secs_f64(cfg.input.resync_after_s),
            retry: Duration::from_secs_f64(cfg.input.metadata_retry_s),
            info: None,
            decoder: None,
            pipeline: None,
            retired: DecodeStats::default(),
            last_accepted: now,
            rejected: 0,
            last_error: None,
            observed_init_id: None,
            observed_size: 0,
            after_silence: false,
            next_attempt: now,
            quiet: false,
            building: None,
            installs: 0,
            fetching: None,
            fit: Fit::new(now),
            counters: LinkCounters::default(),
        }
    }

    /// Everything decoded so far, over every decoder this link has had.
    pub fn stats(&self) -> DecodeStats {
        match &self.decoder {
            Some(d) => add(&self.retired, &d.stats()),
            None => self.retired,
        }
    }

    pub fn has_decoder(&self) -> bool {
        self.decoder.is_some()
    }

    /// Live-changeable perception tunables. Thresholds and rates go into the running
    /// pipeline in place (background and tracks kept; returns true). A change of capacities
    /// builds a new pipeline in the background that replaces the running one when ready (its
    /// background is learnt again, tracks restart; returns false); until then the old one
    /// keeps publishing.
    pub fn set_pipeline_config(&mut self, cfg: PipelineConfig) -> Result<bool, String> {
        if self.building.is_some() {
            return Err(
                "a pipeline is being built already; send SIGHUP again when it is done".into(),
            );
        }
        if let Some(p) = self.pipeline.as_mut() {
            match p.set_perception_config(cfg.perception.clone()) {
                Ok(()) => {
                    self.pipeline_cfg = cfg;
                    return Ok(true);
                }
                Err(e) => tracing::info!("SIGHUP: {e}; building a new pipeline"),
            }
        }
        if let Some(info) = &self.info {
            let thread = spawn_build(info, &cfg)?;
            self.building = Some(Build {
                thread,
                info: info.clone(),
                new_sensor: false,
            });
        }
        self.pipeline_cfg = cfg;
        Ok(false)
    }

    /// Takes a finished background build. Fatal only if no pipeline was ever built.
    fn finish_build(&mut self) -> Result<bool, Fatal> {
        if !self
            .building
            .as_ref()
            .is_some_and(|b| b.thread.is_finished())
        {
            return Ok(false);
        }
        let Some(b) = self.building.take() else {
            return Ok(false);
        };
        let result = b
            .thread
            .join()
            .unwrap_or_else(|_| Err("the pipeline build panicked".into()));
        match result {
            Ok(p) => {
                self.pipeline = Some(p);
                if b.new_sensor {
                    let what = describe(&b.info);
                    tracing::info!("pipeline ready for {what}; decoding its packets");
                    let status = format!("decoding {what}");
                    let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(&status)]);
                    self.use_decoder(b.info);
                } else {
                    tracing::info!("new pipeline tunables in effect");
                }
                Ok(true)
            }
            Err(e) if self.info.is_none() => Err(Fatal(e)),
            Err(e) => {
                tracing::error!(
                    "cannot build the pipeline for {}: {e}; keeping what runs",
                    describe(&b.info)
                );
                Ok(false)
            }
        }
    }

    /// Decodes one lidar datagram; each scan it completes goes to `on_scan` with the
    /// pipeline. Returns whether the packet was accepted.
    pub fn lidar(
        &mut self,
        bytes: &[u8],
        now: Instant,
        on_scan: impl FnMut(&mut Pipeline, &LidarScan),
    ) -> bool {
        let (Some(dec), Some(pipe)) = (self.decoder.as_mut(), self.pipeline.as_mut()) else {
            return false;
        };
        let mut on_scan = on_scan;
        match self.fit.decode(dec, bytes, now, |s| on_scan(pipe, s)) {
            Ok(()) => {
                self.last_accepted = now;
                self.rejected = 0;
                self.after_silence = false;
                self.quiet = false;
                true
            }
            Err(e) => {
                self.rejected += 1;
                self.last_error = Some(e);
                self.observed_size = bytes.len();
                if e == PacketError::InitIdMismatch {
                    // The layout matched, so the header can be read for the new init_id.
                    self.observed_init_id = LidarPacket::new_checked(bytes, dec.format())
                        .ok()
                        .and_then(|p| p.init_id());
                }
                false
            }
        }
    }

    pub fn imu(&mut self, bytes: &[u8]) -> bool {
        let pipeline = &mut self.pipeline;
        self.decoder.as_mut().is_some_and(|d| {
            d.imu(bytes, |s| {
                if let Some(p) = pipeline.as_mut() {
                    p.imu(s);
                }
            })
            .is_ok()
        })
    }

    /// The sensor went silent: release the scan in progress (partial) to `on_scan`.
    pub fn silence(&mut self, on_scan: impl FnMut(&mut Pipeline, &LidarScan)) {
        self.after_silence = true;
        self.flush(on_scan);
    }

    /// Releases the scan in progress (shutdown, silence).
    pub fn flush(&mut self, on_scan: impl FnMut(&mut Pipeline, &LidarScan)) {
        let mut on_scan = on_scan;
        if let (Some(dec), Some(pipe)) = (self.decoder.as_mut(), self.pipeline.as_mut()) {
            dec.flush(|s| on_scan(pipe, s));
        }
    }

    /// Reads the metadata when it is due (start, or the sensor changed). Returns true when a
    /// new decoder is in place. Only the very first pipeline build can fail fatally.
    pub fn maintain(&mut self, now: Instant) -> Result<bool, Fatal> {
        if self.finish_build()? {
            return Ok(true);
        }
        if self.building.is_some() {
            return Ok(false);
        }
        let read = match self.fetching.take() {
            Some(h) if !h.is_finished() => {
                self.fetching = Some(h);
                return Ok(false);
            }
            Some(h) => h
                .join()
                .unwrap_or_else(|_| Err("the metadata read panicked".into())),
            None => {
                self.start_read(now);
                return Ok(false);
            }
        };
        let name = self.source.name();
        let mut info = match read {
            Ok(i) => {
                if self.info.is_some() {
                    self.counters.metadata_reloads += 1;
                }
                i
            }
            Err(e) => {
                self.counters.metadata_failures += 1;
                self.log(format!(
                    "sensor metadata unavailable ({e}); retrying every {:.1} s",
                    self.retry.as_secs_f64()
                ));
                return Ok(false);
            }
        };
        if let Some(old) = &self.info {
            if *old == info && self.decoder.is_some() {
                let adopt = self.source.kind == MetadataSource::File
                    && self.last_error == Some(PacketError::InitIdMismatch)
                    && self.observed_init_id.is_some_and(|id| id != info.init_id);
                if !adopt && self.rejected == 0 && self.fit.suspect == 0 {
                    // The packets fit again while the read was in flight.
                    return Ok(false);
                }
                if !adopt {
                    let what = if self.rejected > 0 {
                        format!(
                            "{} packets rejected ({}, {} bytes)",
                            self.rejected,
                            self.last_error.map_or("-".to_string(), |e| e.to_string()),
                            self.observed_size
                        )
                    } else {
                        format!(
                            "{} packets past the {}x{} frame or scans with nothing in its second half (another mode, or unlucky loss)",
                            self.fit.suspect, old.pixels_per_column, old.columns_per_frame
                        )
                    };
                    self.log(format!(
                        "{what} but {name} is unchanged; retrying every {:.1} s",
                        self.retry.as_secs_f64()
                    ));
                    self.rejected = 0;
                    self.fit.suspect = 0;
                    return Ok(false);
                }
                // A metadata file does not follow a sensor's reboot; its calibration still
                // holds, and the packets' layout matched it, so only init_id is new.
                let id = self.observed_init_id.unwrap_or(info.init_id);
                tracing::warn!(
                    "sensor restarted (init_id {} -> {id}) and {name} still has the old one: using it with the new init_id",
                    info.init_id
                );
                info.init_id = id;
            }
        }
        self.install(info, &name).map(|()| true)
    }

    /// Starts a metadata read when one is due (start, or packets that stopped fitting).
    fn start_read(&mut self, now: Instant) {
        if now < self.next_attempt {
            return;
        }
        let due = match &self.decoder {
            None => true,
            Some(_) => {
                let overdue =
                    |since: Instant| self.after_silence || now - since >= self.resync_after;
                (self.rejected > 0 && overdue(self.last_accepted))
                    || (self.fit.suspect > 0
                        && (self.after_silence || self.fit.misfits(now, self.resync_after)))
            }
        };
        if !due {
            return;
        }
        self.next_attempt = now + self.retry;
        let name = self.source.name();
        if self.decoder.is_some() {
            let why = if self.rejected > 0 {
                format!("{} lidar packets rejected", self.rejected)
            } else {
                format!(
                    "{} packets or scans that do not fit the running mode",
                    self.fit.suspect
                )
            };
            if self.quiet {
                tracing::debug!("{why}: re-reading {name}");
            } else {
                tracing::info!("{why}: re-reading {name}");
            }
        }
        let src = self.source.clone();
        match std::thread::Builder::new()
            .name("livehps-metadata".into())
            .spawn(move || src.read())
        {
            Ok(h) => self.fetching = Some(h),
            Err(e) => self.log(format!("cannot start the metadata read: {e}; retrying")),
        }
    }

    fn log(&mut self, msg: String) {
        if self.quiet {
            tracing::debug!("{msg}");
        } else {
            tracing::warn!("{msg}");
            self.quiet = true;
        }
    }

    fn install(&mut self, info: SensorInfo, name: &str) -> Result<(), Fatal> {
        if info.udp_port_lidar != 0 && info.udp_port_lidar != self.lidar_port {
            tracing::warn!(
                "{name}: the sensor sends lidar packets to port {}, the daemon listens on {} (input.lidar_port)",
                info.udp_port_lidar,
                self.lidar_port
            );
        }
        let same_geometry = self.info.as_ref().is_some_and(|old| {
            let mut o = old.clone();
            o.init_id = info.init_id;
            o.source_name = info.source_name.clone();
            o == info
        });
        match &self.info {
            None => tracing::info!(
                "sensor {} (metadata from {name}); loading the pipeline",
                describe(&info)
            ),
            Some(old) if same_geometry => {
                tracing::warn!(
                    "sensor restarted: init_id {} -> {}; decoder rebuilt, tracks kept",
                    old.init_id,
                    info.init_id
                )
            }
            Some(old) => {
                self.counters.mode_changes += 1;
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(
                    "sensor changed mode: rebuilding the pipeline",
                )]);
                tracing::warn!(
                    "sensor changed mode: {} -> {}; rebuilding decoder, lookup table and pipeline",
                    describe(old),
                    describe(&info)
                )
            }
        }
        if same_geometry && self.pipeline.is_some() {
            self.use_decoder(info);
            return Ok(());
        }
        // Packets of the new layout are dropped (counted) until the new pipeline is ready.
        self.retire_decoder();
        match spawn_build(&info, &self.pipeline_cfg) {
            Ok(thread) => {
                self.building = Some(Build {
                    thread,
                    info,
                    new_sensor: true,
                })
            }
            Err(e) if self.info.is_none() => return Err(Fatal(e)),
            Err(e) => tracing::error!("{e}; retrying"),
        }
        Ok(())
    }

    fn use_decoder(&mut self, info: SensorInfo) {
        self.retire_decoder();
        let opts = DecodeOptions {
            check_init_id: true,
            // The pipeline reads range only; the other channels would double the decode time.
            fields: Fields::Range,
            ..DecodeOptions::default()
        };
        self.decoder = Some(SensorDecoder::new(info.clone(), opts));
        self.installs += 1;
        self.info = Some(info);
        self.rejected = 0;
        self.observed_init_id = None;
        self.last_error = None;
        self.quiet = false;
        self.last_accepted = Instant::now();
        self.fit = Fit::new(self.last_accepted);
    }

    fn retire_decoder(&mut self) {
        if let Some(d) = self.decoder.take() {
            self.retired = add(&self.retired, &d.stats());
        }
    }
}
