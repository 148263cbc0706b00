use exc_messages::channels::PrefixError;

/// What went wrong in the IPC layer, with the service or process it concerns.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The service prefix is not usable.
    #[error(transparent)]
    Prefix(#[from] PrefixError),
    /// The directory iceoryx2 keeps the set's services in is not private to the user.
    #[error("iceoryx2 root {path}: {detail} (set {env} to a directory of your own)")]
    Root {
        /// The directory.
        path: String,
        /// What is wrong with it.
        detail: String,
        /// The variable that chooses it.
        env: &'static str,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node {process:?}: {detail}")]
    Node {
        /// Process (node) name.
        process: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// A service could not be opened or created (often: a peer built from another version
    /// of the message contract).
    #[error("cannot open service {service:?}: {detail}")]
    Service {
        /// Full service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create {port} on {service:?}: {detail}")]
    Port {
        /// Which kind of port.
        port: &'static str,
        /// Full service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Sending failed.
    #[error("cannot send on {service:?}: {detail}")]
    Send {
        /// Full service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Receiving failed.
    #[error("cannot receive on {service:?}: {detail}")]
    Receive {
        /// Full service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The point cloud has more points than the channel's capacity.
    #[error("point cloud of {points} points exceeds the capacity of {capacity}")]
    CloudTooLarge {
        /// Points offered.
        points: usize,
        /// Capacity of the slice.
        capacity: usize,
    },
    /// The WaitSet failed.
    #[error("process loop: {0}")]
    Loop(String),
    /// Listing services or nodes failed.
    #[error("cannot list {what}: {detail}")]
    List {
        /// Services or nodes.
        what: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The real-time scheduling setting cannot be used.
    #[error("{0}")]
    Scheduling(String),
    /// A setting given to the bus is wrong (named in the message).
    #[error("{0}")]
    Setting(String),
    /// The wake-up board of a polling lockstep set cannot be opened.
    #[error("wake-up board {path}: {detail}")]
    WakeBoard {
        /// Its file.
        path: String,
        /// Why.
        detail: String,
    },
    /// The signal handler could not be installed.
    #[error("cannot install the SIGINT/SIGTERM handler: {0}")]
    Signal(String),
}
