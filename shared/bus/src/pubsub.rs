//! Typed ports over iceoryx2 publish-subscribe, each paired with an event port so that a
//! subscriber's process can sleep in a WaitSet until data arrives.

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use exc_messages::{Header, LidarPoint, Message, Name, POINT_CLOUD_CAPACITY, PointCloudHeader};

use crate::{BusError, WakeCount};

/// A polled reader consumes the wake-ups still sent to it once every this many receives.
const POLLED_CLEAR_EVERY: u32 = 64;

fn port_error(port: &'static str, service: &str, error: impl std::fmt::Debug) -> BusError {
    let mut detail = format!("{error:?}");
    if detail.contains("ExceedsMaxSupportedPublishers") {
        detail = format!(
            "{detail}: the channel already has its writer (one writer per channel; is another \
             process of this set, or another set with the same prefix, running?)"
        );
    }
    BusError::Port {
        port,
        service: service.to_owned(),
        detail,
    }
}

/// Counts messages lost between publisher and reader: a jump in a source's `seq`.
///
/// A `seq` that goes backwards means the publisher restarted; counting starts over for it.
#[derive(Debug, Default, Clone)]
pub struct SeqTracker {
    last: Vec<(Name, u64)>,
    lost: u64,
    received: u64,
}

impl SeqTracker {
    /// Notes one received header; returns how many messages of its source were skipped.
    pub fn observe(&mut self, header: &Header) -> u64 {
        self.received += 1;
        let gap = match self.last.iter_mut().find(|(s, _)| *s == header.source) {
            Some((_, last)) => {
                let gap = if header.seq > *last {
                    header.seq - *last - 1
                } else {
                    0
                };
                *last = header.seq;
                gap
            }
            None => {
                self.last.push((header.source, header.seq));
                0
            }
        };
        self.lost += gap;
        gap
    }

    /// Messages lost so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Messages received so far.
    pub fn received(&self) -> u64 {
        self.received
    }
}

/// Publishes messages of one channel, stamping `seq`, `stamp_ns` and `source`.
pub struct Publisher<T: Message> {
    port: IoxPublisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: String,
    source: Name,
    next_seq: u64,
    /// The channel's count of polling readers, in a polling lockstep set
    /// ([`crate::WakeBoard`]), with the event service that counts its listeners.
    wake: Option<(WakeCount, event::PortFactory<ipc::Service>)>,
    /// Wake-ups not sent, counted for the whole bus ([`crate::Bus::wakeups_skipped`]).
    skipped: Arc<AtomicU64>,
}

impl<T: Message> Publisher<T> {
    pub(crate) fn create(
        service: &str,
        pubsub: &publish_subscribe::PortFactory<ipc::Service, T, ()>,
        events: event::PortFactory<ipc::Service>,
        source: Name,
        wake: Option<WakeCount>,
        skipped: Arc<AtomicU64>,
    ) -> Result<Self, BusError> {
        let port = pubsub
            .publisher_builder()
            .create()
            .map_err(|e| port_error("publisher", service, e))?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| port_error("notifier", service, e))?;
        Ok(Self {
            port,
            notifier,
            service: service.to_owned(),
            source,
            next_seq: 0,
            wake: wake.map(|count| (count, events)),
            skipped,
        })
    }

    /// Publishes `message` if there is one.
    pub fn publish_some(&mut self, message: Option<T>, stamp_ns: u64) -> Result<(), BusError> {
        if let Some(message) = message {
            self.publish(message, stamp_ns)?;
        }
        Ok(())
    }

    /// Sends `message` stamped with `stamp_ns` and wakes the subscribers (in a polling
    /// lockstep set, only if one may be asleep). Returns its `seq`.
    pub fn publish(&mut self, mut message: T, stamp_ns: u64) -> Result<u64, BusError> {
        let seq = self.next_seq;
        *message.header_mut() = Header {
            seq,
            stamp_ns,
            source: self.source,
        };
        let send_error = |detail: String| BusError::Send {
            service: self.service.clone(),
            detail,
        };
        let sample = self
            .port
            .loan_uninit()
            .map_err(|e| send_error(format!("{e:?}")))?;
        sample
            .write_payload(message)
            .send()
            .map_err(|e| send_error(format!("{e:?}")))?;
        let wanted = self.wake.as_ref().is_none_or(|(count, events)| {
            count.wanted(|| events.dynamic_config().number_of_listeners())
        });
        if wanted {
            self.notifier
                .notify()
                .map_err(|e| send_error(format!("notify: {e:?}")))?;
        } else {
            self.skipped.fetch_add(1, Ordering::Relaxed);
        }
        self.next_seq += 1;
        Ok(seq)
    }

    /// The full service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Messages sent so far.
    pub fn sent(&self) -> u64 {
        self.next_seq
    }
}

thread_local! {
    /// The [`crate::ProcessLoop`] callback running on this thread (0: none): within one
    /// callback a subscriber's wake-ups are consumed before every other receive.
    static TURN: Cell<u64> = const { Cell::new(0) };
    /// The number the next turn gets.
    static NEXT_TURN: Cell<u64> = const { Cell::new(1) };
}

/// Runs `f` as one turn of a loop: receives within it consume their subscriber's pending
/// wake-ups only every other time. (Leaving a wake-up pending is always safe — the loop
/// wakes once more and finds nothing new — and a `while let Some(m) = s.receive()` loop
/// no longer asks the kernel again, for nothing, before the receive that ends it.)
pub(crate) fn in_turn<R>(f: impl FnOnce() -> R) -> R {
    let turn = NEXT_TURN.replace(NEXT_TURN.get() + 1);
    let outer = TURN.replace(turn);
    let result = f();
    TURN.set(outer);
    result
}

/// What every subscriber holds: the data port, the wake-up port, and the loss count.
struct Inbox<P: IceoryxSend + std::fmt::Debug + ?Sized + 'static, H: ZeroCopySend + std::fmt::Debug>
{
    port: IoxSubscriber<ipc::Service, P, H>,
    listener: Listener<ipc::Service>,
    service: String,
    tracker: RefCell<SeqTracker>,
    /// Wake-ups are left for the WaitSet while set ([`Probe::defer_wakeups`]).
    wakeups_deferred: Cell<bool>,
    /// The turn ([`in_turn`]) whose wake-ups were consumed last, and whether the next
    /// receive in it may leave them.
    cleared_in_turn: Cell<u64>,
    may_skip: Cell<bool>,
    /// The channel's count of polling readers, in a polling lockstep set; this reader is
    /// on it while its loop polls its queue ([`Probe::poll_queue`]).
    wake: Option<WakeCount>,
    polled: Cell<bool>,
    /// Receives while polled since wake-ups were last consumed.
    polled_receives: Cell<u32>,
}

impl<P: IceoryxSend + std::fmt::Debug + ?Sized + 'static, H: ZeroCopySend + std::fmt::Debug>
    Inbox<P, H>
{
    fn create(
        service: &str,
        pubsub: &publish_subscribe::PortFactory<ipc::Service, P, H>,
        events: &event::PortFactory<ipc::Service>,
        buffer: usize,
        history: usize,
        wake: Option<WakeCount>,
    ) -> Result<Self, BusError> {
        let port = pubsub
            .subscriber_builder()
            .buffer_size(buffer)
            .history_request(history)
            .create()
            .map_err(|e| port_error("subscriber", service, e))?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| port_error("listener", service, e))?;
        Ok(Self {
            port,
            listener,
            service: service.to_owned(),
            tracker: RefCell::new(SeqTracker::default()),
            wakeups_deferred: Cell::new(false),
            cleared_in_turn: Cell::new(0),
            may_skip: Cell::new(false),
            wake,
            polled: Cell::new(false),
            polled_receives: Cell::new(0),
        })
    }

    /// Consumes pending wake-ups. Called before receiving: a wake-up that arrives after
    /// this point belongs to data the receive may not see, and will wake the loop again.
    /// Not while deferred: the loop found the data by looking, and the wake-up is left
    /// for the WaitSet (which then wakes once more and finds nothing new).
    /// Within a loop's turn ([`in_turn`]) every other receive leaves them: the one that
    /// ends a drain asks the kernel for nothing, and a drain that never ends (its input
    /// faster than its work) still consumes them, so they cannot pile up.
    fn clear_wakeups(&self) {
        if self.wakeups_deferred.get() {
            return;
        }
        // Polled (on its channel's count of polling readers), it is sent wake-ups only
        // while another listener of the channel may sleep: those it takes now and then
        // (its loop takes one the WaitSet reports at once, `Probe::consume_wakeups`).
        if self.polled.get() {
            let n = self.polled_receives.get().wrapping_add(1);
            self.polled_receives.set(n);
            if !n.is_multiple_of(POLLED_CLEAR_EVERY) {
                return;
            }
        }
        let turn = TURN.get();
        if turn != 0 && self.cleared_in_turn.replace(turn) == turn && self.may_skip.replace(false) {
            return;
        }
        self.may_skip.set(true);
        let _ = self.listener.try_wait(|_| {});
    }

    fn receive_error(&self, error: impl std::fmt::Debug) -> BusError {
        BusError::Receive {
            service: self.service.clone(),
            detail: format!("{error:?}"),
        }
    }
}

/// Receives messages of one channel. Each message is copied out of shared memory (they
/// are small and `Copy`), so no sample is held across a step.
pub struct Subscriber<T: Message> {
    inbox: Rc<Inbox<T, ()>>,
}

impl<T: Message> Subscriber<T> {
    pub(crate) fn create(
        service: &str,
        pubsub: &publish_subscribe::PortFactory<ipc::Service, T, ()>,
        events: &event::PortFactory<ipc::Service>,
        buffer: usize,
        history: usize,
        wake: Option<WakeCount>,
    ) -> Result<Self, BusError> {
        Ok(Self {
            inbox: Rc::new(Inbox::create(
                service, pubsub, events, buffer, history, wake,
            )?),
        })
    }

    /// The next message, if one is waiting.
    pub fn receive(&self) -> Result<Option<T>, BusError> {
        self.inbox.clear_wakeups();
        self.poll()
    }

    /// The next message, without consuming wake-ups: for busy-polling loops only (which
    /// never sleep on the listener, so its wake-ups need not be cleared). One syscall
    /// cheaper than [`Subscriber::receive`].
    pub fn poll(&self) -> Result<Option<T>, BusError> {
        let inbox = &self.inbox;
        let sample = inbox.port.receive().map_err(|e| inbox.receive_error(e))?;
        Ok(sample.map(|sample| {
            let message = *sample.payload();
            inbox.tracker.borrow_mut().observe(message.header());
            message
        }))
    }

    /// Drains the queue and returns the newest message, if any arrived.
    pub fn latest(&self) -> Result<Option<T>, BusError> {
        let mut newest = None;
        self.drain(|message| newest = Some(message))?;
        Ok(newest)
    }

    /// Hands every waiting message to `f`; returns how many there were. Wake-ups are
    /// consumed once, before the first (one syscall per drain, not per message).
    pub fn drain(&self, mut f: impl FnMut(T)) -> Result<u64, BusError> {
        self.inbox.clear_wakeups();
        let mut n = 0;
        while let Some(message) = self.poll()? {
            f(message);
            n += 1;
        }
        Ok(n)
    }

    /// [`Subscriber::receive`] if `every` (lockstep: every step is answered), else
    /// [`Subscriber::latest`] (realtime: a backlog is past; only its newest counts).
    pub fn take(&self, every: bool) -> Result<Option<T>, BusError> {
        if every { self.receive() } else { self.latest() }
    }

    /// Messages lost to overflow or publisher gaps, counted from `seq`.
    pub fn lost(&self) -> u64 {
        self.inbox.tracker.borrow().lost()
    }

    /// Messages received so far.
    pub fn received(&self) -> u64 {
        self.inbox.tracker.borrow().received()
    }

    /// The full service name.
    pub fn service(&self) -> &str {
        &self.inbox.service
    }

    /// The wake-up port, for [`crate::ProcessLoop::on_data`].
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.inbox.listener
    }

    /// A look at the queue for a polling loop (the predictive wait, lockstep polling),
    /// sharing the port.
    pub(crate) fn probe(&self) -> Rc<dyn Probe> {
        self.inbox.clone()
    }
}

/// What a polling loop looks at: the data queue itself in shared memory, which a sample
/// reaches before its wake-up is sent (no syscall to look, none to be woken).
pub(crate) trait Probe {
    /// Data is waiting.
    fn has_data(&self) -> bool;
    /// While `on`, receiving leaves the wake-ups for the WaitSet.
    fn defer_wakeups(&self, on: bool);
    /// `on`: the loop looks at the queue itself and needs no wake-ups (the reader is on
    /// its channel's count of polling readers); `off`: it may block, and is woken again.
    /// A no-op outside a polling lockstep set ([`crate::WakeBoard`]).
    fn poll_queue(&self, on: bool);
    /// Takes the wake-ups waiting (a polling loop woken by the WaitSet: left pending,
    /// they would be reported again at each of its looks at the WaitSet).
    fn consume_wakeups(&self);
}

impl<T: Message> Probe for Inbox<T, ()> {
    fn has_data(&self) -> bool {
        self.port.has_samples().unwrap_or(false)
    }

    fn defer_wakeups(&self, on: bool) {
        self.wakeups_deferred.set(on);
    }

    fn consume_wakeups(&self) {
        self.polled_receives.set(0);
        let _ = self.listener.try_wait(|_| {});
    }

    fn poll_queue(&self, on: bool) {
        let Some(wake) = &self.wake else { return };
        if self.polled.replace(on) == on {
            return;
        }
        if on { wake.polling() } else { wake.sleeping() }
    }
}

impl<P: IceoryxSend + std::fmt::Debug + ?Sized + 'static, H: ZeroCopySend + std::fmt::Debug> Drop
    for Inbox<P, H>
{
    fn drop(&mut self) {
        if let Some(wake) = &self.wake
            && self.polled.get()
        {
            wake.sleeping();
        }
    }
}

/// Publishes point clouds as an iceoryx2 slice.
pub struct CloudPublisher {
    port: IoxPublisher<ipc::Service, [LidarPoint], PointCloudHeader>,
    notifier: Notifier<ipc::Service>,
    service: String,
    source: Name,
    next_seq: u64,
}

impl CloudPublisher {
    pub(crate) fn create(
        service: &str,
        pubsub: &publish_subscribe::PortFactory<ipc::Service, [LidarPoint], PointCloudHeader>,
        events: &event::PortFactory<ipc::Service>,
        source: Name,
    ) -> Result<Self, BusError> {
        let port = pubsub
            .publisher_builder()
            .initial_max_slice_len(POINT_CLOUD_CAPACITY)
            .create()
            .map_err(|e| port_error("publisher", service, e))?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| port_error("notifier", service, e))?;
        Ok(Self {
            port,
            notifier,
            service: service.to_owned(),
            source,
            next_seq: 0,
        })
    }

    /// Sends `points` behind `header` (its common header is stamped here).
    pub fn publish(
        &mut self,
        mut header: PointCloudHeader,
        points: &[LidarPoint],
        stamp_ns: u64,
    ) -> Result<u64, BusError> {
        if points.len() > POINT_CLOUD_CAPACITY {
            return Err(BusError::CloudTooLarge {
                points: points.len(),
                capacity: POINT_CLOUD_CAPACITY,
            });
        }
        let seq = self.next_seq;
        header.header = Header {
            seq,
            stamp_ns,
            source: self.source,
        };
        let send_error = |detail: String| BusError::Send {
            service: self.service.clone(),
            detail,
        };
        let mut sample = self
            .port
            .loan_slice_uninit(points.len())
            .map_err(|e| send_error(format!("{e:?}")))?;
        *sample.user_header_mut() = header;
        sample
            .write_from_slice(points)
            .send()
            .map_err(|e| send_error(format!("{e:?}")))?;
        self.notifier
            .notify()
            .map_err(|e| send_error(format!("notify: {e:?}")))?;
        self.next_seq += 1;
        Ok(seq)
    }
}

/// Receives point clouds; the points are handed out as a borrowed slice, zero-copy.
pub struct CloudSubscriber {
    inbox: Inbox<[LidarPoint], PointCloudHeader>,
}

impl CloudSubscriber {
    pub(crate) fn create(
        service: &str,
        pubsub: &publish_subscribe::PortFactory<ipc::Service, [LidarPoint], PointCloudHeader>,
        events: &event::PortFactory<ipc::Service>,
        buffer: usize,
        history: usize,
    ) -> Result<Self, BusError> {
        Ok(Self {
            inbox: Inbox::create(service, pubsub, events, buffer, history, None)?,
        })
    }

    /// Calls `f` with the next cloud, if one is waiting; returns whether there was one.
    pub fn receive_with(
        &self,
        f: impl FnOnce(&PointCloudHeader, &[LidarPoint]),
    ) -> Result<bool, BusError> {
        let inbox = &self.inbox;
        inbox.clear_wakeups();
        let sample = inbox.port.receive().map_err(|e| inbox.receive_error(e))?;
        match sample {
            Some(sample) => {
                let header = sample.user_header();
                inbox.tracker.borrow_mut().observe(&header.header);
                f(header, sample.payload());
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Clouds lost, counted from `seq`.
    pub fn lost(&self) -> u64 {
        self.inbox.tracker.borrow().lost()
    }

    /// Clouds received so far.
    pub fn received(&self) -> u64 {
        self.inbox.tracker.borrow().received()
    }

    /// The wake-up port.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.inbox.listener
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(source: &str, seq: u64) -> Header {
        Header {
            seq,
            stamp_ns: 0,
            source: Name::new(source),
        }
    }

    #[test]
    fn tracker_counts_gaps_per_source_and_survives_restarts() {
        let mut tracker = SeqTracker::default();
        assert_eq!(tracker.observe(&header("a", 0)), 0);
        assert_eq!(tracker.observe(&header("b", 10)), 0);
        assert_eq!(tracker.observe(&header("a", 3)), 2);
        assert_eq!(tracker.observe(&header("b", 11)), 0);
        // "a" restarted: no loss counted.
        assert_eq!(tracker.observe(&header("a", 0)), 0);
        assert_eq!(tracker.observe(&header("a", 1)), 0);
        assert_eq!(tracker.lost(), 2);
        assert_eq!(tracker.received(), 6);
    }
}
