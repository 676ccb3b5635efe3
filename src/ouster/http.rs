//! A small HTTP/1.1 client for the sensor's REST API (`/api/v1/sensor/metadata`,
//! `/api/v1/sensor/config`): one request per connection, timeouts on every step, bodies by
//! Content-Length, chunked encoding, or connection close. The sensor is on a local network;
//! a full HTTP stack would add nothing but dependencies.

use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum HttpError {
    #[error("http://{host}{path}: {detail}")]
    Io {
        host: String,
        path: String,
        detail: String,
    },
    #[error("http://{host}{path}: HTTP {status}: {body}")]
    Status {
        host: String,
        path: String,
        status: u16,
        body: String,
    },
    #[error("http://{host}{path}: malformed response: {detail}")]
    Malformed {
        host: String,
        path: String,
        detail: String,
    },
}

/// Largest response accepted (metadata of a 128-beam sensor is ~50 KB).
const MAX_RESPONSE: usize = 16 << 20;

pub struct Response {
    pub status: u16,
    pub body: Vec<u8>,
}

/// `host` is "name", "name:port", "1.2.3.4", "[fe80::1]:80"; port 80 when absent.
fn with_port(host: &str) -> String {
    let bracketed_v6 = host.starts_with('[');
    let has_port = if bracketed_v6 {
        host.contains("]:")
    } else {
        host.matches(':').count() == 1
    };
    if has_port {
        host.to_string()
    } else if !bracketed_v6 && host.contains(':') {
        format!("[{host}]:80")
    } else {
        format!("{host}:80")
    }
}

/// Sends one request and returns the response, failing on non-2xx statuses.
pub fn request(
    method: &str,
    host: &str,
    path: &str,
    body: Option<&[u8]>,
    timeout: Duration,
) -> Result<Response, HttpError> {
    let io = |e: std::io::Error| HttpError::Io {
        host: host.into(),
        path: path.into(),
        detail: e.to_string(),
    };
    let addr = with_port(host);
    let sock = addr
        .to_socket_addrs()
        .map_err(io)?
        .next()
        .ok_or_else(|| HttpError::Io {
            host: host.into(),
            path: path.into(),
            detail: "no address".into(),
        })?;
    let mut s = TcpStream::connect_timeout(&sock, timeout).map_err(io)?;
    s.set_read_timeout(Some(timeout)).map_err(io)?;
    s.set_write_timeout(Some(timeout)).map_err(io)?;
    let mut req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {host}\r\nUser-Agent: livehps\r\nAccept: application/json\r\nConnection: close\r\n"
    );
    if let Some(b) = body {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            b.len()
        ));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).map_err(io)?;
    if let Some(b) = body {
        s.write_all(b).map_err(io)?;
    }
    let mut raw = Vec::new();
    Read::by_ref(&mut s)
        .take(MAX_RESPONSE as u64 + 1)
        .read_to_end(&mut raw)
        .map_err(io)?;
    let resp = parse_response(&raw).map_err(|detail| HttpError::Malformed {
        host: host.into(),
        path: path.into(),
        detail,
    })?;
    if !(200..300).contains(&resp.status) {
        let text = String::from_utf8_lossy(&resp.body);
        return Err(HttpError::Status {
            host: host.into(),
            path: path.into(),
            status: resp.status,
            body: text.chars().take(200).collect(),
        });
    }
    Ok(resp)
}

pub fn get(host: &str, path: &str, timeout: Duration) -> Result<Response, HttpError> {
    request("GET", host, path, None, timeout)
}

/// Parses a complete HTTP/1.x response (the connection was closed by the server).
pub fn parse_response(raw: &[u8]) -> Result<Response, String> {
    if raw.len() > MAX_RESPONSE {
        return Err(format!("response larger than {MAX_RESPONSE} bytes"));
    }
    let end = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .ok_or("no end of headers")?;
    let head = std::str::from_utf8(&raw[..end]).map_err(|_| "headers are not text")?;
    let mut lines = head.split("\r\n");
    let status_line = lines.next().ok_or("empty response")?;
    let mut parts = status_line.split_whitespace();
    let version = parts.next().unwrap_or("");
    if !version.starts_with("HTTP/1.") {
        return Err(format!("not an HTTP/1.x status line: {status_line:?}"));
    }
    let status: u16 = parts
        .next()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| format!("bad status line {status_line:?}"))?;
    let mut length: Option<usize> = None;
    let mut chunked = false;
    for l in lines {
        let Some((k, v)) = l.split_once(':') else {
            continue;
        };
        let (k, v) = (k.trim().to_ascii_lowercase(), v.trim());
        if k == "content-length" {
            length = Some(v.parse().map_err(|_| format!("bad Content-Length {v:?}"))?);
        } else if k == "transfer-encoding" && v.to_ascii_lowercase().contains("chunked") {
            chunked = true;
        }
    }
    let rest = &raw[end + 4..];
    let body = if chunked {
        dechunk(rest)?
    } else if let Some(n) = length {
        rest.get(..n)
            .ok_or_else(|| format!("body has {} of {n} bytes", rest.len()))?
            .to_vec()
    } else {
        rest.to_vec()
    };
    Ok(Response { status, body })
}

fn dechunk(mut b: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    loop {
        let eol = b
            .windows(2)
            .position(|w| w == b"\r\n")
            .ok_or("chunk size line not terminated")?;
        let line = std::str::from_utf8(&b[..eol]).map_err(|_| "chunk size not text")?;
        let size_txt = line.split(';').next().unwrap_or("").trim();
        let size = usize::from_str_radix(size_txt, 16)
            .map_err(|_| format!("bad chunk size {size_txt:?}"))?;
        b = &b[eol + 2..];
        if size == 0 {
            return Ok(out);
        }
        let chunk = b.get(..size).ok_or("chunk cut short")?;
        out.extend_from_slice(chunk);
        b = b.get(size + 2..).ok_or("chunk not terminated")?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    fn serve_once(response: &'static [u8]) -> String {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap().to_string();
        std::thread::spawn(move || {
            if let Ok((mut c, _)) = l.accept() {
                let mut buf = [0u8; 4096];
                let _ = c.read(&mut buf);
                let _ = c.write_all(response);
            }
        });
        addr
    }

    #[test]
    fn content_length_and_chunked_bodies() {
        let a = serve_once(b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello");
        assert_eq!(
            get(&a, "/x", Duration::from_secs(2)).unwrap().body,
            b"hello"
        );
        let a = serve_once(b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n3\r\nabc\r\n2;ext\r\nde\r\n0\r\n\r\n");
        assert_eq!(
            get(&a, "/x", Duration::from_secs(2)).unwrap().body,
            b"abcde"
        );
    }

    #[test]
    fn errors_name_the_url_and_status() {
        let a = serve_once(b"HTTP/1.1 404 Not Found\r\nContent-Length: 9\r\n\r\nnot found");
        let e = get(&a, "/api/v1/sensor/metadata", Duration::from_secs(2))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("/api/v1/sensor/metadata") && e.contains("404"),
            "{e}"
        );
        let a = serve_once(b"garbage");
        assert!(matches!(
            get(&a, "/", Duration::from_secs(2)),
            Err(HttpError::Malformed { .. })
        ));
        // Nobody listening.
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let dead = l.local_addr().unwrap().to_string();
        drop(l);
        assert!(matches!(
            get(&dead, "/", Duration::from_millis(500)),
            Err(HttpError::Io { .. })
        ));
    }

    #[test]
    fn hosts_get_port_80_by_default() {
        assert_eq!(
            with_port("os-122201000998.local"),
            "os-122201000998.local:80"
        );
        assert_eq!(with_port("10.0.0.2:8080"), "10.0.0.2:8080");
        assert_eq!(with_port("fe80::1"), "[fe80::1]:80");
        assert_eq!(with_port("[fe80::1]:81"), "[fe80::1]:81");
    }
}
