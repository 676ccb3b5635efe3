//! The emulated sensor's HTTP API on a std `TcpListener`: `GET /api/v1/sensor/metadata`
//! (and its sub-objects), `GET/POST /api/v1/sensor/config`, `GET /api/v1/system/firmware`.
//! One request per connection, bodies by Content-Length; enough for `livehps sensor` and
//! Ouster's own tools, with no web framework.

use serde_json::{Map, Value};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the API serves and what a config POST changes. The sender reads it every frame.
#[derive(Debug, Clone)]
pub struct ApiState {
    pub metadata: Value,
    pub config: Map<String, Value>,
    /// Config keys whose change needs the scene rebuilt (the sender does it); a pcap source
    /// cannot change them.
    pub rebuildable: bool,
    /// Bumped on every accepted config change.
    pub generation: u64,
}

/// The keys a config POST may set, and whether the emulator can apply a change of each.
const LIVE_KEYS: [&str; 5] = [
    "udp_dest",
    "udp_port_lidar",
    "udp_port_imu",
    "operating_mode",
    "timestamp_mode",
];
const REBUILD_KEYS: [&str; 2] = ["lidar_mode", "udp_profile_lidar"];
const FIXED_KEYS: [&str; 6] = [
    "udp_profile_imu",
    "columns_per_packet",
    "azimuth_window",
    "signal_multiplier",
    "multipurpose_io_mode",
    "phase_lock_enable",
];

/// Applies a config POST body; `Err` is the 400 response's message, naming the key.
pub fn apply_config(state: &mut ApiState, body: &[u8]) -> Result<(), String> {
    let v: Value = serde_json::from_slice(body).map_err(|e| format!("body is not JSON: {e}"))?;
    let Value::Object(m) = v else {
        return Err("body must be a JSON object".into());
    };
    let mut next = state.config.clone();
    for (k, v) in m {
        let same = state.config.get(&k) == Some(&v);
        let ok = match k.as_str() {
            "udp_port_lidar" | "udp_port_imu" => {
                v.as_u64().is_some_and(|p| (1..=65535).contains(&p))
            }
            "udp_dest" => v
                .as_str()
                .is_some_and(|s| s.is_empty() || s.parse::<std::net::IpAddr>().is_ok()),
            "operating_mode" => matches!(v.as_str(), Some("NORMAL" | "STANDBY")),
            "timestamp_mode" => v.is_string(),
            "lidar_mode" => v
                .as_str()
                .is_some_and(|s| crate::ouster::metadata::parse_lidar_mode(s).is_some()),
            "udp_profile_lidar" => v
                .as_str()
                .is_some_and(|s| crate::ouster::packet::LidarProfile::from_name(s).is_some()),
            _ => true,
        };
        if !ok {
            return Err(format!("`{k}`: invalid value {v}"));
        }
        if !(LIVE_KEYS.contains(&k.as_str())
            || REBUILD_KEYS.contains(&k.as_str())
            || FIXED_KEYS.contains(&k.as_str()))
        {
            return Err(format!("`{k}`: unknown config key"));
        }
        if !same && FIXED_KEYS.contains(&k.as_str()) {
            return Err(format!(
                "`{k}`: the emulator cannot change this (is {})",
                state.config.get(&k).unwrap_or(&Value::Null)
            ));
        }
        if !same && REBUILD_KEYS.contains(&k.as_str()) && !state.rebuildable {
            return Err(format!("`{k}`: a pcap source cannot change this"));
        }
        next.insert(k, v);
    }
    state.config = next;
    state.generation += 1;
    Ok(())
}

fn respond(s: &mut TcpStream, status: u16, body: &str) {
    let reason = match status {
        200 => "OK",
        204 => "No Content",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        _ => "Error",
    };
    let head = format!(
        "HTTP/1.1 {status} {reason}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    // A client that went away is not the emulator's problem.
    let _ = s
        .write_all(head.as_bytes())
        .and_then(|_| s.write_all(body.as_bytes()));
}

/// Reads one request: (method, path, body). `None` on a malformed or oversized request.
fn read_request(s: &mut TcpStream) -> Option<(String, String, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 4096];
    let head_end = loop {
        let n = s.read(&mut chunk).ok()?;
        if n == 0 {
            return None;
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        if buf.len() > 64 << 10 {
            return None;
        }
    };
    let head = std::str::from_utf8(&buf[..head_end]).ok()?;
    let mut lines = head.split("\r\n");
    let mut first = lines.next()?.split(' ');
    let (method, path) = (first.next()?.to_string(), first.next()?.to_string());
    let len = lines
        .filter_map(|l| l.split_once(':'))
        .find(|(k, _)| k.trim().eq_ignore_ascii_case("content-length"))
        .and_then(|(_, v)| v.trim().parse::<usize>().ok())
        .unwrap_or(0);
    if len > 1 << 20 {
        return None;
    }
    let mut body = buf[head_end..].to_vec();
    while body.len() < len {
        let n = s.read(&mut chunk).ok()?;
        if n == 0 {
            return None;
        }
        body.extend_from_slice(&chunk[..n]);
    }
    body.truncate(len);
    Some((method, path, body))
}

fn handle(mut s: TcpStream, state: &Mutex<ApiState>) {
    let _ = s.set_read_timeout(Some(Duration::from_secs(2)));
    let _ = s.set_write_timeout(Some(Duration::from_secs(2)));
    let Some((method, path, body)) = read_request(&mut s) else {
        respond(&mut s, 400, "\"malformed request\"");
        return;
    };
    let path = path
        .split('?')
        .next()
        .unwrap_or("")
        .trim_end_matches('/')
        .to_string();
    // A poisoned lock means a handler panicked mid-update; the state is still usable.
    let mut st = state.lock().unwrap_or_else(|p| p.into_inner());
    match (method.as_str(), path.as_str()) {
        ("GET", "/api/v1/sensor/metadata") => respond(&mut s, 200, &st.metadata.to_string()),
        ("GET", p) if p.starts_with("/api/v1/sensor/metadata/") => {
            let key = &p["/api/v1/sensor/metadata/".len()..];
            match st.metadata.get(key) {
                Some(v) => respond(&mut s, 200, &v.to_string()),
                None => respond(
                    &mut s,
                    404,
                    &Value::String(format!("no metadata section {key}")).to_string(),
                ),
            }
        }
        ("GET", "/api/v1/sensor/config") => {
            respond(&mut s, 200, &Value::Object(st.config.clone()).to_string())
        }
        ("POST" | "PUT", "/api/v1/sensor/config") => match apply_config(&mut st, &body) {
            Ok(()) => respond(&mut s, 204, ""),
            Err(e) => respond(&mut s, 400, &Value::String(e).to_string()),
        },
        ("GET", "/api/v1/system/firmware") => {
            let fw = st
                .metadata
                .pointer("/sensor_info/image_rev")
                .cloned()
                .unwrap_or(Value::Null);
            respond(&mut s, 200, &serde_json::json!({ "fw": fw }).to_string())
        }
        (_, "/api/v1/sensor/metadata" | "/api/v1/sensor/config" | "/api/v1/system/firmware") => {
            respond(&mut s, 405, "\"method not allowed\"")
        }
        _ => respond(
            &mut s,
            404,
            &Value::String(format!("no endpoint {path}")).to_string(),
        ),
    }
}

/// Serves until `stop` is set (checked every 20 ms).
pub fn serve(
    listener: TcpListener,
    state: Arc<Mutex<ApiState>>,
    stop: Arc<AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    listener.set_nonblocking(true)?;
    Ok(std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            match listener.accept() {
                Ok((s, _)) => {
                    let _ = s.set_nonblocking(false);
                    handle(s, &state);
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(e) => {
                    tracing::warn!("emulator http: accept failed: {e}");
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        }
    }))
}
