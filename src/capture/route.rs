//! Which sensor, and which of its streams, a datagram belongs to.
//!
//! Each sensor listens on a lidar port and an IMU port. Several sensors may share ports (one
//! pcap of a multi-sensor rig, or one daemon socket): they are told apart by source address,
//! either configured or learned from the first packet whose header serial number matches a
//! sensor's metadata. Datagrams that match no sensor are foreign: counted, never decoded.

use super::Datagram;
use std::net::IpAddr;

pub const MAX_SENSORS: usize = 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    Lidar,
    Imu,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Route {
    pub sensor: usize,
    pub stream: Stream,
}

/// How to recognise one sensor's datagrams.
#[derive(Debug, Clone)]
pub struct SensorEndpoint {
    pub lidar_port: u16,
    pub imu_port: u16,
    /// The sensor's address, when known; learned from serials otherwise.
    pub addr: Option<IpAddr>,
    /// The serial number in the metadata (0 when unknown or legacy).
    pub serial: u64,
    /// Reads the serial number out of a lidar packet header (None for legacy packets).
    pub serial_field: Option<(usize, usize)>,
}

#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct RouteStats {
    /// Datagrams on no sensor's port, or from an address no sensor owns.
    pub foreign: u64,
    /// Datagrams on a port shared by several sensors that could not be attributed.
    pub ambiguous: u64,
}

pub struct SensorRouter {
    endpoints: heapless::Vec<SensorEndpoint, MAX_SENSORS>,
    pub stats: RouteStats,
}

impl SensorRouter {
    pub fn new() -> SensorRouter {
        SensorRouter {
            endpoints: heapless::Vec::new(),
            stats: RouteStats::default(),
        }
    }

    /// Adds a sensor; returns its index, or None when MAX_SENSORS are registered.
    pub fn add(&mut self, e: SensorEndpoint) -> Option<usize> {
        self.endpoints.push(e).ok()?;
        Some(self.endpoints.len() - 1)
    }

    pub fn endpoint(&self, i: usize) -> Option<&SensorEndpoint> {
        self.endpoints.get(i)
    }

    /// Decides a datagram's sensor and stream, or None (counted) when it is foreign.
    pub fn route(&mut self, d: &Datagram<'_>) -> Option<Route> {
        let (port, src) = (d.dst.port(), d.src.ip());
        let stream_of = |e: &SensorEndpoint| {
            if port == e.lidar_port {
                Some(Stream::Lidar)
            } else if port == e.imu_port {
                Some(Stream::Imu)
            } else {
                None
            }
        };
        let mut unbound: Option<Route> = None;
        let mut n_unbound = 0;
        let mut port_shared_with_bound = false;
        for (i, e) in self.endpoints.iter().enumerate() {
            let Some(stream) = stream_of(e) else { continue };
            match e.addr {
                Some(a) if a == src => return Some(Route { sensor: i, stream }),
                Some(_) => port_shared_with_bound = true,
                None => {
                    n_unbound += 1;
                    unbound = Some(Route { sensor: i, stream });
                }
            }
        }
        match (n_unbound, port_shared_with_bound) {
            (0, _) => {
                self.stats.foreign += 1;
                None
            }
            // The port belongs to one sensor alone: no need to know its address.
            (1, false) => unbound,
            // Shared port: only a serial number in the header can say whose this is.
            _ => self.learn(d),
        }
    }

    /// Binds the datagram's source to the sensor whose serial its lidar header carries.
    fn learn(&mut self, d: &Datagram<'_>) -> Option<Route> {
        let port = d.dst.port();
        for i in 0..self.endpoints.len() {
            let e = &self.endpoints[i];
            if e.addr.is_some() || port != e.lidar_port || e.serial == 0 {
                continue;
            }
            let Some((off, n)) = e.serial_field else {
                continue;
            };
            if d.payload.len() < off + n {
                continue;
            }
            let mut sn = 0u64;
            for k in (0..n).rev() {
                sn = (sn << 8) | d.payload[off + k] as u64;
            }
            if sn == e.serial {
                self.endpoints[i].addr = Some(d.src.ip());
                return Some(Route {
                    sensor: i,
                    stream: Stream::Lidar,
                });
            }
        }
        // Only lidar headers carry serials. An IMU datagram (or a legacy one) on a shared port
        // is attributable once its source is bound; until then it is ambiguous.
        self.stats.ambiguous += 1;
        None
    }
}

impl Default for SensorRouter {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::SocketAddr;

    fn dg<'a>(src: &str, port: u16, payload: &'a [u8]) -> Datagram<'a> {
        Datagram {
            timestamp_ns: 0,
            src: src.parse::<SocketAddr>().unwrap(),
            dst: SocketAddr::from(([127, 0, 0, 1], port)),
            payload,
        }
    }

    fn ep(serial: u64) -> SensorEndpoint {
        SensorEndpoint {
            lidar_port: 7502,
            imu_port: 7503,
            addr: None,
            serial,
            serial_field: Some((7, 5)),
        }
    }

    fn header_with_serial(sn: u64) -> Vec<u8> {
        let mut b = vec![0u8; 64];
        b[0] = 1;
        for k in 0..5 {
            b[7 + k] = (sn >> (8 * k)) as u8;
        }
        b
    }

    #[test]
    fn one_sensor_takes_everything_on_its_ports() {
        let mut r = SensorRouter::new();
        r.add(ep(0));
        assert_eq!(
            r.route(&dg("10.0.0.5:1000", 7502, b"x")),
            Some(Route {
                sensor: 0,
                stream: Stream::Lidar
            })
        );
        assert_eq!(
            r.route(&dg("10.0.0.5:1000", 7503, b"x")),
            Some(Route {
                sensor: 0,
                stream: Stream::Imu
            })
        );
        assert_eq!(r.route(&dg("10.0.0.5:1000", 9999, b"x")), None);
        assert_eq!(r.stats.foreign, 1);
    }

    #[test]
    fn two_sensors_on_one_port_are_told_apart_by_serial_then_address() {
        let mut r = SensorRouter::new();
        r.add(ep(111));
        r.add(ep(222));
        let a = header_with_serial(222);
        let b = header_with_serial(111);
        assert_eq!(
            r.route(&dg("10.0.0.2:1", 7502, &a)).map(|x| x.sensor),
            Some(1)
        );
        assert_eq!(
            r.route(&dg("10.0.0.1:1", 7502, &b)).map(|x| x.sensor),
            Some(0)
        );
        // Bound now: IMU datagrams follow their source address.
        assert_eq!(
            r.route(&dg("10.0.0.2:1", 7503, b"imu")),
            Some(Route {
                sensor: 1,
                stream: Stream::Imu
            })
        );
        assert_eq!(
            r.route(&dg("10.0.0.1:1", 7503, b"imu")),
            Some(Route {
                sensor: 0,
                stream: Stream::Imu
            })
        );
        // A third source on the shared port is foreign.
        assert_eq!(r.route(&dg("10.0.0.9:1", 7502, &a)), None);
    }
}
