//! The DBC database: loading and validating a file, encoding and decoding frames.

use std::path::Path;
use std::sync::Arc;

use can_dbc::{
    AttributeValue, MessageId, MultiplexIndicator, NumericValue, SignalExtendedValueType, ValueType,
};
use exc_messages::CanFrame;

use crate::crc::{self, payload_checksum};
use crate::error::{CanError, DbcError};
use crate::signal::{ByteOrder, Encoding, Signal};

/// Name of the rolling-counter signal every message must have.
pub const COUNTER_SIGNAL: &str = "Counter";
/// Name of the checksum signal every message must have.
pub const CHECKSUM_SIGNAL: &str = "Checksum";
/// Most signals a message can have: 64 payload bits, at least one bit each.
pub const MAX_SIGNALS: usize = 64;

/// Pseudo-message Vector tools write for signals not placed in any frame; skipped.
const VECTOR_INDEPENDENT_SIGNALS: &str = "VECTOR__INDEPENDENT_SIG_MSG";
/// Standard cycle-time attribute of Vector DBCs, in ms.
const CYCLE_TIME_ATTRIBUTE: &str = "GenMsgCycleTime";

/// A message (frame type) of the DBC.
#[derive(Debug, Clone)]
pub struct Message {
    name: Arc<str>,
    id: u32,
    extended: bool,
    len: u8,
    transmitter: Option<String>,
    signals: Vec<Signal>,
    counter: usize,
    checksum: usize,
    checksum_byte: usize,
    /// The checksum's CRC state after the identifier ([`crc::id_state`]).
    id_crc: u8,
    /// Bit `i` set for every signal `i` the caller must give to `encode`.
    data_signals: u64,
    cycle_time_ms: Option<u32>,
    comment: Option<String>,
}

impl Message {
    /// Name, unique in the DBC.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Identifier: 29 bits when [`is_extended`](Self::is_extended), else 11.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Extended (29-bit) identifier.
    pub fn is_extended(&self) -> bool {
        self.extended
    }

    /// Data length in bytes, 1..=8.
    pub fn len(&self) -> u8 {
        self.len
    }

    /// Never true: every message holds at least its counter and checksum.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Transmitting node, if the DBC names one.
    pub fn transmitter(&self) -> Option<&str> {
        self.transmitter.as_deref()
    }

    /// Signals in DBC order; [`Decoded::value`] uses the same indices.
    pub fn signals(&self) -> &[Signal] {
        &self.signals
    }

    /// Index of the signal named `name`.
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name() == name)
    }

    /// The signal named `name`.
    pub fn signal(&self, name: &str) -> Option<&Signal> {
        self.signals.iter().find(|s| s.name() == name)
    }

    /// The rolling counter.
    pub fn counter_signal(&self) -> &Signal {
        &self.signals[self.counter]
    }

    /// The checksum.
    pub fn checksum_signal(&self) -> &Signal {
        &self.signals[self.checksum]
    }

    /// Payload byte that holds the checksum.
    pub fn checksum_byte(&self) -> usize {
        self.checksum_byte
    }

    /// Number of counter values, 2^bits (16 for the 4-bit counters of the excavator DBC).
    pub fn counter_modulus(&self) -> u16 {
        1 << self.counter_signal().size()
    }

    /// Send period from the `GenMsgCycleTime` attribute; `None` if absent or 0.
    pub fn cycle_time_ms(&self) -> Option<u32> {
        self.cycle_time_ms
    }

    /// The DBC's `CM_ BO_` comment, if any.
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }

    fn key(&self) -> u32 {
        key(self.id, self.extended)
    }
}

/// Lookup key: the id with bit 31 set for extended ids (as a DBC writes it).
fn key(id: u32, extended: bool) -> u32 {
    if extended { id | 1 << 31 } else { id }
}

/// A message of one [`Dbc`], resolved once so that encoding skips the name lookup.
/// Only meaningful for the `Dbc` that gave it out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MessageHandle(u16);

impl MessageHandle {
    /// Position of the message in [`Dbc::messages`].
    pub fn index(self) -> usize {
        usize::from(self.0)
    }
}

/// How [`Dbc::encode`] is told which message: by name (`&str`) or by [`MessageHandle`].
pub trait MessageKey {
    /// The message this key names in `dbc`.
    fn resolve<'a>(&self, dbc: &'a Dbc) -> Result<(MessageHandle, &'a Message), CanError>;
}

impl MessageKey for &str {
    fn resolve<'a>(&self, dbc: &'a Dbc) -> Result<(MessageHandle, &'a Message), CanError> {
        let handle = dbc.handle(self)?;
        Ok((handle, &dbc.messages[handle.index()]))
    }
}

impl MessageKey for MessageHandle {
    fn resolve<'a>(&self, dbc: &'a Dbc) -> Result<(MessageHandle, &'a Message), CanError> {
        dbc.messages
            .get(self.index())
            .map(|m| (*self, m))
            .ok_or_else(|| CanError::UnknownMessage(format!("handle {}", self.0)))
    }
}

/// One message's frames from a fixed list of its data signals — every one of them, each
/// once — checked when built, so that a frame is written without the lookups and the
/// per-frame checks of [`Dbc::encode`]; the bytes are the same (tested). For the frames a
/// simulator or a driver writes every millisecond. Holds copies of the signals: it does
/// not borrow the [`Dbc`] it was built from.
#[derive(Debug, Clone)]
pub struct FrameEncoder<const N: usize> {
    name: Arc<str>,
    id: u32,
    extended: bool,
    len: u8,
    id_crc: u8,
    checksum_byte: usize,
    counter: Encoding,
    fields: [Encoding; N],
    /// The signals themselves, for the names an error gives.
    signals: [Signal; N],
}

impl<const N: usize> FrameEncoder<N> {
    /// The encoder of `message` with `signals` in this order; refused when a signal is
    /// another message's, the counter or checksum, given twice, or one is missing.
    pub fn new(
        dbc: &Dbc,
        message: MessageHandle,
        signals: [SignalHandle; N],
    ) -> Result<Self, CanError> {
        let (_, m) = message.resolve(dbc)?;
        let mut given = 0u64;
        for key in &signals {
            given_signal(message, m, key, &mut given)?;
        }
        all_given(m, given)?;
        Ok(Self {
            name: m.name.clone(),
            id: m.id,
            extended: m.extended,
            len: m.len,
            id_crc: m.id_crc,
            checksum_byte: m.checksum_byte,
            counter: m.counter_signal().encoding(),
            fields: signals.map(|key| m.signals[usize::from(key.signal)].encoding()),
            signals: signals.map(|key| m.signals[usize::from(key.signal)].clone()),
        })
    }

    /// The error of `value` for signal `k`, outside its range.
    #[cold]
    fn out_of_range(&self, k: usize, value: f64) -> CanError {
        let signal = &self.signals[k];
        CanError::OutOfRange {
            message: self.name.clone(),
            signal: signal.name.clone(),
            value,
            min: signal.min,
            max: signal.max,
        }
    }

    /// The frame of `values` (physical, in the order the encoder was built with) and
    /// rolling counter `counter`; a value outside its signal's `[min, max]` (or NaN) is
    /// refused, naming it, as [`Dbc::encode`] does.
    #[inline(always)]
    pub fn encode(&self, values: [f64; N], counter: u8) -> Result<CanFrame, CanError> {
        // The payload built as one little-endian word, in registers.
        let mut word = 0u64;
        for (k, (field, value)) in self.fields.iter().zip(values).enumerate() {
            let raw = field
                .raw_of(value)
                .ok_or_else(|| self.out_of_range(k, value))?;
            word = field.insert(word, raw);
        }
        word = self.counter.insert(word, i128::from(counter));
        let checksum = payload_checksum(
            self.id_crc,
            &word.to_le_bytes(),
            usize::from(self.len),
            self.checksum_byte,
        );
        // The checksum goes in as a word too: a byte stored into the payload and the
        // whole payload loaded right after stalls the store buffer (measured: half of an
        // encode).
        let shift = 8 * self.checksum_byte as u32;
        let word = word & !(0xFF_u64 << shift) | u64::from(checksum) << shift;
        let data = word.to_le_bytes();
        Ok(CanFrame {
            id: self.id,
            extended: self.extended,
            len: self.len,
            data,
        })
    }
}

/// A signal of one message of one [`Dbc`], resolved once ([`Dbc::signal_handle`]) so that
/// encoding skips the name lookup. Only meaningful for the `Dbc` that gave it out; used
/// with another message it is refused as an unknown signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SignalHandle {
    message: u16,
    signal: u8,
}

/// How [`Dbc::encode`] is told which signal: by name (`&str`) or by [`SignalHandle`].
pub trait SignalKey {
    /// The signal's position in `m`'s [`Message::signals`], `m` being message `handle`.
    fn index_in(&self, handle: MessageHandle, m: &Message) -> Option<usize>;
    /// The signal as named in errors.
    fn describe(&self, handle: MessageHandle, m: &Message) -> String;
}

impl SignalKey for &str {
    fn index_in(&self, _: MessageHandle, m: &Message) -> Option<usize> {
        m.signal_index(self)
    }
    fn describe(&self, _: MessageHandle, _: &Message) -> String {
        self.to_string()
    }
}

impl SignalKey for SignalHandle {
    fn index_in(&self, handle: MessageHandle, m: &Message) -> Option<usize> {
        let index = usize::from(self.signal);
        (self.message == handle.0 && index < m.signals.len()).then_some(index)
    }
    fn describe(&self, handle: MessageHandle, m: &Message) -> String {
        match m.signals.get(usize::from(self.signal)) {
            Some(s) if self.message == handle.0 => s.name.to_string(),
            _ => format!(
                "handle {}:{} (of another message)",
                self.message, self.signal
            ),
        }
    }
}

/// A decoded frame: its message, counter and every signal's physical value. Holds no
/// heap memory; values are indexed like [`Message::signals`]. Every signal was checked
/// against its range when the frame was decoded; a value is computed from the payload
/// when asked for (a frame's few signals are read, not a table of 64 filled).
#[derive(Debug, Clone)]
pub struct Decoded<'a> {
    message: &'a Message,
    handle: MessageHandle,
    counter: u8,
    data: [u8; 8],
}

impl<'a> Decoded<'a> {
    /// The message the frame belongs to.
    pub fn message(&self) -> &'a Message {
        self.message
    }

    /// Handle of that message (compare with handles resolved at start-up).
    pub fn handle(&self) -> MessageHandle {
        self.handle
    }

    /// The rolling counter's value.
    pub fn counter(&self) -> u8 {
        self.counter
    }

    /// Physical value of the signal named `signal`.
    pub fn get(&self, signal: &str) -> Option<f64> {
        self.message.signal_index(signal).map(|i| self.at(i))
    }

    /// Physical value of a signal resolved by [`Dbc::signal_handle`] (`None` for a signal
    /// of another message).
    pub fn get_handle(&self, signal: SignalHandle) -> Option<f64> {
        signal
            .index_in(self.handle, self.message)
            .map(|i| self.at(i))
    }

    /// Physical value of signal `index` of [`Message::signals`].
    pub fn value(&self, index: usize) -> Option<f64> {
        (index < self.message.signals.len()).then(|| self.at(index))
    }

    /// Every signal with its physical value, in DBC order (counter and checksum included).
    pub fn iter(&self) -> impl Iterator<Item = (&'a Signal, f64)> + '_ {
        self.message
            .signals
            .iter()
            .map(|signal| (signal, self.value_of(signal)))
    }

    /// Signal `index`'s value (`index` < the message's signal count).
    fn at(&self, index: usize) -> f64 {
        self.value_of(&self.message.signals[index])
    }

    fn value_of(&self, signal: &Signal) -> f64 {
        signal.value_in(&self.data)
    }
}

/// A validated DBC: messages sorted by identifier, each with its signals' bit layout.
///
/// Rules beyond the DBC syntax, checked at load: classic CAN (at most 8 bytes); every
/// signal inside its message and no two overlapping; no multiplexing and no float
/// signals; each message has exactly one unsigned, unscaled signal named
/// [`COUNTER_SIGNAL`] and one unsigned, unscaled 8-bit, byte-aligned signal named
/// [`CHECKSUM_SIGNAL`]; every `[min|max]` is representable in the signal's bits; names
/// and identifiers are unique.
#[derive(Debug, Clone)]
pub struct Dbc {
    source_name: String,
    messages: Vec<Message>,
}

impl Dbc {
    /// Reads and validates the DBC file at `path`. UTF-8, or Windows-1252 as DBC
    /// editors often write. Errors name the file.
    pub fn load(path: impl AsRef<Path>) -> Result<Dbc, DbcError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| DbcError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let source_name = path.display().to_string();
        match std::str::from_utf8(&bytes) {
            Ok(text) => Dbc::parse(text, &source_name),
            Err(_) => match can_dbc::decode_cp1252(&bytes) {
                Some(text) => Dbc::parse(&text, &source_name),
                None => Err(DbcError::Parse {
                    source_name,
                    line: None,
                    column: None,
                    detail: "neither UTF-8 nor Windows-1252 text".to_string(),
                }),
            },
        }
    }

    /// Parses and validates DBC `text`; `source_name` (a path, or a name for text not
    /// from a file) appears in every error.
    pub fn parse(text: &str, source_name: &str) -> Result<Dbc, DbcError> {
        let parsed =
            can_dbc::Dbc::try_from(text).map_err(|error| parse_error(error, source_name))?;
        build(&parsed, source_name)
    }

    /// The file path or name given at load.
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    /// Every message, sorted by identifier (extended after standard).
    pub fn messages(&self) -> &[Message] {
        &self.messages
    }

    /// The message named `name`.
    pub fn message(&self, name: &str) -> Option<&Message> {
        self.messages.iter().find(|m| m.name() == name)
    }

    /// A handle for the message named `name`, for repeated encoding.
    pub fn handle(&self, name: &str) -> Result<MessageHandle, CanError> {
        self.messages
            .iter()
            .position(|m| m.name() == name)
            // At most 65536 messages: `build` refuses more.
            .map(|i| MessageHandle(i as u16))
            .ok_or_else(|| CanError::UnknownMessage(name.to_string()))
    }

    /// The signal `name` of the message `message`, resolved for [`Dbc::encode`].
    pub fn signal_handle(
        &self,
        message: MessageHandle,
        name: &str,
    ) -> Result<SignalHandle, CanError> {
        let (_, m) = message.resolve(self)?;
        m.signal_index(name)
            // At most MAX_SIGNALS = 64 signals: `build` refuses more.
            .map(|i| SignalHandle {
                message: message.0,
                signal: i as u8,
            })
            .ok_or_else(|| CanError::UnknownSignal {
                message: m.name.clone(),
                signal: name.to_string(),
            })
    }

    /// The message a handle stands for.
    pub fn get(&self, handle: MessageHandle) -> Option<&Message> {
        self.messages.get(handle.index())
    }

    /// The message with this identifier and frame format.
    pub fn find_id(&self, id: u32, extended: bool) -> Option<(MessageHandle, &Message)> {
        let key = key(id, extended);
        let index = self
            .messages
            .binary_search_by_key(&key, Message::key)
            .ok()?;
        // `index` < messages.len() <= u16::MAX + 1, checked in `build`.
        Some((MessageHandle(index as u16), &self.messages[index]))
    }

    /// Encodes physical `values` (signal name, value) into a frame of `message`.
    ///
    /// Every signal but the counter and checksum must be given exactly once; values are
    /// rounded to the nearest raw step and must lie in the signal's `[min, max]`
    /// (NaN never does). `counter` is taken modulo the counter's range (2^4 here), so a
    /// free-running `u8` works. The checksum is computed last, over the finished frame.
    pub fn encode<S: SignalKey>(
        &self,
        message: impl MessageKey,
        values: &[(S, f64)],
        counter: u8,
    ) -> Result<CanFrame, CanError> {
        let (handle, m) = message.resolve(self)?;
        let mut data = [0u8; 8];
        let mut given = 0u64;
        for (key, value) in values {
            let value = *value;
            let signal = &m.signals[given_signal(handle, m, key, &mut given)?];
            let raw = signal
                .to_raw(value)
                .ok_or_else(|| out_of_range(m, signal, value))?;
            signal.put_raw(&mut data, raw);
        }
        all_given(m, given)?;
        m.counter_signal().put_raw(&mut data, i128::from(counter));
        data[m.checksum_byte] =
            payload_checksum(m.id_crc, &data, usize::from(m.len), m.checksum_byte);
        Ok(CanFrame {
            id: m.id,
            extended: m.extended,
            len: m.len,
            data,
        })
    }

    /// Decodes a frame: finds its message, checks length and checksum, extracts every
    /// signal and checks it against `[min, max]`. No heap allocation, also on errors.
    pub fn decode(&self, frame: &CanFrame) -> Result<Decoded<'_>, CanError> {
        let (handle, m) = self
            .find_id(frame.id, frame.extended)
            .ok_or(CanError::UnknownId {
                id: frame.id,
                extended: frame.extended,
            })?;
        if frame.len != m.len {
            return Err(CanError::WrongLength {
                id: frame.id,
                expected: m.len,
                found: frame.len,
            });
        }
        let expected = payload_checksum(m.id_crc, &frame.data, usize::from(m.len), m.checksum_byte);
        let found = frame.data[m.checksum_byte];
        if expected != found {
            return Err(CanError::BadChecksum {
                id: frame.id,
                expected,
                found,
            });
        }
        for signal in &m.signals {
            let raw = signal.raw(&frame.data);
            if raw < signal.raw_min || raw > signal.raw_max {
                return Err(out_of_range(m, signal, signal.physical(raw)));
            }
        }
        // The counter is unsigned and at most 8 bits wide (checked in `build`).
        let counter = m.counter_signal().raw(&frame.data) as u8;
        Ok(Decoded {
            message: m,
            handle,
            counter,
            data: frame.data,
        })
    }
}

/// The index of a signal given to be encoded, marked in `given`: refused when it is not
/// `m`'s, is the counter or checksum, or was given before.
fn given_signal(
    handle: MessageHandle,
    m: &Message,
    key: &impl SignalKey,
    given: &mut u64,
) -> Result<usize, CanError> {
    let index = key
        .index_in(handle, m)
        .ok_or_else(|| CanError::UnknownSignal {
            message: m.name.clone(),
            signal: key.describe(handle, m),
        })?;
    let signal = &m.signals[index];
    if index == m.counter || index == m.checksum {
        return Err(CanError::ReservedSignal {
            message: m.name.clone(),
            signal: signal.name.clone(),
        });
    }
    // index < MAX_SIGNALS = 64, checked in `build`.
    let bit = 1u64 << index;
    if *given & bit != 0 {
        return Err(CanError::DuplicateSignal {
            message: m.name.clone(),
            signal: signal.name.clone(),
        });
    }
    *given |= bit;
    Ok(index)
}

/// Every data signal of `m` was given: else the first missing one, named.
fn all_given(m: &Message, given: u64) -> Result<(), CanError> {
    if given == m.data_signals {
        return Ok(());
    }
    let missing = (m.data_signals & !given).trailing_zeros() as usize;
    Err(CanError::MissingSignal {
        message: m.name.clone(),
        signal: m.signals[missing].name.clone(),
    })
}

fn out_of_range(m: &Message, signal: &Signal, value: f64) -> CanError {
    CanError::OutOfRange {
        message: m.name.clone(),
        signal: signal.name.clone(),
        value,
        min: signal.min,
        max: signal.max,
    }
}

fn parse_error(error: can_dbc::DbcError, source_name: &str) -> DbcError {
    let (line, column, detail) = match &error {
        can_dbc::DbcError::Pest(pest) => {
            let (line, column) = match pest.line_col {
                pest::error::LineColLocation::Pos(at) => at,
                pest::error::LineColLocation::Span(at, _) => at,
            };
            let detail = format!("{}\n  | {}", pest.variant.message(), pest.line().trim_end());
            (Some(line), Some(column), detail)
        }
        other => (None, None, other.to_string()),
    };
    DbcError::Parse {
        source_name: source_name.to_string(),
        line,
        column,
        detail,
    }
}

fn numeric(value: &NumericValue) -> f64 {
    match *value {
        NumericValue::Uint(v) => v as f64,
        NumericValue::Int(v) => v as f64,
        NumericValue::Double(v) => v,
    }
}

fn build(parsed: &can_dbc::Dbc, source_name: &str) -> Result<Dbc, DbcError> {
    let invalid = |message: &str, detail: String| DbcError::Invalid {
        source_name: source_name.to_string(),
        message: message.to_string(),
        detail,
    };
    let float = parsed
        .signal_extended_value_type_list
        .iter()
        .find(|v| v.signal_extended_value_type != SignalExtendedValueType::SignedOrUnsignedInteger);
    if let Some(float) = float {
        let message = parsed
            .messages
            .iter()
            .find(|m| m.id == float.message_id)
            .map_or_else(|| format!("{:?}", float.message_id), |m| m.name.clone());
        return Err(invalid(
            &message,
            format!(
                "signal {} is declared IEEE float (SIG_VALTYPE_); the codec supports integer signals only",
                float.signal_name
            ),
        ));
    }
    // A message defined twice is named as such before anything else is checked: its
    // signals belong to one of the two, so the other's checks would mislead.
    for (i, raw) in parsed.messages.iter().enumerate() {
        if let Some(first) = parsed.messages[..i]
            .iter()
            .find(|m| m.name == raw.name || m.id == raw.id)
        {
            let detail = if first.name == raw.name && first.id == raw.id {
                format!("defined twice (BO_ {:?})", raw.id)
            } else if first.name == raw.name {
                format!(
                    "name used by two messages ({:?} and {:?})",
                    first.id, raw.id
                )
            } else {
                format!("same identifier ({:?}) as message {}", raw.id, first.name)
            };
            return Err(invalid(&raw.name, detail));
        }
    }
    let mut messages = Vec::with_capacity(parsed.messages.len());
    for raw in &parsed.messages {
        if raw.name == VECTOR_INDEPENDENT_SIGNALS {
            continue;
        }
        messages.push(build_message(parsed, raw).map_err(|detail| invalid(&raw.name, detail))?);
    }
    if messages.len() > usize::from(u16::MAX) + 1 {
        return Err(invalid(
            "*",
            format!("{} messages, at most 65536", messages.len()),
        ));
    }
    messages.sort_by_key(Message::key);
    for pair in messages.windows(2) {
        if pair[0].key() == pair[1].key() {
            return Err(invalid(
                &pair[1].name,
                format!(
                    "same identifier {:#x} as message {}",
                    pair[1].id, pair[0].name
                ),
            ));
        }
    }
    for (i, m) in messages.iter().enumerate() {
        if messages[..i].iter().any(|other| other.name == m.name) {
            return Err(invalid(&m.name, "name used by two messages".to_string()));
        }
    }
    Ok(Dbc {
        source_name: source_name.to_string(),
        messages,
    })
}

fn build_message(parsed: &can_dbc::Dbc, raw: &can_dbc::Message) -> Result<Message, String> {
    let (id, extended) = match raw.id {
        MessageId::Standard(id) if id <= 0x7FF => (u32::from(id), false),
        MessageId::Standard(id) => return Err(format!("standard id {id:#x} exceeds 11 bits")),
        MessageId::Extended(id) => (id, true),
    };
    if raw.size > 8 {
        return Err(format!(
            "{} bytes; the codec supports classic CAN, at most 8",
            raw.size
        ));
    }
    let len = raw.size;
    let mut signals: Vec<Signal> = Vec::with_capacity(raw.signals.len());
    let mut occupied = 0u64;
    for s in &raw.signals {
        let context = |detail: String| format!("signal {}: {detail}", s.name);
        if s.multiplexer_indicator != MultiplexIndicator::Plain {
            return Err(context("multiplexed signals are not supported".to_string()));
        }
        if signals.iter().any(|other| other.name() == s.name) {
            return Err(context("name used twice in the message".to_string()));
        }
        let byte_order = match s.byte_order {
            can_dbc::ByteOrder::LittleEndian => ByteOrder::LittleEndian,
            can_dbc::ByteOrder::BigEndian => ByteOrder::BigEndian,
        };
        let mut signal = Signal::new(
            &s.name,
            s.start_bit,
            s.size,
            byte_order,
            s.value_type == ValueType::Signed,
            s.factor,
            s.offset,
            (numeric(&s.min), numeric(&s.max)),
            &s.unit,
            len,
        )
        .map_err(context)?;
        if occupied & signal.layout.occupied != 0 {
            let other = signals
                .iter()
                .find(|o| o.layout.occupied & signal.layout.occupied != 0)
                .map_or("another signal", |o| o.name());
            return Err(context(format!("overlaps {other}")));
        }
        occupied |= signal.layout.occupied;
        signal.comment = parsed.signal_comment(raw.id, &s.name).map(str::to_string);
        signals.push(signal);
    }
    // Disjoint, non-empty bit sets in 64 bits: at most 64 signals.
    debug_assert!(signals.len() <= MAX_SIGNALS);

    let counter = signals
        .iter()
        .position(|s| s.name() == COUNTER_SIGNAL)
        .ok_or_else(|| format!("no rolling-counter signal named {COUNTER_SIGNAL}"))?;
    let checksum = signals
        .iter()
        .position(|s| s.name() == CHECKSUM_SIGNAL)
        .ok_or_else(|| format!("no checksum signal named {CHECKSUM_SIGNAL}"))?;
    let plain_unsigned = |s: &Signal| {
        !s.is_signed()
            && s.factor() == 1.0
            && s.offset() == 0.0
            && s.raw_min == 0
            && s.raw_max == (1i128 << s.size()) - 1
    };
    let c = &signals[counter];
    if c.size() > 8 || !plain_unsigned(c) {
        return Err(format!(
            "{COUNTER_SIGNAL} must be unsigned, 1..=8 bits, scale (1,0), range [0|2^bits-1]"
        ));
    }
    let k = &signals[checksum];
    let aligned = match k.byte_order() {
        ByteOrder::LittleEndian => k.start_bit().is_multiple_of(8),
        ByteOrder::BigEndian => k.start_bit() % 8 == 7,
    };
    if k.size() != 8 || !aligned || !plain_unsigned(k) {
        return Err(format!(
            "{CHECKSUM_SIGNAL} must be unsigned, 8 bits in one byte, scale (1,0), range [0|255]"
        ));
    }
    let checksum_byte = usize::from(k.start_bit() / 8);
    let data_signals = (0..signals.len())
        .filter(|&i| i != counter && i != checksum)
        .fold(0u64, |mask, i| mask | 1 << i);

    let cycle_time_ms = match parsed.message_attribute(raw.id, CYCLE_TIME_ATTRIBUTE) {
        Some(AttributeValue::Uint(ms)) => u32::try_from(*ms).ok(),
        Some(AttributeValue::Int(ms)) => u32::try_from(*ms).ok(),
        Some(AttributeValue::Double(ms)) if *ms >= 0.0 && *ms <= f64::from(u32::MAX) => {
            Some(ms.round() as u32)
        }
        _ => None,
    }
    .filter(|&ms| ms > 0);

    Ok(Message {
        name: Arc::from(raw.name.as_str()),
        id,
        extended,
        // <= 8, checked above.
        len: len as u8,
        transmitter: raw.transmitter.clone(),
        signals,
        counter,
        checksum,
        checksum_byte,
        id_crc: crc::id_state(id),
        data_signals,
        cycle_time_ms,
        comment: parsed.message_comment(raw.id).map(str::to_string),
    })
}
