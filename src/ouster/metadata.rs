//! Sensor metadata: the JSON that describes one sensor's calibration and data format.
//!
//! Two forms exist: the current nested one (`sensor_info`, `config_params`, `beam_intrinsics`,
//! `lidar_data_format`, ...) and the flat legacy one (firmware 2.x and older: everything at the
//! top level, with `data_format`). Both parse into one [`SensorInfo`]; missing optional fields
//! take Ouster's defaults, and bad fields are reported with the source and the field's path.

use super::packet::{CrcMode, HeaderType, ImuFormat, ImuProfile, LidarProfile, PacketFormat};
use serde_json::Value;
use std::path::Path;

/// What was wrong with a metadata document: where it came from, which field, and why.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
#[error("{source_name}: {field}: {problem}")]
pub struct MetadataError {
    pub source_name: String,
    pub field: String,
    pub problem: String,
}

/// A sensor's calibration and data format: everything decoding and XYZ need.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorInfo {
    /// Where this came from (file path or URL), for messages.
    pub source_name: String,
    pub prod_line: String,
    pub prod_sn: u64,
    /// Firmware image revision (e.g. "ousteros-image-prod-aries-v2.3.0+...").
    pub image_rev: String,
    pub init_id: u32,
    pub lidar_mode: String,
    pub udp_port_lidar: u16,
    pub udp_port_imu: u16,
    pub columns_per_frame: usize,
    pub columns_per_packet: usize,
    pub pixels_per_column: usize,
    /// Per-beam column offset between measurement order (staggered) and image order.
    pub pixel_shift_by_row: Vec<i32>,
    /// First and last valid measurement id (inclusive); may wrap (first > last).
    pub column_window: (usize, usize),
    pub profile: LidarProfile,
    pub header_type: HeaderType,
    pub imu_profile: ImuProfile,
    /// IMU samples per packet (ACCEL32_GYRO32_NMEA).
    pub imu_measurements_per_packet: usize,
    /// False when the lidar stream is off (udp_port_lidar 0, or profile OFF): IMU only.
    pub lidar_enabled: bool,
    /// Frames per second (10 or 20), from the mode when the metadata lacks `fps`.
    pub fps: u32,
    pub beam_altitude_angles: Vec<f64>,
    pub beam_azimuth_angles: Vec<f64>,
    /// Row-major 4x4, millimetres.
    pub beam_to_lidar_transform: [f64; 16],
    pub lidar_origin_to_beam_origin_mm: f64,
    /// Row-major 4x4, millimetres.
    pub lidar_to_sensor_transform: [f64; 16],
    /// Row-major 4x4, millimetres.
    pub imu_to_sensor_transform: [f64; 16],
    /// Row-major 4x4 (metres), a user extrinsic applied after lidar_to_sensor; identity by default.
    pub extrinsic: [f64; 16],
}

pub const IDENTITY4: [f64; 16] = [
    1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
];

/// Ouster's default lidar-to-sensor transform: the lidar frame is rotated 180 degrees about z
/// and sits 36.18 mm above the sensor frame's origin.
pub const DEFAULT_LIDAR_TO_SENSOR: [f64; 16] = [
    -1., 0., 0., 0., 0., -1., 0., 0., 0., 0., 1., 36.18, 0., 0., 0., 1.,
];

/// Ouster's default IMU-to-sensor transform.
pub const DEFAULT_IMU_TO_SENSOR: [f64; 16] = [
    1., 0., 0., 6.253, 0., 1., 0., -11.775, 0., 0., 1., 7.645, 0., 0., 0., 1.,
];

/// The beam origin offset of a product line, used when the metadata lacks one (Ouster's
/// values; the prefix must be the dashed product name as the sensor reports it).
pub fn default_beam_origin_mm(prod_line: &str) -> f64 {
    let p = prod_line.to_ascii_uppercase();
    if p.starts_with("OS-0-") {
        27.67
    } else if p.starts_with("OS-1-") {
        15.806
    } else if p.starts_with("OS-2-") {
        13.762
    } else {
        // First-generation OS-1-64, OS-Dome and unnamed sensors.
        12.163
    }
}

/// Columns per frame and frames per second of a lidar mode name like "2048x10".
pub fn parse_lidar_mode(mode: &str) -> Option<(usize, u32)> {
    let (w, f) = mode.split_once('x')?;
    let w: usize = w.parse().ok()?;
    let f: u32 = f.parse().ok()?;
    matches!(w, 512 | 1024 | 2048 | 4096).then_some(())?;
    matches!(f, 5 | 10 | 20).then_some((w, f))
}

/// The shift firmware before 2.0 implies (it does not send one): Ouster's default of a
/// repeating four-beam stagger for a 64-beam sensor, scaled to the width, padded with 0.
pub fn default_pixel_shift(w: usize, beams: usize) -> Vec<i32> {
    let step = (w / 1024 * 6).max(3) as i32;
    let mut v: Vec<i32> = (0..64).map(|i| step * (3 - (i % 4) as i32)).collect();
    v.resize(beams, 0);
    v
}

/// Each beam's column offset from the beam with the smallest azimuth, in columns of `w`.
pub fn pixel_shift_from_azimuths(azimuths: &[f64], w: usize) -> Vec<i32> {
    let min = azimuths.iter().copied().fold(f64::INFINITY, f64::min);
    azimuths
        .iter()
        .map(|az| ((az - min) / 360.0 * w as f64).round() as i32)
        .collect()
}

/// Half the vertical field of view (degrees) of [`synthetic_sensor`]'s beams for a product
/// line: OS-0 90 degrees, OS-1 42.4, OS-2 22.5.
pub fn synthetic_half_fov_deg(prod_line: &str) -> f64 {
    if prod_line.contains("OS-0") {
        45.0
    } else if prod_line.contains("OS-2") {
        11.25
    } else {
        21.2
    }
}

/// A plausible OS-family sensor for simulation and tests: `beams` beams spread evenly over
/// the product line's vertical field of view, the staggered azimuth pattern of real OS
/// sensors (four beams at +4.2, +1.4, -1.4, -4.2 degrees), Ouster's default transforms.
pub fn synthetic_sensor(
    prod_line: &str,
    beams: usize,
    lidar_mode: &str,
    profile: LidarProfile,
) -> Result<SensorInfo, MetadataError> {
    let err = |field: &str, problem: String| MetadataError {
        source_name: "(synthetic)".into(),
        field: field.into(),
        problem,
    };
    let (w, fps) = parse_lidar_mode(lidar_mode).ok_or_else(|| {
        err(
            "lidar_mode",
            format!("unknown mode {lidar_mode:?} (e.g. 2048x10)"),
        )
    })?;
    if !matches!(beams, 16 | 32 | 64 | 128) {
        return Err(err(
            "beams",
            format!("{beams} (expected 16, 32, 64 or 128)"),
        ));
    }
    let half_fov = synthetic_half_fov_deg(prod_line);
    let alt: Vec<f64> = (0..beams)
        .map(|i| half_fov - 2.0 * half_fov * i as f64 / (beams - 1) as f64)
        .collect();
    let az: Vec<f64> = (0..beams).map(|i| [4.2, 1.4, -1.4, -4.2][i % 4]).collect();
    let n = default_beam_origin_mm(prod_line);
    let mut b2l = IDENTITY4;
    b2l[3] = n;
    Ok(SensorInfo {
        source_name: "(synthetic)".into(),
        prod_line: prod_line.into(),
        prod_sn: 992_000_000_001,
        image_rev: "ousteros-image-prod-aries-v3.1.0+livehps-sim".into(),
        init_id: 0x51_4d50,
        lidar_mode: lidar_mode.into(),
        udp_port_lidar: 7502,
        udp_port_imu: 7503,
        columns_per_frame: w,
        columns_per_packet: 16,
        pixels_per_column: beams,
        pixel_shift_by_row: pixel_shift_from_azimuths(&az, w),
        column_window: (0, w - 1),
        profile,
        header_type: if profile == LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL {
            HeaderType::Fusa
        } else {
            HeaderType::Standard
        },
        imu_profile: ImuProfile::Legacy,
        imu_measurements_per_packet: 1,
        lidar_enabled: true,
        fps,
        beam_altitude_angles: alt,
        beam_azimuth_angles: az,
        beam_to_lidar_transform: b2l,
        lidar_origin_to_beam_origin_mm: n,
        lidar_to_sensor_transform: DEFAULT_LIDAR_TO_SENSOR,
        imu_to_sensor_transform: DEFAULT_IMU_TO_SENSOR,
        extrinsic: IDENTITY4,
    })
}

struct Doc<'a> {
    root: &'a Value,
    name: &'a str,
}

impl<'a> Doc<'a> {
    /// The first of several paths ("a.b" nested, or flat names) that exists.
    fn find(&self, paths: &[&str]) -> Option<(&'a Value, String)> {
        for p in paths {
            let mut v = self.root;
            let mut ok = true;
            for part in p.split('.') {
                match v.get(part) {
                    Some(x) => v = x,
                    None => {
                        ok = false;
                        break;
                    }
                }
            }
            if ok && !v.is_null() {
                return Some((v, p.to_string()));
            }
        }
        None
    }

    fn err(&self, field: &str, problem: impl Into<String>) -> MetadataError {
        MetadataError {
            source_name: self.name.to_string(),
            field: field.to_string(),
            problem: problem.into(),
        }
    }

    fn required(&self, paths: &[&str]) -> Result<(&'a Value, String), MetadataError> {
        self.find(paths)
            .ok_or_else(|| self.err(paths[0], "missing (required)"))
    }

    fn f64s(&self, v: &Value, field: &str, n: Option<usize>) -> Result<Vec<f64>, MetadataError> {
        let arr = v
            .as_array()
            .ok_or_else(|| self.err(field, "expected an array of numbers"))?;
        let mut out = Vec::with_capacity(arr.len());
        for (i, x) in arr.iter().enumerate() {
            let f = x.as_f64().filter(|f| f.is_finite()).ok_or_else(|| {
                self.err(
                    &format!("{field}[{i}]"),
                    format!("expected a finite number, got {x}"),
                )
            })?;
            out.push(f);
        }
        if let Some(n) = n {
            if out.len() != n {
                return Err(self.err(field, format!("expected {n} values, got {}", out.len())));
            }
        }
        Ok(out)
    }

    fn mat4(&self, paths: &[&str], default: [f64; 16]) -> Result<[f64; 16], MetadataError> {
        match self.find(paths) {
            None => Ok(default),
            Some((v, field)) => {
                let vals = self.f64s(v, &field, Some(16))?;
                let mut m = [0.0; 16];
                m.copy_from_slice(&vals);
                Ok(m)
            }
        }
    }

    fn uint(&self, paths: &[&str], max: u64) -> Result<Option<u64>, MetadataError> {
        match self.find(paths) {
            None => Ok(None),
            Some((v, field)) => {
                // Serial numbers appear as strings in newer metadata, numbers in older.
                let n = match v {
                    Value::String(s) => s.trim().parse::<u64>().ok(),
                    _ => v.as_u64(),
                };
                match n {
                    Some(n) if n <= max => Ok(Some(n)),
                    _ => Err(self.err(&field, format!("expected an integer 0..={max}, got {v}"))),
                }
            }
        }
    }

    fn string(&self, paths: &[&str]) -> Result<Option<String>, MetadataError> {
        match self.find(paths) {
            None => Ok(None),
            Some((Value::String(s), _)) => Ok(Some(s.clone())),
            Some((v, field)) => Err(self.err(&field, format!("expected a string, got {v}"))),
        }
    }
}

impl SensorInfo {
    /// Reads and parses a metadata file.
    pub fn from_file(path: &Path) -> Result<SensorInfo, MetadataError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| MetadataError {
            source_name: name.clone(),
            field: "(file)".into(),
            problem: e.to_string(),
        })?;
        SensorInfo::from_json(&text, &name)
    }

    /// Fetches the metadata from a live sensor's HTTP API (`/api/v1/sensor/metadata`).
    pub fn fetch(host: &str, timeout: std::time::Duration) -> Result<SensorInfo, MetadataError> {
        let path = "/api/v1/sensor/metadata";
        let name = format!("http://{host}{path}");
        let resp = super::http::get(host, path, timeout).map_err(|e| MetadataError {
            source_name: name.clone(),
            field: "(http)".into(),
            problem: e.to_string(),
        })?;
        let text = String::from_utf8(resp.body).map_err(|_| MetadataError {
            source_name: name.clone(),
            field: "(body)".into(),
            problem: "not UTF-8 text".into(),
        })?;
        SensorInfo::from_json(&text, &name)
    }

    /// Parses metadata text; `source_name` names it in errors.
    pub fn from_json(text: &str, source_name: &str) -> Result<SensorInfo, MetadataError> {
        let root: Value = serde_json::from_str(text).map_err(|e| MetadataError {
            source_name: source_name.to_string(),
            field: "(json)".into(),
            problem: format!("not valid JSON: {e}"),
        })?;
        if !root.is_object() {
            return Err(MetadataError {
                source_name: source_name.to_string(),
                field: "(json)".into(),
                problem: "expected a JSON object".into(),
            });
        }
        SensorInfo::from_value(&root, source_name)
    }

    fn from_value(root: &Value, source_name: &str) -> Result<SensorInfo, MetadataError> {
        let d = Doc {
            root,
            name: source_name,
        };

        let (alt_v, alt_f) = d.required(&[
            "beam_intrinsics.beam_altitude_angles",
            "beam_altitude_angles",
        ])?;
        let beam_altitude_angles = d.f64s(alt_v, &alt_f, None)?;
        let n_beams = beam_altitude_angles.len();
        if n_beams == 0 || n_beams > 256 {
            return Err(d.err(&alt_f, format!("expected 1..=256 beams, got {n_beams}")));
        }
        let (az_v, az_f) =
            d.required(&["beam_intrinsics.beam_azimuth_angles", "beam_azimuth_angles"])?;
        let beam_azimuth_angles = d.f64s(az_v, &az_f, Some(n_beams))?;

        let prod_line = d
            .string(&["sensor_info.prod_line", "prod_line"])?
            .unwrap_or_default();
        let lidar_mode = d
            .string(&["config_params.lidar_mode", "lidar_mode"])?
            .unwrap_or_else(|| "1024x10".to_string());
        let mode = parse_lidar_mode(&lidar_mode);

        // Data-format fields live under `lidar_data_format` (nested) or `data_format` (flat).
        let dfk = |k: &str| [format!("lidar_data_format.{k}"), format!("data_format.{k}")];
        let cpf_paths = dfk("columns_per_frame");
        let columns_per_frame =
            match d.uint(&[cpf_paths[0].as_str(), cpf_paths[1].as_str()], 65536)? {
                Some(w) => w as usize,
                None => match mode {
                    Some((w, _)) => w,
                    None => {
                        return Err(d.err(
                            "config_params.lidar_mode",
                            format!("unknown lidar mode {lidar_mode:?} and no columns_per_frame"),
                        ));
                    }
                },
            };
        if !(16..=8192).contains(&columns_per_frame) {
            return Err(d.err(
                &cpf_paths[0],
                format!("{columns_per_frame} is not a valid width"),
            ));
        }
        let cpp_paths = dfk("columns_per_packet");
        let columns_per_packet = d
            .uint(&[cpp_paths[0].as_str(), cpp_paths[1].as_str()], 64)?
            .unwrap_or(16) as usize;
        if columns_per_packet == 0 {
            return Err(d.err(&cpp_paths[0], "must be at least 1"));
        }
        let ppc_paths = dfk("pixels_per_column");
        let pixels_per_column = d
            .uint(&[ppc_paths[0].as_str(), ppc_paths[1].as_str()], 256)?
            .map(|v| v as usize)
            .unwrap_or(n_beams);
        if pixels_per_column != n_beams {
            return Err(d.err(
                &ppc_paths[0],
                format!("{pixels_per_column} pixels per column but {n_beams} beam angles"),
            ));
        }

        let shift_paths = dfk("pixel_shift_by_row");
        let pixel_shift_by_row = match d.find(&[shift_paths[0].as_str(), shift_paths[1].as_str()]) {
            Some((v, f)) => {
                let vals = d.f64s(v, &f, None)?;
                // Ouster's SDK resizes a shift list of the wrong length to H, padding with 0.
                let mut shifts: Vec<i32> = vals.iter().map(|x| *x as i32).collect();
                if shifts.len() != n_beams {
                    tracing::warn!(
                        "{source_name}: {f}: {} values for {n_beams} beams; padding with 0",
                        shifts.len()
                    );
                }
                shifts.resize(n_beams, 0);
                shifts
            }
            None => default_pixel_shift(columns_per_frame, n_beams),
        };

        let cw_paths = dfk("column_window");
        let column_window = match d.find(&[cw_paths[0].as_str(), cw_paths[1].as_str()]) {
            None => (0, columns_per_frame - 1),
            Some((v, f)) => {
                let vals = d.f64s(v, &f, Some(2))?;
                let (a, b) = (vals[0], vals[1]);
                let w = columns_per_frame as f64;
                if a < 0.0 || b < 0.0 || a >= w || b >= w || a.fract() != 0.0 || b.fract() != 0.0 {
                    return Err(d.err(
                        &f,
                        format!("[{a}, {b}] is not within 0..{columns_per_frame}"),
                    ));
                }
                (a as usize, b as usize)
            }
        };

        let port = |paths: &[&str], default: u16| -> Result<u16, MetadataError> {
            Ok(d.uint(paths, 65535)?.map(|p| p as u16).unwrap_or(default))
        };
        let udp_port_lidar = port(&["config_params.udp_port_lidar", "udp_port_lidar"], 7502)?;
        let udp_port_imu = port(&["config_params.udp_port_imu", "udp_port_imu"], 7503)?;
        // Port 0 turns a stream off; such a sensor may run a profile we do not decode.
        let lidar_enabled = udp_port_lidar != 0;

        let prof_paths = dfk("udp_profile_lidar");
        let prof_refs = [prof_paths[0].as_str(), prof_paths[1].as_str()];
        let profile = match d.find(&prof_refs) {
            None => LidarProfile::Legacy,
            Some((Value::String(s), _)) if !lidar_enabled || s == "OFF" => {
                LidarProfile::from_name(s).unwrap_or(LidarProfile::Legacy)
            }
            Some((Value::String(s), f)) => LidarProfile::from_name(s).ok_or_else(|| {
                d.err(
                    &f,
                    format!(
                        "unsupported lidar profile {s:?} (supported: {})",
                        LidarProfile::ALL.map(|p| p.name()).join(", ")
                    ),
                )
            })?,
            Some((v, f)) => return Err(d.err(&f, format!("expected a profile name, got {v}"))),
        };
        let imu_paths = dfk("udp_profile_imu");
        let imu_refs = [imu_paths[0].as_str(), imu_paths[1].as_str()];
        let imu_profile = match d.find(&imu_refs) {
            None => ImuProfile::Legacy,
            Some((Value::String(s), f)) => ImuProfile::from_name(s).ok_or_else(|| {
                d.err(
                    &f,
                    format!("unsupported IMU profile {s:?} (LEGACY, ACCEL32_GYRO32_NMEA)"),
                )
            })?,
            Some((v, f)) => return Err(d.err(&f, format!("expected a profile name, got {v}"))),
        };
        let ht_paths = dfk("header_type");
        let mut ht_refs = vec![ht_paths[0].as_str(), ht_paths[1].as_str()];
        ht_refs.push("config_params.header_type");
        let header_type = match d.string(&ht_refs)?.as_deref() {
            None | Some("STANDARD") => {
                // The FUSA profile implies the FUSA header even where metadata predates the field.
                if profile == LidarProfile::FUSA_RNG15_RFL8_NIR8_DUAL {
                    HeaderType::Fusa
                } else {
                    HeaderType::Standard
                }
            }
            Some("FUSA") => HeaderType::Fusa,
            Some(other) => {
                return Err(d.err(
                    ht_refs[0],
                    format!("unknown header type {other:?} (STANDARD, FUSA)"),
                ));
            }
        };

        let fps_paths = dfk("fps");
        let fps = match d.uint(&[fps_paths[0].as_str(), fps_paths[1].as_str()], 100)? {
            Some(f) => f as u32,
            None => mode.map(|m| m.1).unwrap_or(10),
        };

        let lidar_origin_to_beam_origin_mm = match d.find(&[
            "beam_intrinsics.lidar_origin_to_beam_origin_mm",
            "lidar_origin_to_beam_origin_mm",
        ]) {
            Some((v, f)) => v
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| d.err(&f, format!("expected a number, got {v}")))?,
            None => default_beam_origin_mm(&prod_line),
        };
        let mut default_b2l = IDENTITY4;
        default_b2l[3] = lidar_origin_to_beam_origin_mm;
        let beam_to_lidar_transform = d.mat4(
            &[
                "beam_intrinsics.beam_to_lidar_transform",
                "beam_to_lidar_transform",
            ],
            default_b2l,
        )?;
        let lidar_to_sensor_transform = d.mat4(
            &[
                "lidar_intrinsics.lidar_to_sensor_transform",
                "lidar_to_sensor_transform",
            ],
            DEFAULT_LIDAR_TO_SENSOR,
        )?;
        let imu_to_sensor_transform = d.mat4(
            &[
                "imu_intrinsics.imu_to_sensor_transform",
                "imu_to_sensor_transform",
            ],
            DEFAULT_IMU_TO_SENSOR,
        )?;
        let extrinsic = d.mat4(&["ouster-sdk.extrinsic"], IDENTITY4)?;

        let prod_sn = d
            .uint(&["sensor_info.prod_sn", "prod_sn"], u64::MAX)?
            .unwrap_or(0);
        let init_id = d
            .uint(
                &["sensor_info.initialization_id", "initialization_id"],
                0xff_ffff,
            )?
            .unwrap_or(0) as u32;
        let image_rev = d
            .string(&[
                "sensor_info.image_rev",
                "image_rev",
                "sensor_info.build_rev",
                "build_rev",
            ])?
            .unwrap_or_default();
        let imu_measurements_per_packet = match imu_profile {
            ImuProfile::Legacy => 1,
            ImuProfile::Accel32Gyro32Nmea => d
                .uint(&["imu_data_format.imu_measurements_per_packet"], 64)?
                .filter(|n| *n > 0)
                .unwrap_or(8) as usize,
        };
        let lidar_enabled =
            lidar_enabled && d.find(&prof_refs).and_then(|(v, _)| v.as_str()) != Some("OFF");

        Ok(SensorInfo {
            source_name: source_name.to_string(),
            prod_line,
            prod_sn,
            image_rev,
            init_id,
            lidar_mode,
            udp_port_lidar,
            udp_port_imu,
            columns_per_frame,
            columns_per_packet,
            pixels_per_column,
            pixel_shift_by_row,
            column_window,
            profile,
            header_type,
            imu_profile,
            imu_measurements_per_packet,
            lidar_enabled,
            fps,
            beam_altitude_angles,
            beam_azimuth_angles,
            beam_to_lidar_transform,
            lidar_origin_to_beam_origin_mm,
            lidar_to_sensor_transform,
            imu_to_sensor_transform,
            extrinsic,
        })
    }

    /// The firmware's major.minor version from the image revision ("...-v3.1.0+..." -> (3, 1)).
    pub fn firmware_version(&self) -> Option<(u32, u32)> {
        let s = &self.image_rev;
        let bytes = s.as_bytes();
        for i in 0..bytes.len() {
            if bytes[i] == b'v' && bytes.get(i + 1).is_some_and(u8::is_ascii_digit) {
                let rest = &s[i + 1..];
                let mut it = rest.split(|c: char| !c.is_ascii_digit());
                let major = it.next()?.parse().ok()?;
                let minor = it.next().and_then(|m| m.parse().ok()).unwrap_or(0);
                return Some((major, minor));
            }
        }
        None
    }

    /// Whether the firmware fills the lidar packet footer's CRC-64: 3.x and later with the
    /// standard header (2.x writes 0 or a placeholder; the FUSA header's is not checked).
    pub fn crc_mode(&self) -> CrcMode {
        let fw3 = self.firmware_version().is_some_and(|(major, _)| major >= 3);
        if self.profile != LidarProfile::Legacy && self.header_type == HeaderType::Standard && fw3 {
            CrcMode::Checked
        } else {
            CrcMode::Absent
        }
    }

    pub fn imu_format(&self) -> ImuFormat {
        ImuFormat {
            profile: self.imu_profile,
            measurements_per_packet: self.imu_measurements_per_packet,
        }
    }

    /// The packet layout this metadata describes.
    pub fn packet_format(&self) -> PacketFormat {
        PacketFormat::new(
            self.profile,
            self.header_type,
            self.pixels_per_column,
            self.columns_per_packet,
            self.columns_per_frame,
            self.crc_mode(),
            self.imu_format(),
        )
    }

    /// The number of measurement ids inside the column window (handles wrapping windows).
    pub fn window_columns(&self) -> usize {
        let (a, b) = self.column_window;
        if a <= b {
            b - a + 1
        } else {
            self.columns_per_frame - a + b + 1
        }
    }

    /// Whether a measurement id lies inside the (possibly wrapping) column window.
    pub fn in_window(&self, m: usize) -> bool {
        let (a, b) = self.column_window;
        if a <= b {
            (a..=b).contains(&m)
        } else {
            m >= a || m <= b
        }
    }

    /// Writes the current nested JSON form (what the simulator ships and the sensor serves).
    pub fn to_json(&self) -> String {
        let v = serde_json::json!({
            "sensor_info": {
                "prod_line": self.prod_line,
                "prod_sn": self.prod_sn.to_string(),
                "image_rev": self.image_rev,
                "initialization_id": self.init_id,
                "status": "RUNNING",
            },
            "config_params": {
                "lidar_mode": self.lidar_mode,
                "udp_port_lidar": self.udp_port_lidar,
                "udp_port_imu": self.udp_port_imu,
                "udp_profile_lidar": self.profile.name(),
                "udp_profile_imu": match self.imu_profile { ImuProfile::Legacy => "LEGACY", ImuProfile::Accel32Gyro32Nmea => "ACCEL32_GYRO32_NMEA" },
                "columns_per_packet": self.columns_per_packet,
                "header_type": match self.header_type { HeaderType::Standard => "STANDARD", HeaderType::Fusa => "FUSA" },
            },
            "beam_intrinsics": {
                "beam_altitude_angles": self.beam_altitude_angles,
                "beam_azimuth_angles": self.beam_azimuth_angles,
                "beam_to_lidar_transform": self.beam_to_lidar_transform,
                "lidar_origin_to_beam_origin_mm": self.lidar_origin_to_beam_origin_mm,
            },
            "lidar_intrinsics": { "lidar_to_sensor_transform": self.lidar_to_sensor_transform },
            "imu_intrinsics": { "imu_to_sensor_transform": self.imu_to_sensor_transform },
            "lidar_data_format": {
                "columns_per_frame": self.columns_per_frame,
                "columns_per_packet": self.columns_per_packet,
                "pixels_per_column": self.pixels_per_column,
                "pixel_shift_by_row": self.pixel_shift_by_row,
                "column_window": [self.column_window.0, self.column_window.1],
                "udp_profile_lidar": self.profile.name(),
                "udp_profile_imu": match self.imu_profile { ImuProfile::Legacy => "LEGACY", ImuProfile::Accel32Gyro32Nmea => "ACCEL32_GYRO32_NMEA" },
                "header_type": match self.header_type { HeaderType::Standard => "STANDARD", HeaderType::Fusa => "FUSA" },
                "fps": self.fps,
            },
            "imu_data_format": { "imu_measurements_per_packet": self.imu_measurements_per_packet },
            "calibration_status": {},
            "ouster-sdk": { "extrinsic": self.extrinsic },
        });
        serde_json::to_string_pretty(&v).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn captures() -> std::path::PathBuf {
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/captures/ouster-sdk")
    }

    fn minimal_flat() -> serde_json::Value {
        serde_json::json!({
            "beam_altitude_angles": [10.0, 0.0, -10.0, -20.0],
            "beam_azimuth_angles": [3.0, 1.0, -1.0, -3.0],
            "lidar_mode": "1024x10",
        })
    }

    #[test]
    fn minimal_legacy_metadata_gets_ouster_defaults() {
        let m = SensorInfo::from_json(&minimal_flat().to_string(), "m.json").unwrap();
        assert_eq!(
            (
                m.columns_per_frame,
                m.pixels_per_column,
                m.columns_per_packet
            ),
            (1024, 4, 16)
        );
        assert_eq!(m.profile, LidarProfile::Legacy);
        assert_eq!(m.fps, 10);
        assert_eq!(m.column_window, (0, 1023));
        assert_eq!(m.lidar_to_sensor_transform, DEFAULT_LIDAR_TO_SENSOR);
        // No product line: the first-generation beam origin, as Ouster's SDK assumes.
        assert_eq!(m.lidar_origin_to_beam_origin_mm, 12.163);
        assert_eq!(m.beam_to_lidar_transform[3], 12.163);
        assert_eq!(m.pixel_shift_by_row, vec![18, 12, 6, 0]);
        assert_eq!((m.udp_port_lidar, m.udp_port_imu), (7502, 7503));
    }

    #[test]
    fn beam_origin_defaults_by_product_line() {
        assert_eq!(default_beam_origin_mm("OS-0-128"), 27.67);
        assert_eq!(default_beam_origin_mm("OS-1-64-U02"), 15.806);
        assert_eq!(default_beam_origin_mm("OS-2-32"), 13.762);
        assert_eq!(default_beam_origin_mm("OS-DOME-128"), 12.163);
    }

    #[test]
    fn errors_name_the_source_and_the_field() {
        let mut v = minimal_flat();
        v["beam_azimuth_angles"] = serde_json::json!([1.0, 2.0]);
        let e = SensorInfo::from_json(&v.to_string(), "/etc/s.json").unwrap_err();
        assert_eq!(e.source_name, "/etc/s.json");
        assert_eq!(e.field, "beam_azimuth_angles");
        assert!(e.problem.contains("expected 4"), "{e}");

        let mut v = minimal_flat();
        v["beam_altitude_angles"][2] = serde_json::json!("x");
        let e = SensorInfo::from_json(&v.to_string(), "s.json").unwrap_err();
        assert_eq!(e.field, "beam_altitude_angles[2]");

        let mut v = minimal_flat();
        v["data_format"] = serde_json::json!({"udp_profile_lidar": "RNG99"});
        let e = SensorInfo::from_json(&v.to_string(), "s.json").unwrap_err();
        assert_eq!(e.field, "data_format.udp_profile_lidar");
        assert!(
            e.problem.contains("RNG19_RFL8_SIG16_NIR16"),
            "lists the supported ones: {e}"
        );

        let mut v = minimal_flat();
        v["data_format"] = serde_json::json!({"column_window": [0, 5000]});
        assert_eq!(
            SensorInfo::from_json(&v.to_string(), "s")
                .unwrap_err()
                .field,
            "data_format.column_window"
        );

        let e = SensorInfo::from_json("{\"lidar_mode\": \"1024x10\"}", "s.json").unwrap_err();
        assert_eq!(e.field, "beam_intrinsics.beam_altitude_angles");
        assert!(e.problem.contains("missing"));

        let e = SensorInfo::from_json("not json", "s.json").unwrap_err();
        assert!(
            e.to_string().starts_with("s.json: (json): not valid JSON"),
            "{e}"
        );
        let e = SensorInfo::from_file(std::path::Path::new("/nonexistent/x.json")).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/x.json"), "{e}");
    }

    #[test]
    fn both_forms_of_real_metadata_parse() {
        let dir = captures();
        if !dir.exists() {
            eprintln!("skipping: no shared captures");
            return;
        }
        // Flat legacy form (firmware 2.x).
        let m = SensorInfo::from_file(&dir.join("OS-1-32-G_v2.1.1_1024x10.json")).unwrap();
        assert_eq!(
            (m.prod_line.as_str(), m.pixels_per_column, m.profile),
            ("OS-1-32-G", 32, LidarProfile::Legacy)
        );
        assert_eq!(m.crc_mode(), CrcMode::Absent);
        // Current nested form, firmware 3.2, standard header: CRC checked.
        let m = SensorInfo::from_file(&dir.join("crc_test.json")).unwrap();
        assert_eq!(
            (m.columns_per_frame, m.profile),
            (512, LidarProfile::RNG15_RFL8_NIR8)
        );
        assert_eq!(m.firmware_version(), Some((3, 2)));
        assert_eq!(m.crc_mode(), CrcMode::Checked);
        assert_eq!(m.prod_sn, 122247000785);
        // FUSA profile without header_type: the FUSA header is implied.
        let m = SensorInfo::from_file(&dir.join("OS-1-128_767798045_1024x10_20230712_120049.json"))
            .unwrap();
        assert_eq!(m.header_type, HeaderType::Fusa);
        // Wrapping window.
        let m = SensorInfo::from_file(&dir.join("windowed_frame2_0.json")).unwrap();
        assert_eq!(m.column_window, (370, 85));
        assert_eq!(m.window_columns(), 228);
        assert!(m.in_window(0) && m.in_window(400) && !m.in_window(200));
        // IMU only: lidar off, a lidar profile we do not decode, 8 IMU samples per packet.
        let m = SensorInfo::from_file(&dir.join("imu_zm_no_lidar_0.json")).unwrap();
        assert!(!m.lidar_enabled);
        assert_eq!(
            (m.imu_profile, m.imu_measurements_per_packet),
            (ImuProfile::Accel32Gyro32Nmea, 8)
        );
    }

    #[test]
    fn written_json_parses_back_to_the_same_sensor() {
        for p in LidarProfile::ALL {
            let a = synthetic_sensor("OS-1-128", 128, "2048x10", p).unwrap();
            let b = SensorInfo::from_json(&a.to_json(), "(synthetic)").unwrap();
            assert_eq!(a, b, "{p:?}");
        }
    }

    #[test]
    fn fetches_from_a_sensor_http_api() {
        use std::io::{Read, Write};
        let info = synthetic_sensor(
            "OS-1-64",
            64,
            "1024x20",
            LidarProfile::RNG19_RFL8_SIG16_NIR16,
        )
        .unwrap();
        let body = info.to_json();
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap().to_string();
        let t = std::thread::spawn(move || {
            let (mut c, _) = l.accept().unwrap();
            let mut req = [0u8; 2048];
            let n = c.read(&mut req).unwrap();
            let req = String::from_utf8_lossy(&req[..n]).to_string();
            let resp = format!(
                "HTTP/1.1 200 OK\r\nContent-Length: {}\r\n\r\n{}",
                body.len(),
                body
            );
            c.write_all(resp.as_bytes()).unwrap();
            req
        });
        let got = SensorInfo::fetch(&addr, std::time::Duration::from_secs(2)).unwrap();
        let req = t.join().unwrap();
        assert!(
            req.starts_with("GET /api/v1/sensor/metadata HTTP/1.1"),
            "{req}"
        );
        assert_eq!(
            got.source_name,
            format!("http://{addr}/api/v1/sensor/metadata")
        );
        assert_eq!(
            SensorInfo {
                source_name: info.source_name.clone(),
                ..got
            },
            info
        );
    }
}
