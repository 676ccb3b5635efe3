//! Live UDP source: one socket per port (lidar, IMU), polled without an async runtime.
//!
//! Every datagram is received into one preallocated buffer. What is counted:
//! - `frames`: datagrams read from the sockets, `datagrams`: those handed out;
//! - `oversize`: datagrams longer than the buffer (the kernel truncated them; we drop them);
//! - `kernel_drops` (Linux): datagrams the kernel dropped because the socket's receive buffer
//!   was full, read from the SO_RXQ_OVFL counter that comes with each datagram. The counter is
//!   attached at queue time, so drops are reported with the first datagram queued after them.
//!
//! The datagram's `dst` is the socket's bound address (so `0.0.0.0:7502` when bound to any
//! address); the router keys on its port. Its timestamp is the kernel's receive time
//! (SO_TIMESTAMPNS, CLOCK_REALTIME) where available, else the time it was read.
#![cfg(unix)]

use std::io;
use std::mem::{self, MaybeUninit};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV6};
use std::os::fd::AsRawFd;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use socket2::{Domain, Protocol, Socket, Type};

use super::{CaptureError, Datagram, DatagramSource, Next, SourceStats};

/// Where and how to listen.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UdpConfig {
    /// Address to bind (IPv4 or IPv6); the unspecified address listens on all interfaces.
    pub bind: IpAddr,
    /// One socket per port; 0 asks the kernel for an ephemeral port.
    pub ports: Vec<u16>,
    /// Requested SO_RCVBUF per socket (0 keeps the kernel default). A lidar sends up to
    /// ~32 MB/s, so the default (~200 KiB) overflows during any scheduling hiccup.
    pub recv_buffer_bytes: usize,
    /// Multicast group to join on every socket, if the sensor sends to one.
    pub multicast_group: Option<IpAddr>,
    /// Interface address for an IPv4 join (unspecified: the kernel picks by route).
    pub multicast_interface_v4: Ipv4Addr,
    /// Interface index for an IPv6 join (0: the kernel picks).
    pub multicast_interface_v6: u32,
    /// How long [`DatagramSource::next`] waits before answering [`Next::Idle`].
    pub poll_timeout: Duration,
    /// Receive buffer size; longer datagrams are counted as `oversize` and dropped.
    pub max_datagram: usize,
}

impl Default for UdpConfig {
    fn default() -> Self {
        UdpConfig {
            bind: IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            ports: vec![7502, 7503],
            recv_buffer_bytes: 8 << 20,
            multicast_group: None,
            multicast_interface_v4: Ipv4Addr::UNSPECIFIED,
            multicast_interface_v6: 0,
            poll_timeout: Duration::from_millis(100),
            max_datagram: 65536,
        }
    }
}

struct Port {
    socket: Socket,
    local: SocketAddr,
    /// Last SO_RXQ_OVFL value seen: the kernel reports a running total.
    drops_seen: u32,
}

/// Receives UDP datagrams from one or more ports. See the module docs.
pub struct UdpSource {
    ports: Vec<Port>,
    pollfds: Vec<libc::pollfd>,
    /// Bit i: port i had data at the last poll and has not yet said "would block".
    ready: u64,
    /// Round-robin position, so a busy lidar socket cannot starve the IMU socket.
    cursor: usize,
    reads_since_poll: usize,
    timeout_ms: i32,
    buf: Box<[u8]>,
    /// Control messages (drop counter, timestamp); u64 for cmsghdr alignment.
    cmsg: [u64; 16],
    recv_buffer: usize,
    stats: SourceStats,
}

fn sock_err(addr: impl std::fmt::Display, what: &str, e: io::Error) -> CaptureError {
    CaptureError::Socket {
        addr: addr.to_string(),
        detail: format!("{what}: {e}"),
    }
}

#[cfg(target_os = "linux")]
fn enable(socket: &Socket, option: libc::c_int) -> io::Result<()> {
    let one: libc::c_int = 1;
    // SAFETY: a valid fd and a c_int option value of the advertised size.
    let r = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            option,
            (&one as *const libc::c_int).cast(),
            mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

impl UdpSource {
    /// Binds one socket per port and joins the multicast group if one is given.
    pub fn bind(config: &UdpConfig) -> Result<Self, CaptureError> {
        if config.ports.is_empty() || config.ports.len() > 64 {
            return Err(CaptureError::Socket {
                addr: config.bind.to_string(),
                detail: format!(
                    "between 1 and 64 ports are needed, {} given",
                    config.ports.len()
                ),
            });
        }
        let mut ports = Vec::with_capacity(config.ports.len());
        let mut recv_buffer = 0;
        for &port in &config.ports {
            let addr = SocketAddr::new(config.bind, port);
            let p = Self::open_port(addr, config)?;
            recv_buffer = p.1;
            ports.push(p.0);
        }
        let pollfds = ports
            .iter()
            .map(|p| libc::pollfd {
                fd: p.socket.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        Ok(UdpSource {
            ports,
            pollfds,
            ready: 0,
            cursor: 0,
            reads_since_poll: 0,
            timeout_ms: i32::try_from(config.poll_timeout.as_millis()).unwrap_or(i32::MAX),
            buf: vec![0u8; config.max_datagram.max(1)].into_boxed_slice(),
            cmsg: [0; 16],
            recv_buffer,
            stats: SourceStats::default(),
        })
    }

    fn open_port(addr: SocketAddr, config: &UdpConfig) -> Result<(Port, usize), CaptureError> {
        let socket = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))
            .map_err(|e| sock_err(addr, "cannot create socket", e))?;
        // Lets a restarted daemon bind at once, and a second listener share a multicast port.
        socket
            .set_reuse_address(true)
            .map_err(|e| sock_err(addr, "SO_REUSEADDR", e))?;
        let requested = config.recv_buffer_bytes;
        if requested > 0 {
            socket
                .set_recv_buffer_size(requested)
                .map_err(|e| sock_err(addr, "SO_RCVBUF", e))?;
        }
        let effective = socket
            .recv_buffer_size()
            .map_err(|e| sock_err(addr, "SO_RCVBUF", e))?;
        // Linux doubles what it grants (bookkeeping overhead) and reports the doubled value.
        let granted = if cfg!(target_os = "linux") {
            effective / 2
        } else {
            effective
        };
        if requested > 0 && granted < requested {
            tracing::warn!(
                "udp {addr}: the kernel capped SO_RCVBUF at {granted} bytes (asked for {requested}); \
                 bursts will be dropped. Fix: sysctl -w net.core.rmem_max={requested} \
                 (Linux reports double the capped value: getsockopt says {effective})"
            );
        }
        #[cfg(target_os = "linux")]
        for (opt, name) in [
            (libc::SO_RXQ_OVFL, "SO_RXQ_OVFL"),
            (libc::SO_TIMESTAMPNS, "SO_TIMESTAMPNS"),
        ] {
            if let Err(e) = enable(&socket, opt) {
                tracing::debug!("udp {addr}: {name} unavailable ({e}); carrying on without it");
            }
        }
        socket
            .bind(&addr.into())
            .map_err(|e| sock_err(addr, "cannot bind", e))?;
        match (config.multicast_group, addr.ip()) {
            (None, _) => {}
            (Some(IpAddr::V4(g)), IpAddr::V4(_)) => socket
                .join_multicast_v4(&g, &config.multicast_interface_v4)
                .map_err(|e| sock_err(addr, &format!("cannot join multicast group {g}"), e))?,
            (Some(IpAddr::V6(g)), IpAddr::V6(_)) => socket
                .join_multicast_v6(&g, config.multicast_interface_v6)
                .map_err(|e| sock_err(addr, &format!("cannot join multicast group {g}"), e))?,
            (Some(g), _) => {
                return Err(sock_err(
                    addr,
                    "multicast",
                    io::Error::other(format!("group {g} is not of the bind address's IP version")),
                ));
            }
        }
        socket
            .set_nonblocking(true)
            .map_err(|e| sock_err(addr, "O_NONBLOCK", e))?;
        let local = socket
            .local_addr()
            .ok()
            .and_then(|a| a.as_socket())
            .ok_or_else(|| sock_err(addr, "bound address", io::Error::other("unreadable")))?;
        Ok((
            Port {
                socket,
                local,
                drops_seen: 0,
            },
            effective,
        ))
    }

    /// The bound addresses, in the order of the configured ports (ephemeral ports resolved).
    pub fn local_addrs(&self) -> impl Iterator<Item = SocketAddr> + '_ {
        self.ports.iter().map(|p| p.local)
    }

    /// SO_RCVBUF as the kernel reports it (on Linux, double what was granted).
    pub fn recv_buffer_size(&self) -> usize {
        self.recv_buffer
    }

    fn poll(&mut self, timeout_ms: i32) -> Result<(), CaptureError> {
        for p in &mut self.pollfds {
            p.revents = 0;
        }
        // SAFETY: pollfds is a live array of the length given.
        let r = unsafe {
            libc::poll(
                self.pollfds.as_mut_ptr(),
                self.pollfds.len() as libc::nfds_t,
                timeout_ms,
            )
        };
        if r < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                return Ok(());
            }
            return Err(sock_err(self.ports[0].local, "poll", e));
        }
        for (i, p) in self.pollfds.iter().enumerate() {
            if p.revents & (libc::POLLIN | libc::POLLERR) != 0 {
                self.ready |= 1 << i;
            }
        }
        Ok(())
    }

    /// Reads one datagram from port `i`: `(length, source, timestamp)`, or `None` if it
    /// has nothing queued.
    fn recv(&mut self, i: usize) -> Result<Option<(usize, SocketAddr, u64)>, CaptureError> {
        loop {
            let mut name = MaybeUninit::<libc::sockaddr_storage>::zeroed();
            let mut iov = libc::iovec {
                iov_base: self.buf.as_mut_ptr().cast(),
                iov_len: self.buf.len(),
            };
            // SAFETY: msghdr is plain data; all-zero is a valid empty value.
            let mut msg: libc::msghdr = unsafe { mem::zeroed() };
            msg.msg_name = name.as_mut_ptr().cast();
            msg.msg_namelen = mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            msg.msg_iov = &mut iov;
            msg.msg_iovlen = 1;
            msg.msg_control = self.cmsg.as_mut_ptr().cast();
            msg.msg_controllen = mem::size_of_val(&self.cmsg) as _;
            let fd = self.ports[i].socket.as_raw_fd();
            // SAFETY: every pointer in msg refers to a live buffer of the length given.
            let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
            if n < 0 {
                let e = io::Error::last_os_error();
                match e.kind() {
                    io::ErrorKind::Interrupted => continue,
                    io::ErrorKind::WouldBlock => return Ok(None),
                    _ => return Err(sock_err(self.ports[i].local, "recvmsg", e)),
                }
            }
            self.stats.frames += 1;
            // SAFETY: the kernel filled msg_control up to msg_controllen.
            let (drops, kernel_ts) = unsafe { read_cmsgs(&msg) };
            if let Some(total) = drops {
                let port = &mut self.ports[i];
                self.stats.kernel_drops += u64::from(total.wrapping_sub(port.drops_seen));
                port.drops_seen = total;
            }
            if msg.msg_flags & libc::MSG_TRUNC != 0 {
                self.stats.oversize += 1;
                continue;
            }
            // SAFETY: the kernel wrote a socket address of msg_namelen bytes.
            let src = unsafe { socket_addr(name.as_ptr()) }
                .unwrap_or(SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), 0));
            let ts = kernel_ts.unwrap_or_else(now_ns);
            return Ok(Some((n as usize, src, ts)));
        }
    }
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The drop counter and kernel timestamp among a received message's control messages.
unsafe fn read_cmsgs(msg: &libc::msghdr) -> (Option<u32>, Option<u64>) {
    let (mut drops, mut ts) = (None, None);
    #[cfg(target_os = "linux")]
    // SAFETY: the caller guarantees msg's control buffer was filled by recvmsg; CMSG_*
    // stay within msg_controllen and the data is read unaligned.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(msg);
        while !c.is_null() {
            let data = libc::CMSG_DATA(c);
            match ((*c).cmsg_level, (*c).cmsg_type) {
                (libc::SOL_SOCKET, libc::SO_RXQ_OVFL) => {
                    drops = Some(std::ptr::read_unaligned(data.cast::<u32>()))
                }
                (libc::SOL_SOCKET, libc::SCM_TIMESTAMPNS) => {
                    let t = std::ptr::read_unaligned(data.cast::<libc::timespec>());
                    ts = u64::try_from(t.tv_sec)
                        .ok()
                        .map(|s| s * 1_000_000_000 + t.tv_nsec as u64);
                }
                _ => {}
            }
            c = libc::CMSG_NXTHDR(msg, c);
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = msg;
    (drops, ts)
}

unsafe fn socket_addr(s: *const libc::sockaddr_storage) -> Option<SocketAddr> {
    // SAFETY: the caller passes a sockaddr_storage filled by the kernel; ss_family says
    // which layout it holds.
    unsafe {
        match i32::from((*s).ss_family) {
            libc::AF_INET => {
                let a = &*s.cast::<libc::sockaddr_in>();
                let ip = Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr));
                Some(SocketAddr::new(IpAddr::V4(ip), u16::from_be(a.sin_port)))
            }
            libc::AF_INET6 => {
                let a = &*s.cast::<libc::sockaddr_in6>();
                let ip = Ipv6Addr::from(a.sin6_addr.s6_addr);
                Some(SocketAddr::V6(SocketAddrV6::new(
                    ip,
                    u16::from_be(a.sin6_port),
                    a.sin6_flowinfo,
                    a.sin6_scope_id,
                )))
            }
            _ => None,
        }
    }
}

impl DatagramSource for UdpSource {
    fn next(&mut self) -> Result<Next<'_>, CaptureError> {
        let n = self.ports.len();
        let (i, len, src, ts) = loop {
            // Re-poll once every port has had a turn, so a socket that became readable while
            // another was being drained is seen within one round.
            if self.ready == 0 || self.reads_since_poll >= n {
                self.poll(if self.ready == 0 { self.timeout_ms } else { 0 })?;
                self.reads_since_poll = 0;
                if self.ready == 0 {
                    return Ok(Next::Idle);
                }
            }
            let Some(i) = (0..n)
                .map(|k| (self.cursor + k) % n)
                .find(|&i| self.ready & (1 << i) != 0)
            else {
                continue;
            };
            self.cursor = (i + 1) % n;
            self.reads_since_poll += 1;
            match self.recv(i)? {
                Some((len, src, ts)) => break (i, len, src, ts),
                None => self.ready &= !(1 << i),
            }
        };
        self.stats.datagrams += 1;
        Ok(Next::Datagram(Datagram {
            timestamp_ns: ts,
            src,
            dst: self.ports[i].local,
            payload: &self.buf[..len],
        }))
    }

    fn stats(&self) -> &SourceStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests;
