//! Publishing to local programs over iceoryx2 shared memory.
//!
//! Per sensor: `livehps/<sensor>/humans` (one [`HumanFrame`] per scan), `livehps/<sensor>/points`
//! (optional slices of [`TrackPoint`]), `livehps/<sensor>/stats` ([`Stats`], about once a
//! second), and the event service `livehps/<sensor>/events` that wakes waiting subscribers.
//!
//! A slow or dead subscriber must never stall the daemon: services overflow safely (the oldest
//! sample is replaced), publishers discard rather than wait, buffers are bounded. The daemon
//! owns SIGINT/SIGTERM, so iceoryx2's own signal handling is disabled.

pub mod json;
pub mod types;

pub use types::{HumanFrame, LAYOUT_VERSION, MAX_PERSONS, Person, Stats, TrackPoint};

use iceoryx2::node::NodeView;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::prelude::*;

/// Event ids on the `events` service.
pub const EVENT_HUMANS: usize = 1;
pub const EVENT_POINTS: usize = 2;
pub const EVENT_STATS: usize = 3;

/// Samples a subscriber may hold unread before the oldest is overwritten.
pub const SUBSCRIBER_BUFFER: usize = 8;
/// Largest slice of points published per scan.
pub const MAX_POINTS: usize = 1 << 16;

#[derive(Debug, thiserror::Error)]
#[error("iceoryx2 service {service}: {detail}")]
pub struct IpcError {
    pub service: String,
    pub detail: String,
}

fn err(service: &str, e: impl core::fmt::Debug) -> IpcError {
    IpcError {
        service: service.to_string(),
        detail: format!("{e:?}"),
    }
}

/// The four service names of one sensor.
#[derive(Debug, Clone)]
pub struct ServiceNames {
    pub humans: String,
    pub points: String,
    pub stats: String,
    pub events: String,
}

impl ServiceNames {
    pub fn for_sensor(sensor: &str) -> ServiceNames {
        ServiceNames {
            humans: format!("livehps/{sensor}/humans"),
            points: format!("livehps/{sensor}/points"),
            stats: format!("livehps/{sensor}/stats"),
            events: format!("livehps/{sensor}/events"),
        }
    }
}

/// Keeps iceoryx2 quiet about the absent config file and lets our log carry errors.
fn quiet_iceoryx2() {
    set_log_level(LogLevel::Error);
}

/// A node of ours. iceoryx2 removes dead nodes silently whenever any node is created or
/// dropped; ours leave that to the publisher, which does it when it starts and logs what it removed
/// ([`HumanPublisher::new`]), so that an operator learns that a participant was killed.
pub fn node() -> Result<Node<ipc::Service>, IpcError> {
    quiet_iceoryx2();
    let mut config = iceoryx2::config::Config::global_config().clone();
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err("(node)", e))
}

/// Removes the resources of every dead node (a participant killed without cleaning up) and
/// logs each one; returns how many were removed.
fn remove_dead_nodes(config: &iceoryx2::config::Config) -> u64 {
    let mut removed = 0;
    let listed = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(dead) = state {
            let who = dead.details().as_ref().map_or_else(
                || "unknown process".to_string(),
                |d| format!("{}", d.executable()),
            );
            let id = format!("{:?}", dead.id());
            match dead.blocking_remove_stale_resources(core::time::Duration::from_millis(200)) {
                Ok(()) => {
                    removed += 1;
                    tracing::warn!(
                        "removed the shared-memory resources of a dead iceoryx2 node ({who}, {id}): a participant killed without cleaning up"
                    );
                }
                Err(e) => {
                    tracing::warn!("could not remove the dead iceoryx2 node ({who}, {id}): {e:?}")
                }
            }
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::warn!("could not list iceoryx2 nodes to remove dead ones: {e:?}");
    }
    removed
}

fn service_name(s: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(s).map_err(|e| err(s, e))
}

/// Opens or creates a publish-subscribe service with the daemon's quality of service.
macro_rules! pubsub {
    ($node:expr, $name:expr, $t:ty) => {
        $node
            .service_builder(&service_name($name)?)
            .publish_subscribe::<$t>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .history_size(1)
            .max_subscribers(16)
            .max_publishers(2)
            .open_or_create()
            .map_err(|e| err($name, e))
    };
}

/// The daemon's side: publishes frames, points and stats, and wakes subscribers.
pub struct HumanPublisher {
    _node: Node<ipc::Service>,
    humans: iceoryx2::port::publisher::Publisher<ipc::Service, HumanFrame, ()>,
    points: Option<iceoryx2::port::publisher::Publisher<ipc::Service, [TrackPoint], ()>>,
    stats: iceoryx2::port::publisher::Publisher<ipc::Service, Stats, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    pub names: ServiceNames,
    /// Publications that failed (counted, never fatal).
    pub failures: u64,
    /// Dead iceoryx2 nodes (participants killed without cleaning up) whose resources were
    /// removed when this publisher started.
    pub dead_nodes_removed: u64,
}

impl HumanPublisher {
    /// Creates (or joins) the services of `sensor`. `with_points` adds the points service.
    pub fn new(sensor: &str, with_points: bool) -> Result<HumanPublisher, IpcError> {
        let names = ServiceNames::for_sensor(sensor);
        let node = node()?;
        // A consumer (or an earlier daemon) killed by SIGKILL leaves its node's files and its
        // ports in the services behind; enough of them would use up the subscriber slots.
        // The publisher starting is the moment to remove them (iceoryx2's dead-node cleanup),
        // and the log says how many there were.
        let removed = remove_dead_nodes(node.config());
        let humans = pubsub!(node, &names.humans, HumanFrame)?
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .max_loaned_samples(2)
            .create()
            .map_err(|e| err(&names.humans, e))?;
        let points = if with_points {
            Some(
                pubsub!(node, &names.points, [TrackPoint])?
                    .publisher_builder()
                    .initial_max_slice_len(MAX_POINTS)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
                    .map_err(|e| err(&names.points, e))?,
            )
        } else {
            None
        };
        let stats = pubsub!(node, &names.stats, Stats)?
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| err(&names.stats, e))?;
        let notifier = node
            .service_builder(&service_name(&names.events)?)
            .event()
            .open_or_create()
            .map_err(|e| err(&names.events, e))?
            .notifier_builder()
            .create()
            .map_err(|e| err(&names.events, e))?;
        Ok(HumanPublisher {
            _node: node,
            humans,
            points,
            stats,
            notifier,
            names,
            failures: 0,
            dead_nodes_removed: removed,
        })
    }

    fn wake(&mut self, id: usize) {
        if self
            .notifier
            .notify_with_custom_event_id(EventId::new(id))
            .is_err()
        {
            self.failures += 1;
        }
    }

    /// After a send: wakes the subscribers of `event`, or counts the failure.
    fn sent(&mut self, ok: bool, event: usize) -> bool {
        if ok {
            self.wake(event);
        } else {
            self.failures += 1;
        }
        ok
    }

    /// Publishes one frame (copied once into shared memory) and wakes subscribers.
    pub fn publish_humans(&mut self, frame: &HumanFrame) -> bool {
        let ok = match self.humans.loan_uninit() {
            Ok(s) => s.write_payload(*frame).send().is_ok(),
            Err(_) => false,
        };
        self.sent(ok, EVENT_HUMANS)
    }

    /// Publishes a scan's foreground points (at most [`MAX_POINTS`]).
    pub fn publish_points(&mut self, points: &[TrackPoint]) -> bool {
        let Some(p) = self.points.as_ref() else {
            return false;
        };
        let n = points.len().min(MAX_POINTS);
        let ok = match p.loan_slice_uninit(n) {
            Ok(s) => s.write_from_slice(&points[..n]).send().is_ok(),
            Err(_) => false,
        };
        self.sent(ok, EVENT_POINTS)
    }

    pub fn publish_stats(&mut self, stats: &Stats) -> bool {
        let ok = match self.stats.loan_uninit() {
            Ok(s) => s.write_payload(*stats).send().is_ok(),
            Err(_) => false,
        };
        self.sent(ok, EVENT_STATS)
    }
}

/// A consumer of one sensor's humans (and stats): what `livehps echo` uses.
pub struct HumanSubscriber {
    _node: Node<ipc::Service>,
    humans: iceoryx2::port::subscriber::Subscriber<ipc::Service, HumanFrame, ()>,
    stats: iceoryx2::port::subscriber::Subscriber<ipc::Service, Stats, ()>,
    points: Option<iceoryx2::port::subscriber::Subscriber<ipc::Service, [TrackPoint], ()>>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
}

impl HumanSubscriber {
    pub fn new(sensor: &str) -> Result<HumanSubscriber, IpcError> {
        let names = ServiceNames::for_sensor(sensor);
        let node = node()?;
        let humans = pubsub!(node, &names.humans, HumanFrame)?
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| err(&names.humans, e))?;
        let stats = pubsub!(node, &names.stats, Stats)?
            .subscriber_builder()
            .create()
            .map_err(|e| err(&names.stats, e))?;
        let listener = node
            .service_builder(&service_name(&names.events)?)
            .event()
            .open_or_create()
            .map_err(|e| err(&names.events, e))?
            .listener_builder()
            .create()
            .map_err(|e| err(&names.events, e))?;
        Ok(HumanSubscriber {
            _node: node,
            humans,
            stats,
            points: None,
            listener,
        })
    }

    /// Also subscribes to the points service (the daemon publishes it with `ipc.points`).
    pub fn with_points(sensor: &str) -> Result<HumanSubscriber, IpcError> {
        let mut s = HumanSubscriber::new(sensor)?;
        let name = ServiceNames::for_sensor(sensor).points;
        let points = pubsub!(s._node, &name, [TrackPoint])?
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| err(&name, e))?;
        s.points = Some(points);
        Ok(s)
    }

    /// Hands every pending points slice to `on_points` (none without `with_points`); call
    /// after `wait`, which the same events wake.
    pub fn take_points(&self, mut on_points: impl FnMut(&[TrackPoint])) -> Result<(), IpcError> {
        let Some(p) = self.points.as_ref() else {
            return Ok(());
        };
        loop {
            match p.receive() {
                Ok(Some(s)) => on_points(s.payload()),
                Ok(None) => return Ok(()),
                Err(e) => return Err(err("points", e)),
            }
        }
    }

    /// Waits up to `timeout` for an event (zero: does not wait), then hands every pending
    /// frame to `on_frame` and stats to `on_stats`.
    pub fn wait(
        &self,
        timeout: core::time::Duration,
        mut on_frame: impl FnMut(&HumanFrame),
        mut on_stats: impl FnMut(&Stats),
    ) -> Result<(), IpcError> {
        // timed_wait collects every pending activation, so none is left to wake us again. A
        // zero timeout polls: iceoryx2's timed wait with zero would block until an event.
        let waited = if timeout.is_zero() {
            self.listener.try_wait(|_| {})
        } else {
            self.listener.timed_wait(|_| {}, timeout)
        };
        if let Err(e) = waited {
            return Err(err("events", e));
        }
        loop {
            match self.humans.receive() {
                Ok(Some(s)) => on_frame(s.payload()),
                Ok(None) => break,
                Err(e) => return Err(err("humans", e)),
            }
        }
        loop {
            match self.stats.receive() {
                Ok(Some(s)) => on_stats(s.payload()),
                Ok(None) => break,
                Err(e) => return Err(err("stats", e)),
            }
        }
        Ok(())
    }
}
