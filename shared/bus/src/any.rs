//! Channels handled without knowing their type at compile time: what the recorder and
//! `exc topics` need to follow every service of the contract, including ones that appear
//! while they run.

use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;

use exc_messages::channels::{self, ChannelInfo};
use exc_messages::{Message, Sample, with_message_type};

use crate::pubsub::{CloudSubscriber, Subscriber};
use crate::{Bus, BusError, Replay};

/// A subscriber to a channel chosen at run time.
pub trait AnySubscriber {
    /// The channel.
    fn info(&self) -> &'static ChannelInfo;
    /// Calls `f` for every waiting sample; returns how many there were.
    fn drain(&self, f: &mut dyn FnMut(Sample<'_>)) -> Result<usize, BusError>;
    /// Messages lost before they were read, counted from `seq`.
    fn lost(&self) -> u64;
}

/// Hands every waiting sample of every subscriber to `f` with its channel; the first
/// error of `f` stops the draining and is returned.
pub fn drain_all<E: From<BusError>>(
    subscribers: &[Box<dyn AnySubscriber>],
    mut f: impl FnMut(&'static ChannelInfo, Sample<'_>) -> Result<(), E>,
) -> Result<(), E> {
    for subscriber in subscribers {
        let (info, mut result) = (subscriber.info(), Ok(()));
        subscriber.drain(&mut |sample| {
            if result.is_ok() {
                result = f(info, sample);
            }
        })?;
        result?;
    }
    Ok(())
}

struct Typed<T: Message> {
    info: &'static ChannelInfo,
    subscriber: Subscriber<T>,
}

impl<T: Message> AnySubscriber for Typed<T> {
    fn info(&self) -> &'static ChannelInfo {
        self.info
    }

    fn drain(&self, f: &mut dyn FnMut(Sample<'_>)) -> Result<usize, BusError> {
        let mut count = 0;
        while let Some(message) = self.subscriber.receive()? {
            f(Sample::Message(&message));
            count += 1;
        }
        Ok(count)
    }

    fn lost(&self) -> u64 {
        self.subscriber.lost()
    }
}

struct Clouds {
    info: &'static ChannelInfo,
    subscriber: CloudSubscriber,
}

impl AnySubscriber for Clouds {
    fn info(&self) -> &'static ChannelInfo {
        self.info
    }

    fn drain(&self, f: &mut dyn FnMut(Sample<'_>)) -> Result<usize, BusError> {
        let mut count = 0;
        while self
            .subscriber
            .receive_with(|header, points| f(Sample::Cloud(header, points)))?
        {
            count += 1;
        }
        Ok(count)
    }

    fn lost(&self) -> u64 {
        self.subscriber.lost()
    }
}

/// A service of the contract that exists right now.
#[derive(Debug, Clone)]
pub struct LiveService {
    /// The channel.
    pub info: &'static ChannelInfo,
    /// Publishers connected now.
    pub publishers: usize,
    /// Subscribers connected now.
    pub subscribers: usize,
}

impl Bus {
    /// A subscriber to `info`'s channel, whatever its type.
    pub fn any_subscriber(
        &self,
        info: &'static ChannelInfo,
        replay: Replay,
    ) -> Result<Box<dyn AnySubscriber>, BusError> {
        with_message_type!(info.kind,
            T => Ok(Box::new(Typed::<T> {
                info,
                subscriber: self.subscriber_by_name::<T>(info.name, info.rate_hz, replay)?,
            }) as Box<dyn AnySubscriber>),
            cloud => Ok(Box::new(Clouds { info, subscriber: self.cloud_subscriber(replay)? })))
    }

    /// Adds to `subscribers` one for every contract channel that exists now and is not yet
    /// followed (with `replay`); returns the channels added.
    pub fn follow_new_channels(
        &self,
        subscribers: &mut Vec<Box<dyn AnySubscriber>>,
        replay: Replay,
    ) -> Result<Vec<&'static ChannelInfo>, BusError> {
        let mut added = Vec::new();
        for info in self.live_channels()? {
            if subscribers.iter().any(|s| std::ptr::eq(s.info(), info)) {
                continue;
            }
            subscribers.push(self.any_subscriber(info, replay)?);
            added.push(info);
        }
        Ok(added)
    }

    /// The channels of the contract that have a service under this bus's prefix now.
    pub fn live_channels(&self) -> Result<Vec<&'static ChannelInfo>, BusError> {
        let mut found = Vec::new();
        ipc::Service::list(self.node().config(), |service| {
            let details = &service.static_details;
            if matches!(
                details.messaging_pattern(),
                StaticPattern::PublishSubscribe(_)
            ) && let Some(channel) = self.prefix().channel_of(details.name().as_str())
                && let Some(info) = channels::find(channel)
                && !found.contains(&info)
            {
                found.push(info);
            }
            CallbackProgression::Continue
        })
        .map_err(|e| BusError::List {
            what: "services",
            detail: format!("{e:?}"),
        })?;
        found.sort_by_key(|info| info.name);
        Ok(found)
    }

    /// Publisher and subscriber counts of a live channel.
    pub fn service_counts(&self, info: &'static ChannelInfo) -> Result<LiveService, BusError> {
        let service = self.prefix().service_name(info.name);
        let (publishers, subscribers) = with_message_type!(info.kind,
        T => {
            let factory = self.pubsub::<T>(&service, info.rate_hz)?;
            let dynamic = factory.dynamic_config();
            (dynamic.number_of_publishers(), dynamic.number_of_subscribers())
        },
        cloud => {
            let factory = self.cloud_pubsub(&service)?;
            let dynamic = factory.dynamic_config();
            (dynamic.number_of_publishers(), dynamic.number_of_subscribers())
        });
        Ok(LiveService {
            info,
            publishers,
            subscribers,
        })
    }
}
