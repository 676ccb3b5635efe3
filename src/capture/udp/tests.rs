//! Live tests on loopback only: every datagram here goes to 127.0.0.1, ::1, or a multicast
//! group restricted to the host (TTL 0 on the loopback interface).

use std::net::UdpSocket;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::*;

fn config(bind: &str, ports: usize) -> UdpConfig {
    UdpConfig {
        bind: bind.parse().unwrap(),
        ports: vec![0; ports],
        recv_buffer_bytes: 1 << 20,
        poll_timeout: Duration::from_millis(50),
        ..Default::default()
    }
}

#[derive(Debug)]
struct Got {
    src: SocketAddr,
    dst: SocketAddr,
    payload: Vec<u8>,
    ts: u64,
}

/// Reads `n` datagrams, giving up after a few seconds of nothing.
fn receive(s: &mut UdpSource, n: usize) -> Vec<Got> {
    let mut out = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while out.len() < n && Instant::now() < deadline {
        match s.next().unwrap() {
            Next::Datagram(d) => out.push(Got {
                src: d.src,
                dst: d.dst,
                payload: d.payload.to_vec(),
                ts: d.timestamp_ns,
            }),
            Next::Idle => {}
            Next::End => panic!("a live source never ends"),
        }
    }
    out
}

fn payload(port: usize, k: usize) -> Vec<u8> {
    let len = [0, 1, 48, 1500, 8448, 24896][k % 6];
    (0..len).map(|i| (i + k * 7 + port) as u8).collect()
}

/// Sends to every port, receives everything back, then checks that silence reads as Idle.
fn round_trip(bind: &str) {
    let mut s = match UdpSource::bind(&config(bind, 2)) {
        Ok(s) => s,
        Err(e) if bind.contains(':') => return eprintln!("skipping IPv6 loopback test: {e}"),
        Err(e) => panic!("{e}"),
    };
    let ports: Vec<SocketAddr> = s.local_addrs().collect();
    assert!(
        ports.iter().all(|p| p.port() != 0),
        "ephemeral ports resolved: {ports:?}"
    );
    let tx = UdpSocket::bind(SocketAddr::new(bind.parse().unwrap(), 0)).unwrap();
    let before = now_ns();
    let mut sent = Vec::new();
    for k in 0..30 {
        let port = k % 3 / 2; // two lidar datagrams for every IMU one
        let p = payload(port, k);
        tx.send_to(&p, ports[port]).unwrap();
        sent.push((ports[port], p));
    }
    let got = receive(&mut s, sent.len());
    let after = now_ns();
    assert_eq!(got.len(), sent.len(), "every datagram arrives");
    for (port, _) in ports.iter().enumerate() {
        // Order is kept within one socket (not across them).
        let want: Vec<&Vec<u8>> = sent
            .iter()
            .filter(|(a, _)| *a == ports[port])
            .map(|(_, p)| p)
            .collect();
        let have: Vec<&Vec<u8>> = got
            .iter()
            .filter(|g| g.dst == ports[port])
            .map(|g| &g.payload)
            .collect();
        assert_eq!(have, want, "port {port}");
    }
    for g in &got {
        assert_eq!(g.src, tx.local_addr().unwrap());
        assert!(
            (before..=after).contains(&g.ts),
            "receive time {} within [{before}, {after}]",
            g.ts
        );
    }
    let t = Instant::now();
    assert!(matches!(s.next().unwrap(), Next::Idle));
    assert!(
        t.elapsed() >= Duration::from_millis(40),
        "Idle only after the poll timeout"
    );
    let st = s.stats();
    assert_eq!(
        (st.frames, st.datagrams, st.kernel_drops, st.oversize),
        (30, 30, 0, 0)
    );
}

#[test]
fn loopback_ipv4_receives_every_datagram_on_every_port_then_idles() {
    round_trip("127.0.0.1");
}

#[test]
fn loopback_ipv6_receives_every_datagram_on_every_port_then_idles() {
    round_trip("::1");
}

#[test]
fn a_busy_lidar_socket_does_not_starve_the_imu_socket() {
    let mut s = UdpSource::bind(&config("127.0.0.1", 2)).unwrap();
    let ports: Vec<SocketAddr> = s.local_addrs().collect();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    for k in 0..200u32 {
        tx.send_to(&k.to_le_bytes(), ports[0]).unwrap();
    }
    for k in 0..5u32 {
        tx.send_to(&(1000 + k).to_le_bytes(), ports[1]).unwrap();
    }
    let got = receive(&mut s, 205);
    assert_eq!(got.len(), 205);
    // With both queues full, reads alternate between the sockets.
    let imu_positions: Vec<usize> = got
        .iter()
        .enumerate()
        .filter(|(_, g)| g.dst == ports[1])
        .map(|(i, _)| i)
        .collect();
    assert!(
        imu_positions.iter().all(|&i| i < 12),
        "IMU datagrams read at {imu_positions:?}"
    );
}

#[cfg(target_os = "linux")]
#[test]
fn kernel_drops_are_counted_when_the_receive_buffer_overflows() {
    let mut c = config("127.0.0.1", 1);
    c.recv_buffer_bytes = 4096;
    let mut s = UdpSource::bind(&c).unwrap();
    let port = s.local_addrs().next().unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let blob = [7u8; 1000];
    for _ in 0..200 {
        tx.send_to(&blob, port).unwrap();
    }
    let mut received = 0;
    while let Next::Datagram(_) = s.next().unwrap() {
        received += 1;
    }
    // The kernel reports drops with the next datagram it queues: send one after the flood.
    tx.send_to(b"marker", port).unwrap();
    let marker = receive(&mut s, 1);
    received += marker.len();
    assert_eq!(
        marker.last().map(|g| g.payload.as_slice()),
        Some(&b"marker"[..])
    );
    let st = s.stats();
    assert!(
        st.kernel_drops > 0,
        "a 4 KiB buffer cannot hold 200 KB: {st:?}"
    );
    assert_eq!(
        received as u64 + st.kernel_drops,
        201,
        "every datagram is either received or counted: {st:?}"
    );
}

#[test]
fn oversize_datagrams_are_counted_and_dropped() {
    let mut c = config("127.0.0.1", 1);
    c.max_datagram = 100;
    let mut s = UdpSource::bind(&c).unwrap();
    let port = s.local_addrs().next().unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    tx.send_to(&[1; 101], port).unwrap();
    tx.send_to(&[2; 100], port).unwrap();
    let got = receive(&mut s, 1);
    assert_eq!(got[0].payload, vec![2; 100]);
    assert_eq!(
        (s.stats().oversize, s.stats().frames, s.stats().datagrams),
        (1, 2, 1)
    );
}

#[derive(Clone)]
struct LogBuf(Arc<Mutex<Vec<u8>>>);

impl io::Write for LogBuf {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_capped_receive_buffer_warns_with_the_sysctl_that_fixes_it() {
    let want = 64usize << 20;
    let max = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
        .ok()
        .and_then(|s| s.trim().parse::<usize>().ok());
    if max.is_none_or(|m| m >= want) {
        return eprintln!("skipping: rmem_max unknown or not below {want}");
    }
    let logs = LogBuf(Arc::new(Mutex::new(Vec::new())));
    let w = logs.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_writer(move || w.clone())
        .with_ansi(false)
        .finish();
    let mut c = config("127.0.0.1", 1);
    c.recv_buffer_bytes = want;
    let s = tracing::subscriber::with_default(subscriber, || UdpSource::bind(&c)).unwrap();
    assert!(s.recv_buffer_size() < 2 * want);
    let text = String::from_utf8(logs.0.lock().unwrap().clone()).unwrap();
    assert!(
        text.contains("WARN") && text.contains(&format!("sysctl -w net.core.rmem_max={want}")),
        "{text}"
    );
}

#[test]
fn bind_errors_name_the_address() {
    // 192.0.2.0/24 is documentation space: never on this host, so bind fails; nothing is sent.
    let e = UdpSource::bind(&config("192.0.2.99", 1))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("192.0.2.99:0") && e.contains("cannot bind"),
        "{e}"
    );
    let mut c = config("127.0.0.1", 1);
    c.multicast_group = Some("ff02::1".parse().unwrap());
    let e = UdpSource::bind(&c).err().unwrap().to_string();
    assert!(e.contains("IP version"), "{e}");
    assert!(UdpSource::bind(&config("127.0.0.1", 0)).is_err());
}

#[test]
fn multicast_join_receives_group_traffic_on_loopback() {
    let group = Ipv4Addr::new(239, 255, 76, 67);
    let mut c = config("0.0.0.0", 1);
    c.multicast_group = Some(IpAddr::V4(group));
    c.multicast_interface_v4 = Ipv4Addr::LOCALHOST;
    let mut s = match UdpSource::bind(&c) {
        Ok(s) => s,
        Err(e) => return eprintln!("skipping: no multicast on loopback here ({e})"),
    };
    let port = s.local_addrs().next().unwrap().port();
    let tx = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
    // Keep the datagram on this host: loopback interface, TTL 0.
    let setup = tx
        .set_multicast_if_v4(&Ipv4Addr::LOCALHOST)
        .and_then(|()| tx.set_multicast_ttl_v4(0))
        .and_then(|()| tx.set_multicast_loop_v4(true))
        .and_then(|()| {
            tx.send_to(
                b"to the group",
                &SocketAddr::new(IpAddr::V4(group), port).into(),
            )
        });
    if let Err(e) = setup {
        return eprintln!("skipping: cannot send multicast on loopback here ({e})");
    }
    let got = receive(&mut s, 1);
    assert_eq!(
        got.first().map(|g| g.payload.as_slice()),
        Some(&b"to the group"[..])
    );
}
