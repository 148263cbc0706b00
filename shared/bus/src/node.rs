//! One iceoryx2 node per process, and the service settings every port shares.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use exc_messages::channels::{self, Channel, ServicePrefix};
use exc_messages::{LidarPoint, Message, Name, PointCloudHeader};

use crate::pubsub::{CloudPublisher, CloudSubscriber, Publisher, Subscriber};
use crate::{BusError, WakeBoard, WakeCount, shutdown};

/// Environment variable naming the process (set by `exc launch` from the set file).
pub const PROCESS_NAME_ENV: &str = "EXC_PROCESS_NAME";

/// Most publishers on one channel (the heartbeat channel has one per process).
pub(crate) const MAX_PUBLISHERS: usize = 16;
/// How many processes may write `channel` (DESIGN §1: one writer per channel): every
/// process beats on the heartbeat channel and any tool may ask the supervisor, but each
/// other channel has exactly one writer, so that a second one is refused by iceoryx2
/// itself (a process of the same user with the set's prefix cannot forge machine states).
pub fn writers_of(channel: &str) -> usize {
    if channel == channels::HEARTBEAT.name || channel == channels::SUPERVISOR_REQUEST.name {
        MAX_PUBLISHERS
    } else {
        1
    }
}

/// Most subscribers on one channel.
pub(crate) const MAX_SUBSCRIBERS: usize = 16;
/// Most nodes attached to one service.
const MAX_NODES: usize = 32;
/// Point clouds buffered per subscriber (1.6 s at 10 Hz).
const CLOUD_BUFFER: usize = 16;

/// Subscriber buffer for a channel: one second of its nominal rate, at least 16 samples.
/// iceoryx2's default of 2 would silently overwrite under any hiccup (DESIGN §15).
pub(crate) fn buffer_for(rate_hz: f64) -> usize {
    (rate_hz.ceil() as usize).clamp(16, 2048)
}

/// What a new subscriber receives of the messages sent before it connected.
///
/// Every publisher keeps the last second of its channel (the same depth as a subscriber's
/// buffer). Control processes want only fresh data; the recorder wants that second, so a
/// channel that appears between two discoveries is logged from its first message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Replay {
    /// Only messages sent after connecting.
    None,
    /// Also the last second before connecting.
    LastSecond,
}

impl Replay {
    fn samples(self, depth: usize) -> usize {
        match self {
            Replay::None => 0,
            Replay::LastSecond => depth,
        }
    }
}

/// A process's connection to the bus.
pub struct Bus {
    node: Node<ipc::Service>,
    prefix: ServicePrefix,
    process: Name,
    /// The set's wake-up board, in a polling lockstep set ([`WakeBoard`]).
    wake: Option<Arc<WakeBoard>>,
    root: std::path::PathBuf,
    /// Wake-ups this process's publishers did not send (every reader was polling).
    wakeups_skipped: Arc<AtomicU64>,
}

impl Bus {
    /// Opens the bus for a process under the prefix from `EXC_PREFIX` (default `exc`).
    /// The process is called `default_name` unless [`PROCESS_NAME_ENV`] names it (the
    /// launcher sets it to the name in the set file). With [`crate::LOCKSTEP_POLL_ENV`]
    /// `on` it joins the set's wake-up board ([`Bus::with_wake_board`]).
    ///
    /// Installs the SIGINT/SIGTERM handler and removes what dead nodes left in shared
    /// memory.
    pub fn open(default_name: &str) -> Result<Self, BusError> {
        let name = std::env::var(PROCESS_NAME_ENV).unwrap_or_else(|_| default_name.to_owned());
        Self::with_prefix(&name, ServicePrefix::from_env()?)?
            .with_wake_board(crate::run::lockstep_polling())
    }

    /// With `on`, joins the set's wake-up board: its publishers wake only readers that
    /// may be asleep, and its polling lockstep loops take their readers off the counts
    /// while they poll. Every process of a set must agree (the launcher gives them all
    /// the same environment); call before creating ports.
    pub fn with_wake_board(mut self, on: bool) -> Result<Self, BusError> {
        self.wake = if on {
            Some(WakeBoard::open(&self.wake_board_path())?)
        } else {
            None
        };
        Ok(self)
    }

    /// Where the set's wake-up board lives (whether or not it exists).
    pub fn wake_board_path(&self) -> std::path::PathBuf {
        WakeBoard::path_in(&self.root, &self.prefix)
    }

    /// Wake-ups this process's publishers did not send so far, every reader of their
    /// message polling ([`WakeBoard`]).
    pub fn wakeups_skipped(&self) -> u64 {
        self.wakeups_skipped.load(Ordering::Relaxed)
    }

    pub(crate) fn skipped_counter(&self) -> Arc<AtomicU64> {
        self.wakeups_skipped.clone()
    }

    fn wake_count(&self, channel: &str) -> Option<WakeCount> {
        self.wake.as_ref().and_then(|board| board.count(channel))
    }

    /// Opens the bus under an explicit prefix.
    pub fn with_prefix(process: &str, prefix: ServicePrefix) -> Result<Self, BusError> {
        shutdown::install()?;
        let node_error = |detail: String| BusError::Node {
            process: process.to_owned(),
            detail,
        };
        let node_name = NodeName::new(process).map_err(|e| node_error(format!("{e:?}")))?;
        // An explicit config: iceoryx2 would otherwise search for a config file and warn
        // that it found none. Its defaults are what we want; every service setting that
        // matters is set explicitly below.
        let mut config = Config::default();
        let root = private_root()?;
        let root_text = format!("{}/", root.display());
        let path =
            iceoryx2_bb_system_types::path::Path::new(root_text.as_bytes()).map_err(|e| {
                BusError::Root {
                    path: root_text.clone(),
                    detail: format!("not a usable path: {e:?}"),
                    env: ROOT_ENV,
                }
            })?;
        config.global.set_root_path(&path);
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| node_error(format!("{e:?}")))?;
        let bus = Self {
            node,
            prefix,
            process: Name::new(process),
            wake: None,
            root,
            wakeups_skipped: Arc::default(),
        };
        harden_global_segment(&config);
        let cleaned = bus.cleanup_dead_nodes();
        if cleaned > 0 {
            tracing::info!(cleaned, "removed resources of dead iceoryx2 nodes");
        }
        Ok(bus)
    }

    /// The process name (stamped as `source` on everything this bus publishes).
    pub fn process(&self) -> Name {
        self.process
    }

    /// The service prefix.
    pub fn prefix(&self) -> &ServicePrefix {
        &self.prefix
    }

    /// The underlying iceoryx2 node.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Removes the shared-memory resources of nodes whose process died (kill -9), so a
    /// relaunch starts clean. Returns how many dead nodes were cleaned.
    pub fn cleanup_dead_nodes(&self) -> usize {
        let state = self.node.try_cleanup_dead_nodes();
        state.cleanups as usize
    }

    /// Names of the live iceoryx2 nodes on this machine, and how many dead ones remain.
    pub fn list_nodes(&self) -> Result<(Vec<String>, usize), BusError> {
        let mut alive = Vec::new();
        let mut dead = 0;
        Node::<ipc::Service>::list(self.node.config(), |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(details) = view.details() {
                        alive.push(details.name().to_string());
                    }
                }
                NodeState::Dead(_) => dead += 1,
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(|e| BusError::List {
            what: "nodes",
            detail: format!("{e:?}"),
        })?;
        Ok((alive, dead))
    }

    /// A publisher on `channel`.
    pub fn publisher<T: Message>(&self, channel: &Channel<T>) -> Result<Publisher<T>, BusError> {
        let service = self.prefix.service_name(channel.name);
        let pubsub = self.pubsub::<T>(&service, channel.rate_hz)?;
        let events = self.events(&service)?;
        let wake = self.wake_count(channel.name);
        let skipped = self.wakeups_skipped.clone();
        Publisher::create(&service, &pubsub, events, self.process, wake, skipped)
    }

    /// A subscriber on `channel`, buffering one second of its nominal rate.
    pub fn subscriber<T: Message>(&self, channel: &Channel<T>) -> Result<Subscriber<T>, BusError> {
        self.subscriber_by_name(channel.name, channel.rate_hz, Replay::None)
    }

    /// A subscriber on `channel` that first gets what was published before it connected,
    /// as `replay` says (a late or restarted process gets the current plan).
    pub fn subscriber_replayed<T: Message>(
        &self,
        channel: &Channel<T>,
        replay: Replay,
    ) -> Result<Subscriber<T>, BusError> {
        self.subscriber_by_name(channel.name, channel.rate_hz, replay)
    }

    /// A subscriber on a channel given by name and rate (for tools that discover channels).
    pub fn subscriber_by_name<T: Message>(
        &self,
        channel: &str,
        rate_hz: f64,
        replay: Replay,
    ) -> Result<Subscriber<T>, BusError> {
        let service = self.prefix.service_name(channel);
        let pubsub = self.pubsub::<T>(&service, rate_hz)?;
        let events = self.events(&service)?;
        let buffer = buffer_for(rate_hz);
        let wake = self.wake_count(channel);
        Subscriber::create(
            &service,
            &pubsub,
            &events,
            buffer,
            replay.samples(buffer),
            wake,
        )
    }

    /// The point cloud publisher, for clouds of up to [`POINT_CLOUD_CAPACITY`] points.
    pub fn cloud_publisher(&self) -> Result<CloudPublisher, BusError> {
        let service = self.prefix.service_name(channels::POINT_CLOUD_NAME);
        let pubsub = self.cloud_pubsub(&service)?;
        let events = self.events(&service)?;
        CloudPublisher::create(&service, &pubsub, &events, self.process)
    }

    /// A point cloud subscriber.
    pub fn cloud_subscriber(&self, replay: Replay) -> Result<CloudSubscriber, BusError> {
        let service = self.prefix.service_name(channels::POINT_CLOUD_NAME);
        let pubsub = self.cloud_pubsub(&service)?;
        let events = self.events(&service)?;
        CloudSubscriber::create(
            &service,
            &pubsub,
            &events,
            CLOUD_BUFFER,
            replay.samples(CLOUD_BUFFER),
        )
    }

    fn service_name(service: &str) -> Result<ServiceName, BusError> {
        ServiceName::new(service).map_err(|e| BusError::Service {
            service: service.to_owned(),
            detail: format!("{e:?}"),
        })
    }

    pub(crate) fn pubsub<T: Message>(
        &self,
        service: &str,
        rate_hz: f64,
    ) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>, BusError> {
        self.node
            .service_builder(&Self::service_name(service)?)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(buffer_for(rate_hz))
            .history_size(buffer_for(rate_hz))
            .enable_safe_overflow(true)
            .max_publishers(writers_of(
                self.prefix.channel_of(service).unwrap_or_default(),
            ))
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: service.to_owned(),
                detail: format!("{e:?} (message type {})", T::TYPE_NAME),
            })
    }

    pub(crate) fn cloud_pubsub(
        &self,
        service: &str,
    ) -> Result<
        publish_subscribe::PortFactory<ipc::Service, [LidarPoint], PointCloudHeader>,
        BusError,
    > {
        self.node
            .service_builder(&Self::service_name(service)?)
            .publish_subscribe::<[LidarPoint]>()
            .user_header::<PointCloudHeader>()
            .subscriber_max_buffer_size(CLOUD_BUFFER)
            .history_size(CLOUD_BUFFER)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: service.to_owned(),
                detail: format!("{e:?}"),
            })
    }

    /// The companion event service that wakes a channel's subscribers.
    pub(crate) fn events(
        &self,
        service: &str,
    ) -> Result<event::PortFactory<ipc::Service>, BusError> {
        self.node
            .service_builder(&Self::service_name(service)?)
            .event()
            .max_notifiers(MAX_PUBLISHERS)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: format!("{service} (event)"),
                detail: format!("{e:?}"),
            })
    }
}

/// The environment variable that chooses the directory iceoryx2 keeps a user's process
/// sets in (default `/tmp/exc-iceoryx2-<uid>/`).
pub const ROOT_ENV: &str = "EXC_IOX2_ROOT";

/// The directory iceoryx2 keeps this user's services and nodes in: created 0700 if
/// missing, else it must be a directory (not a link) owned by the user and closed to
/// everyone else. iceoryx2's shared default (`/tmp/iceoryx2/`) is whoever's created it
/// first, who could then remove the set's service entries.
fn private_root() -> Result<std::path::PathBuf, BusError> {
    use std::os::unix::fs::DirBuilderExt;
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    let path = std::env::var_os(ROOT_ENV)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(format!("/tmp/exc-iceoryx2-{uid}")));
    let refuse = |detail: String| BusError::Root {
        path: path.display().to_string(),
        detail,
        env: ROOT_ENV,
    };
    if !path.is_absolute() {
        return Err(refuse("must be an absolute path".into()));
    }
    match std::fs::symlink_metadata(&path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::DirBuilder::new()
                .mode(0o700)
                .create(&path)
                .or_else(|e| {
                    // Another process of this user may have created it just now.
                    if e.kind() == std::io::ErrorKind::AlreadyExists {
                        Ok(())
                    } else {
                        Err(e)
                    }
                })
                .map_err(|e| refuse(format!("cannot create it: {e}")))?;
            check_root(
                &std::fs::symlink_metadata(&path).map_err(|e| refuse(e.to_string()))?,
                uid,
            )
            .map_err(refuse)?;
        }
        Err(e) => return Err(refuse(e.to_string())),
        Ok(meta) => check_root(&meta, uid).map_err(refuse)?,
    }
    Ok(path)
}

/// A root directory is usable if it is a real directory of `uid` that only `uid` can
/// enter or change.
fn check_root(meta: &std::fs::Metadata, uid: u32) -> Result<(), String> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    if !meta.file_type().is_dir() {
        return Err("is not a directory (a link or a file is refused)".into());
    }
    if meta.uid() != uid {
        return Err(format!(
            "belongs to uid {}, not to you (uid {uid})",
            meta.uid()
        ));
    }
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(format!(
            "has mode {mode:04o}: others could change the set's services (must be 0700)"
        ));
    }
    Ok(())
}

/// iceoryx2 keeps one 16-byte node counter in a world-writable segment so that nodes of
/// different users get distinct ids. Everything else it creates is owner-only; we make the
/// counter owner-only too, so that nothing of a process set is writable by another user.
fn harden_global_segment(config: &Config) {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let prefix = config.global.prefix.to_string();
    let suffix = config.global.node.global_mgmt_suffix.to_string();
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return;
    };
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if !(name.starts_with(&prefix) && name.ends_with(&suffix)) {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        if meta.uid() == uid && meta.permissions().mode() & 0o077 != 0 {
            let _ = std::fs::set_permissions(entry.path(), std::fs::Permissions::from_mode(0o600));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_root_that_others_can_change_or_that_is_not_ours_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        // SAFETY: geteuid has no preconditions and cannot fail.
        let uid = unsafe { libc::geteuid() };
        let root = dir.path().join("root");
        std::fs::create_dir(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o755)).unwrap();
        let meta = std::fs::symlink_metadata(&root).unwrap();
        assert!(check_root(&meta, uid).unwrap_err().contains("mode 0755"));
        assert!(
            check_root(&meta, uid + 1)
                .unwrap_err()
                .contains("belongs to uid")
        );
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).unwrap();
        check_root(&std::fs::symlink_metadata(&root).unwrap(), uid).unwrap();
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(&root, &link).unwrap();
        let meta = std::fs::symlink_metadata(&link).unwrap();
        assert!(
            check_root(&meta, uid)
                .unwrap_err()
                .contains("not a directory")
        );
    }

    #[test]
    fn buffers_hold_a_second_within_bounds() {
        assert_eq!(buffer_for(1000.0), 1000);
        assert_eq!(buffer_for(1.0), 16);
        assert_eq!(buffer_for(1e6), 2048);
    }

    /// Points are capped so one cloud sample stays well under a megabyte.
    #[test]
    fn cloud_capacity_is_bounded() {
        assert!(exc_messages::POINT_CLOUD_CAPACITY * std::mem::size_of::<LidarPoint>() <= 1 << 20);
    }
}
