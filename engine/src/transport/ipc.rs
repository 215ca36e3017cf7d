//! iceoryx2 shared memory between stage processes.
//!
//! Every output port is one publish-subscribe service of `[u8]` payloads with a [`Header`]
//! user header; a frame is loaned from shared memory, written once and read in place by every
//! consumer. Every stage has one event service, its doorbell, that its producers notify after
//! each send, so an idle stage sleeps in the kernel instead of polling. Every channel has one
//! more, its return bell ([`Taken`]), that its consumers notify: a producer waits on it, in
//! the kernel too, for room in a full queue and for its consumers to answer its hello.

use std::cell::Cell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
// The plain flavour: a stage process uses its ports from one thread, so they need no lock
// on every loan, send and receive (in-process runs use `transport::inproc` instead).
pub use iceoryx2::service::ipc::Service as Svc;

use crate::error::StageError;
use crate::message::{Header, KIND_HELLO, PAYLOAD_ALIGN};
use crate::transport::queue::QueuePolicy;

pub type Loan = iceoryx2::sample_mut::SampleMut<Svc, [u8], Header>;
pub type Msg = iceoryx2::sample::Sample<Svc, [u8], Header>;

/// How long a `keep all` producer waits for a full consumer before it gives up on that one
/// message for that consumer (who counts it): a stage never blocks without a deadline.
pub const BACKPRESSURE_DEADLINE: Duration = Duration::from_secs(2);

/// How long a producer waits at start-up for its consumers to answer its hello (they are
/// started first, so this is only ever a few milliseconds; one silent this long is an error).
const CONNECT_DEADLINE: Duration = Duration::from_secs(10);

/// The iceoryx2 configuration of one run, given to iceoryx2 rather than looked up: a prefix
/// of its own, so that two runs never share a service and whatever a run leaves behind can
/// be found by name; and a root inside the run's private state folder (`root`), so that its
/// node and service files go when that folder goes. It is also made this process's global
/// configuration, which iceoryx2 consults where no node is at hand (cleaning up a dead
/// node): otherwise it searches for a config file and, finding none, says so on stderr.
pub fn config(prefix: &str, root: &std::path::Path) -> Result<Config, StageError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| StageError::from(format!("iceoryx2 prefix `{prefix}` is not a valid file name: {e:?}")))?;
    // iceoryx2 joins names onto the root as they are, so it ends in a separator.
    let root_text = format!("{}/", root.display());
    let root_path = iceoryx2::prelude::Path::new(root_text.as_bytes())
        .map_err(|e| StageError::from(format!("iceoryx2 root `{root_text}` is not a valid path: {e:?}")))?;
    config.global.set_root_path(&root_path);
    install_global(&config, root)?;
    Ok(config)
}

/// Makes `config` iceoryx2's global configuration, through the one door iceoryx2 opens for
/// that: a file. A second call in the same process keeps the first (one run per process).
fn install_global(config: &Config, root: &std::path::Path) -> Result<(), StageError> {
    let file = root.with_extension("toml");
    let text = toml::to_string(config)
        .map_err(|e| StageError::from(format!("cannot write the iceoryx2 configuration: {e}")))?;
    std::fs::write(&file, text).map_err(|e| StageError::from(format!("{}: {e}", file.display())))?;
    let path = iceoryx2::prelude::FilePath::new(file.to_string_lossy().as_bytes())
        .map_err(|e| StageError::from(format!("iceoryx2 config path `{}`: {e:?}", file.display())))?;
    iceoryx2::prelude::Config::setup_global_config_from_file(&path)
        .map_err(|e| StageError::from(format!("iceoryx2 refused its configuration {}: {e:?}", file.display())))?;
    Ok(())
}

pub fn node(config: &Config, name: &str) -> Result<Node<Svc>, StageError> {
    let node_name = NodeName::new(name).map_err(|e| StageError::from(format!("node name `{name}`: {e:?}")))?;
    NodeBuilder::new()
        .config(config)
        .name(&node_name)
        // posewatch handles SIGINT/SIGTERM itself (crate::os::signals), as a graceful stop.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| StageError::from(format!("cannot create iceoryx2 node `{name}`: {e:?}")))
}

/// The settings of one channel: an output port and those of its consumers that share one
/// queue policy. Producer and consumers derive them from the same graph, so
/// `open_or_create` always agrees.
#[derive(Debug, Clone)]
pub struct ChannelSpec {
    pub service: String,
    pub depth: usize,
    /// The consumers' policy, and whether a full queue drops its oldest message (`latest`,
    /// `ring`) rather than hold back the producer.
    pub policy: QueuePolicy,
    pub overwrite: bool,
    pub max_subscribers: usize,
    /// The doorbells of its consumers.
    pub bells: Vec<String>,
}

impl ChannelSpec {
    /// `consumers`: the depth and doorbell of each consumer that reads the port with `policy`;
    /// a consumer's place in this list is its `reader` number on the channel.
    pub fn new(service: String, policy: QueuePolicy, consumers: &[(usize, String)]) -> Self {
        ChannelSpec {
            service,
            depth: consumers.iter().map(|c| c.0).max().unwrap_or(1),
            overwrite: policy.overwrites(),
            policy,
            // Room for a restarted consumer while the dead one's port is being cleaned up.
            max_subscribers: consumers.len() * 2 + 1,
            bells: consumers.iter().map(|c| c.1.clone()).collect(),
        }
    }
}

pub fn service_name(name: &str) -> Result<ServiceName, StageError> {
    ServiceName::new(name).map_err(|e| StageError::from(format!("service name `{name}`: {e:?}")))
}

fn open_channel(
    node: &Node<Svc>,
    spec: &ChannelSpec,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [u8], Header>, StageError> {
    node.service_builder(&service_name(&spec.service)?)
        .publish_subscribe::<[u8]>()
        .user_header::<Header>()
        .payload_alignment(Alignment::new(PAYLOAD_ALIGN).expect("8 is a power of two"))
        .enable_safe_overflow(spec.overwrite)
        .subscriber_max_buffer_size(spec.depth)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .max_subscribers(spec.max_subscribers)
        // Exactly the stage that owns the port: a restarted one comes after the supervisor
        // has cleaned up the dead one's publisher.
        .max_publishers(1)
        // Every subscriber and the publisher in a node of its own, dead ones not yet cleaned up.
        .max_nodes(spec.max_subscribers + 2)
        .open_or_create()
        .map_err(|e| StageError::from(format!("cannot open channel `{}`: {e:?}", spec.service)))
}

type EventService = iceoryx2::service::port_factory::event::PortFactory<Svc>;

/// A stage's doorbell: rung by its producers and by the supervisor.
fn open_doorbell(node: &Node<Svc>, name: &str) -> Result<EventService, StageError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(64)
        .max_listeners(4)
        .max_nodes(64 + 4)
        .open_or_create()
        .map_err(|e| StageError::from(format!("cannot open doorbell `{name}`: {e:?}")))
}

/// A channel's return bell (see [`Taken`]), with the same room for restarts as its channel.
fn open_return_bell(node: &Node<Svc>, spec: &ChannelSpec) -> Result<EventService, StageError> {
    let name = format!("{}/taken", spec.service);
    node.service_builder(&service_name(&name)?)
        .event()
        .event_id_max_value(TakenEvent::max_id(spec.bells.len()))
        .max_notifiers(spec.max_subscribers)
        // The producer, and a restarted one while the dead one's port is being cleaned up.
        .max_listeners(2)
        .max_nodes(spec.max_subscribers + 2)
        .open_or_create()
        .map_err(|e| StageError::from(format!("cannot open return bell `{name}`: {e:?}")))
}

/// What a consumer tells its producer on the channel's return bell, each its own event id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TakenEvent {
    /// Consumer `reader` received the producer's hello: it is connected, and what is sent
    /// from now on reaches it. (An iceoryx2 subscriber made before its publisher attaches to
    /// it only when it next receives; until then the publisher fills its queue and then,
    /// finding nobody connected, drops what does not fit.)
    Heard(usize),
    /// Consumer `reader` opened its port: if the producer is saying hello, it says it again.
    Opened(usize),
    /// A consumer took a message off its queue: room for a producer waiting on a full one.
    Took,
}

impl TakenEvent {
    fn id(self, readers: usize) -> EventId {
        EventId::new(match self {
            TakenEvent::Heard(r) => r,
            TakenEvent::Opened(r) => readers + r,
            TakenEvent::Took => 2 * readers,
        })
    }

    fn from_id(id: EventId, readers: usize) -> TakenEvent {
        match id.as_value() {
            v if v < readers => TakenEvent::Heard(v),
            v if v < 2 * readers => TakenEvent::Opened(v - readers),
            _ => TakenEvent::Took,
        }
    }

    fn max_id(readers: usize) -> usize {
        2 * readers
    }
}

/// A channel's return bell as its producer holds it: the listener, and what it has heard.
/// Shared between the channel (for the hello) and the publisher's backpressure handler
/// (for room), which both wait on it and must not lose each other's events.
struct Taken {
    listener: iceoryx2::port::listener::Listener<Svc>,
    heard: Vec<Cell<bool>>,
    opened: Cell<bool>,
}

impl Taken {
    fn open(node: &Node<Svc>, spec: &ChannelSpec) -> Result<Taken, StageError> {
        let listener = open_return_bell(node, spec)?
            .listener_builder()
            .create()
            .map_err(|e| StageError::from(format!("cannot create listener on `{}/taken`: {e:?}", spec.service)))?;
        Ok(Taken { listener, heard: vec![Cell::new(false); spec.bells.len()], opened: Cell::new(false) })
    }

    /// Sleeps until a consumer rings or `timeout` has passed, and notes what they said. An
    /// interrupted or failed wait returns early: every caller looks again and keeps its deadline.
    fn wait(&self, timeout: Duration) {
        let readers = self.heard.len();
        let _ = self.listener.timed_wait(
            |a| match TakenEvent::from_id(a.id, readers) {
                TakenEvent::Heard(r) => self.heard[r].set(true),
                TakenEvent::Opened(_) => self.opened.set(true),
                TakenEvent::Took => {}
            },
            timeout,
        );
    }

    fn heard_from(&self) -> usize {
        self.heard.iter().filter(|h| h.get()).count()
    }

    fn forget(&self) {
        self.heard.iter().for_each(|h| h.set(false));
        self.opened.set(false);
    }
}

/// A value that iceoryx2 requires to be `Send`, kept on the thread that made it.
struct ThreadBound<T>(T);

impl<T> ThreadBound<T> {
    // A method, not the field, so that a closure captures the whole wrapper.
    fn get(&self) -> &T {
        &self.0
    }
}

// SAFETY: iceoryx2 asks a backpressure handler to be `Send` because a publisher of its
// thread-safe flavour may move between threads. This one's publisher is of the plain flavour,
// which is not `Send`: the handler it owns, and with it this `Rc<Taken>`, never leaves the
// thread that made the publisher. The other `Rc` is in the same `Channel`, which is not
// `Send` either, so every clone is used from that one thread.
unsafe impl<T> Send for ThreadBound<T> {}

/// One channel of a port, as its producer holds it.
struct Channel {
    publisher: iceoryx2::port::publisher::Publisher<Svc, [u8], Header>,
    bells: Vec<iceoryx2::port::notifier::Notifier<Svc>>,
    taken: Rc<Taken>,
    service: String,
}

/// An output port: one channel per queue policy among its consumers, since iceoryx2 sets
/// overwriting per service, not per subscriber. The stage writes into the first channel's
/// loan, in place; a port read both ways copies each message once more, into the second.
pub struct Out {
    channels: Vec<Channel>,
}

impl Out {
    /// `capacity`: the largest payload this port will carry; the shared memory is sized for it
    /// once, here, and never grows. `specs`: one per queue policy among its consumers.
    pub fn open(node: &Node<Svc>, specs: &[ChannelSpec], capacity: usize) -> Result<Out, StageError> {
        let mut channels = Vec::new();
        for spec in specs {
            let mut channel = Channel::open(node, spec, capacity)?;
            channel.connect(spec.bells.len())?;
            channels.push(channel);
        }
        if channels.is_empty() {
            return Err(StageError::from("an output port needs a channel, even if nobody reads it"));
        }
        Ok(Out { channels })
    }

    pub fn loan(&mut self, len: usize) -> Result<Loan, StageError> {
        self.channels[0].loan(len)
    }

    pub fn send(&mut self, loan: Loan, header: Header) -> Result<(), StageError> {
        for other in &self.channels[1..] {
            let mut copy = other.loan(loan.payload().len())?;
            copy.payload_mut().copy_from_slice(loan.payload());
            other.send(copy, header)?;
        }
        self.channels[0].send(loan, header)
    }
}

impl Channel {
    fn open(node: &Node<Svc>, spec: &ChannelSpec, capacity: usize) -> Result<Channel, StageError> {
        let service = open_channel(node, spec)?;
        let taken = Rc::new(Taken::open(node, spec)?);
        let room = ThreadBound(Rc::clone(&taken));
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(capacity.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(2)
            .backpressure_strategy(if spec.overwrite {
                BackpressureStrategy::DiscardData
            } else {
                BackpressureStrategy::RetryUntilDelivered
            })
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                let left = BACKPRESSURE_DEADLINE.saturating_sub(info.elapsed_time);
                if left.is_zero() {
                    // The consumer sees the gap in the port's numbering and counts it as lost.
                    BackpressureAction::DiscardData
                } else {
                    // Asleep until a consumer takes a message (iceoryx2 then looks at the
                    // queue again, and comes back here if it is still full).
                    room.get().wait(left);
                    BackpressureAction::Retry
                }
            })
            .create()
            .map_err(|e| StageError::from(format!("cannot create publisher on `{}`: {e:?}", spec.service)))?;
        let mut bells = Vec::new();
        for name in &spec.bells {
            let notifier = open_doorbell(node, name)?
                .notifier_builder()
                .create()
                .map_err(|e| StageError::from(format!("cannot create notifier on `{name}`: {e:?}")))?;
            bells.push(notifier);
        }
        Ok(Channel { publisher, bells, taken, service: spec.service.clone() })
    }

    /// Waits until every consumer of the channel is connected. Its consumers were started
    /// first, so their subscribers exist, but each attaches to this new publisher only when
    /// it next receives; until then what is sent fills its queue, and what does not fit is
    /// dropped (a telemetry log replayed flat out lost its first ~70 packets so). So the
    /// publisher sends an empty hello, which rings the consumers' doorbells, and sleeps on
    /// the return bell until every consumer has answered that it heard it. Consumers drop
    /// hellos unseen.
    fn connect(&mut self, consumers: usize) -> Result<(), StageError> {
        let deadline = Instant::now() + CONNECT_DEADLINE;
        self.taken.forget();
        self.say_hello()?;
        while self.taken.heard_from() < consumers {
            if self.taken.opened.replace(false) {
                // A consumer restarted while this hello was on its way: it missed it.
                self.say_hello()?;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(StageError::from(format!(
                    "`{}`: {} of its {consumers} consumers answered its hello within {CONNECT_DEADLINE:?}",
                    self.service,
                    self.taken.heard_from()
                )));
            }
            self.taken.wait(left);
        }
        Ok(())
    }

    fn say_hello(&self) -> Result<(), StageError> {
        let mut hello = self.loan(0)?;
        *hello.user_header_mut() = Header::hello();
        hello.send().map_err(|e| StageError::from(format!("cannot send on `{}`: {e:?}", self.service)))?;
        for bell in &self.bells {
            let _ = bell.notify();
        }
        Ok(())
    }

    fn loan(&self, len: usize) -> Result<Loan, StageError> {
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| StageError::from(format!("cannot loan {len} bytes on `{}`: {e:?}", self.service)))?;
        // SAFETY: the payload is mapped shared memory, so every byte holds some value, and u8
        // accepts any value. The stage writes what it sends; skipping iceoryx2's zero-fill is
        // what keeps a frame from being written twice.
        Ok(unsafe { sample.assume_init() })
    }

    fn send(&self, mut loan: Loan, header: Header) -> Result<(), StageError> {
        *loan.user_header_mut() = header;
        loan.send().map_err(|e| StageError::from(format!("cannot send on `{}`: {e:?}", self.service)))?;
        for bell in &self.bells {
            // A consumer that is gone (restarting) is no reason to stop the producer.
            let _ = bell.notify();
        }
        Ok(())
    }
}

pub struct In {
    subscriber: iceoryx2::port::subscriber::Subscriber<Svc, [u8], Header>,
    /// The channel's return bell, and the events this consumer rings on it.
    taken: iceoryx2::port::notifier::Notifier<Svc>,
    heard: EventId,
    /// For a channel whose producer may wait for room; `None` where old messages are overwritten.
    took: Option<EventId>,
    service: String,
}

impl In {
    /// `reader`: this consumer's place among the channel's (see [`ChannelSpec::new`]).
    pub fn open(node: &Node<Svc>, spec: &ChannelSpec, reader: usize, depth: usize) -> Result<In, StageError> {
        let subscriber = open_channel(node, spec)?
            .subscriber_builder()
            .buffer_size(depth)
            .create()
            .map_err(|e| StageError::from(format!("cannot create subscriber on `{}`: {e:?}", spec.service)))?;
        let taken = open_return_bell(node, spec)?
            .notifier_builder()
            .create()
            .map_err(|e| StageError::from(format!("cannot create notifier on `{}/taken`: {e:?}", spec.service)))?;
        let readers = spec.bells.len();
        // Nobody listens yet at a first start; a producer saying hello now says it again.
        let _ = taken.notify_with_custom_event_id(TakenEvent::Opened(reader).id(readers));
        let took = (!spec.overwrite).then(|| TakenEvent::Took.id(readers));
        Ok(In { subscriber, taken, heard: TakenEvent::Heard(reader).id(readers), took, service: spec.service.clone() })
    }

    pub fn recv(&mut self) -> Result<Option<Msg>, StageError> {
        loop {
            let msg = self
                .subscriber
                .receive()
                .map_err(|e| StageError::from(format!("cannot receive on `{}`: {e:?}", self.service)))?;
            match msg {
                Some(m) if m.user_header().kind == KIND_HELLO => {
                    let _ = self.taken.notify_with_custom_event_id(self.heard);
                }
                Some(m) => {
                    // iceoryx2 sends a ring only if the last one has been heard, so this
                    // costs a syscall only while the producer is waiting.
                    if let Some(took) = self.took {
                        let _ = self.taken.notify_with_custom_event_id(took);
                    }
                    return Ok(Some(m));
                }
                None => return Ok(None),
            }
        }
    }
}

pub struct Bell {
    listener: iceoryx2::port::listener::Listener<Svc>,
}

impl Bell {
    pub fn open(node: &Node<Svc>, name: &str) -> Result<Bell, StageError> {
        let listener = open_doorbell(node, name)?
            .listener_builder()
            .create()
            .map_err(|e| StageError::from(format!("cannot create listener on `{name}`: {e:?}")))?;
        Ok(Bell { listener })
    }

    /// The descriptor that is readable while a ring is waiting, for a [`crate::os::wait::Waiter`].
    pub fn fd(&self) -> std::os::fd::RawFd {
        // SAFETY: the descriptor is only watched, never closed here; it lives as long as the
        // listener, which the stage holds as long as its waiter.
        unsafe { self.listener.file_descriptor().native_handle() }
    }

    /// Takes every waiting ring, so that the descriptor is quiet until the next one, and
    /// says whether there was one.
    ///
    /// A ring that this drain does not report will make the descriptor readable, but only
    /// once the drain has run: iceoryx2 sends a notifier's datagram only when its listener's
    /// state is idle, and marks it notified after sending. A notifier that sends between a
    /// drain's reset of that state and its read of the socket leaves it marked notified with
    /// the socket empty, and every later ring then sends nothing, until the next drain. So a
    /// stage drains before it sleeps, and sleeps only if the drain found nothing (found under
    /// strace, whose stops widen the window: tests/telemetry.rs).
    pub fn drain(&self) -> Result<bool, StageError> {
        self.listener
            .try_wait(|_| {})
            .map(|n| n > 0)
            .map_err(|e| StageError::from(format!("reading the doorbell failed: {e:?}")))
    }
}

/// A stage's doorbell as the supervisor rings it: to tell it that a producer is gone.
pub struct Ringer {
    notifier: iceoryx2::port::notifier::Notifier<Svc>,
}

impl Ringer {
    pub fn open(node: &Node<Svc>, name: &str) -> Result<Ringer, StageError> {
        let notifier = open_doorbell(node, name)?
            .notifier_builder()
            .create()
            .map_err(|e| StageError::from(format!("cannot create notifier on `{name}`: {e:?}")))?;
        Ok(Ringer { notifier })
    }

    pub fn ring(&self) {
        let _ = self.notifier.notify();
    }
}

const GONE_SERVICE: &str = "posewatch/gone";

/// Which stages are gone for good (finished, or failed with no restart to come), as the
/// supervisor saw them end: a blackboard in shared memory, one flag per stage, that only the
/// supervisor writes. A consumer reads its producers' flags when its inputs are empty; this
/// is how it learns of an end of stream that cannot reach it on the channel (sent before a
/// restarted consumer subscribed, or never sent by a stage killed outright). The supervisor
/// rings the consumers' doorbells after it sets a flag, so nobody looks more often.
pub struct GoneBoard {
    _service: iceoryx2::service::port_factory::blackboard::PortFactory<Svc, u32>,
    _writer: iceoryx2::port::writer::Writer<Svc, u32>,
    entries: Vec<iceoryx2::port::writer::EntryHandleMut<Svc, u32, u8>>,
}

impl GoneBoard {
    /// The board of a run of `stages` stages, all running: made by the supervisor before
    /// any stage starts.
    pub fn create(node: &Node<Svc>, stages: usize) -> Result<GoneBoard, StageError> {
        let mut builder = node
            .service_builder(&service_name(GONE_SERVICE)?)
            .blackboard_creator::<u32>()
            // Every stage reads it, and a restarted one while its dead one is being cleaned up.
            .max_readers(3 * stages + 1)
            .max_nodes(3 * stages + 2);
        for k in 0..stages as u32 {
            builder = builder.add::<u8>(k, 0);
        }
        let service =
            builder.create().map_err(|e| StageError::from(format!("cannot create `{GONE_SERVICE}`: {e:?}")))?;
        let writer = service
            .writer_builder()
            .create()
            .map_err(|e| StageError::from(format!("cannot write `{GONE_SERVICE}`: {e:?}")))?;
        let entries = (0..stages as u32)
            .map(|k| writer.entry::<u8>(&k).map_err(|e| StageError::from(format!("`{GONE_SERVICE}` entry {k}: {e:?}"))))
            .collect::<Result<_, _>>()?;
        Ok(GoneBoard { _service: service, _writer: writer, entries })
    }

    pub fn set_gone(&self, stage: usize) {
        if let Some(e) = self.entries.get(stage) {
            e.update_with_copy(1);
        }
    }
}

/// A stage's view of the [`GoneBoard`]: the flags of its producers.
pub struct GoneView {
    _service: iceoryx2::service::port_factory::blackboard::PortFactory<Svc, u32>,
    _reader: iceoryx2::port::reader::Reader<Svc, u32>,
    /// One per input, the flag of its producer.
    entries: Vec<iceoryx2::port::reader::EntryHandle<Svc, u32, u8>>,
}

impl GoneView {
    /// `producers`: the producing stage of each input, in input order.
    pub fn open(node: &Node<Svc>, producers: &[usize]) -> Result<GoneView, StageError> {
        let service = node
            .service_builder(&service_name(GONE_SERVICE)?)
            .blackboard_opener::<u32>()
            .open()
            .map_err(|e| StageError::from(format!("cannot open `{GONE_SERVICE}`: {e:?}")))?;
        let reader = service
            .reader_builder()
            .create()
            .map_err(|e| StageError::from(format!("cannot read `{GONE_SERVICE}`: {e:?}")))?;
        let entries = producers
            .iter()
            .map(|&k| {
                reader
                    .entry::<u8>(&(k as u32))
                    .map_err(|e| StageError::from(format!("`{GONE_SERVICE}` entry {k}: {e:?}")))
            })
            .collect::<Result<_, _>>()?;
        Ok(GoneView { _service: service, _reader: reader, entries })
    }

    /// Whether the producer of input `input` is gone for good.
    pub fn gone(&self, input: usize) -> bool {
        self.entries.get(input).is_some_and(|e| *e.get() != 0)
    }
}

/// A doorbell name for a stage, and a channel name for an output port.
pub fn bell_name(stage: &str) -> String {
    format!("posewatch/{stage}/bell")
}

pub fn channel_name(stage: &str, port: &str) -> String {
    format!("posewatch/{stage}/{port}")
}

/// Removes what dead processes of this run left in shared memory (ports, nodes, services).
pub fn cleanup_dead_nodes(node: &Node<Svc>) -> u64 {
    node.try_cleanup_dead_nodes().cleanups
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A channel takes the one publisher that owns it; a second is refused by name.
    #[test]
    fn a_channel_accepts_one_publisher() {
        let prefix = format!("pwtest{}_", std::process::id());
        let state = crate::transport::state::make_state_dir(&prefix).unwrap();
        let config = config(&prefix, &crate::transport::state::iceoryx_root(&state)).unwrap();
        let node = node(&config, "owner").unwrap();
        let spec = ChannelSpec::new(channel_name("s", "out"), QueuePolicy::All, &[]);
        let first = Out::open(&node, std::slice::from_ref(&spec), 64);
        assert!(first.is_ok());
        let second = Out::open(&node, &[spec], 64).err().expect("a second publisher is refused");
        assert!(second.message.contains("cannot create publisher on `posewatch/s/out`"), "{}", second.message);
        drop((first, node));
        crate::transport::state::sweep_prefix(&prefix);
        assert!(crate::transport::state::leftovers(&prefix).is_empty());
    }

    /// Times this thread went to sleep in the kernel (a poll loop sleeps once per turn).
    pub(crate) fn voluntary_switches() -> u64 {
        let status = std::fs::read_to_string("/proc/thread-self/status").unwrap();
        let line = status.lines().find(|l| l.starts_with("voluntary_ctxt_switches:")).unwrap();
        line.split_whitespace().nth(1).unwrap().parse().unwrap()
    }

    /// The consumer of one `keep all` channel of depth `depth`, in a thread of its own (ports
    /// of the plain flavour stay on the thread that made them): it answers the producer's
    /// hello `answer_after` its doorbell rings, then takes one message for each `()` the test
    /// sends it and hands back the message's first byte. The channel closing ends the thread.
    fn consumer(
        config: Config,
        spec: ChannelSpec,
        depth: usize,
        answer_after: Duration,
        take: std::sync::mpsc::Receiver<()>,
        got: std::sync::mpsc::Sender<u8>,
        ready: std::sync::mpsc::Sender<()>,
    ) {
        let node = node(&config, "consumer").unwrap();
        let mut input = In::open(&node, &spec, 0, depth).unwrap();
        let bell = Bell::open(&node, &bell_name("c")).unwrap();
        ready.send(()).unwrap();
        let mut pfd = libc::pollfd { fd: bell.fd(), events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd, for the call's duration.
        assert_eq!(unsafe { libc::poll(&mut pfd, 1, 10_000) }, 1, "no hello rang the doorbell");
        bell.drain().unwrap();
        std::thread::sleep(answer_after);
        let first = input.recv().unwrap();
        ready.send(()).unwrap();
        if let Some(m) = first {
            take.recv().unwrap();
            got.send(m.payload()[0]).unwrap();
        }
        while take.recv().is_ok() {
            let deadline = Instant::now() + Duration::from_secs(10);
            loop {
                if let Some(m) = input.recv().unwrap() {
                    got.send(m.payload()[0]).unwrap();
                    break;
                }
                assert!(Instant::now() < deadline, "nothing to take");
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }

    /// A consumer thread (see [`consumer`]) on a `keep all` channel of depth `depth`, ready,
    /// and the producer's node, in a run of its own named `tag`.
    struct Pair {
        prefix: String,
        node: Node<Svc>,
        take_tx: std::sync::mpsc::Sender<()>,
        got_rx: std::sync::mpsc::Receiver<u8>,
        ready_rx: std::sync::mpsc::Receiver<()>,
        consumer: std::thread::JoinHandle<()>,
    }

    impl Pair {
        fn spec(depth: usize) -> ChannelSpec {
            ChannelSpec::new(channel_name("p", "out"), QueuePolicy::All, &[(depth, bell_name("c"))])
        }

        fn start(tag: &str, depth: usize, answer_after: Duration) -> Pair {
            let prefix = format!("{tag}{}_", std::process::id());
            let state = crate::transport::state::make_state_dir(&prefix).unwrap();
            let config = config(&prefix, &crate::transport::state::iceoryx_root(&state)).unwrap();
            let (take_tx, take_rx) = std::sync::mpsc::channel();
            let (got_tx, got_rx) = std::sync::mpsc::channel();
            let (ready_tx, ready_rx) = std::sync::mpsc::channel();
            let consumer = {
                let config = config.clone();
                std::thread::spawn(move || {
                    consumer(config, Pair::spec(depth), depth, answer_after, take_rx, got_tx, ready_tx)
                })
            };
            ready_rx.recv().unwrap();
            Pair { node: node(&config, "producer").unwrap(), prefix, take_tx, got_rx, ready_rx, consumer }
        }
    }

    fn send_byte(out: &mut Out, b: u8) {
        let mut loan = out.loan(1).unwrap();
        loan.payload_mut()[0] = b;
        out.send(loan, Header::default()).unwrap();
    }

    /// A producer facing a full queue sleeps until its consumer takes a message, and a
    /// producer's first messages reach a consumer made before it, however fast they come.
    /// Before the return bell, the blocked send woke every 200 µs (~1000 times in the 300 ms
    /// below).
    #[test]
    fn a_producer_sleeps_on_a_full_queue_until_its_consumer_takes_a_message() {
        let depth = 2;
        let Pair { prefix, node, take_tx, got_rx, ready_rx, consumer } = Pair::start("pwbp", depth, Duration::ZERO);
        let mut out = Out::open(&node, std::slice::from_ref(&Pair::spec(depth)), 8).unwrap();
        // Once the consumer has stopped receiving, so that the queue fills.
        ready_rx.recv().unwrap();
        for b in 0..depth as u8 {
            send_byte(&mut out, b);
        }
        let taker = {
            let take_tx = take_tx.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(300));
                take_tx.send(()).unwrap();
            })
        };
        let (before, t0) = (voluntary_switches(), Instant::now());
        send_byte(&mut out, depth as u8);
        let (slept, blocked) = (voluntary_switches() - before, t0.elapsed());
        taker.join().unwrap();
        assert!(
            blocked >= Duration::from_millis(250),
            "the send into a full queue returned after {blocked:?}, before any message was taken"
        );
        assert!(
            blocked < BACKPRESSURE_DEADLINE,
            "the send waited out its deadline ({blocked:?}): the consumer's take did not wake it"
        );
        assert!(slept < 20, "the blocked send went to sleep {slept} times in {blocked:?}: it polls");
        for _ in 0..depth {
            take_tx.send(()).unwrap();
        }
        let got: Vec<u8> = (0..=depth).map(|_| got_rx.recv_timeout(Duration::from_secs(10)).unwrap()).collect();
        assert_eq!(got, (0..=depth as u8).collect::<Vec<_>>());
        drop(take_tx);
        consumer.join().unwrap();
        drop((out, node));
        crate::transport::state::sweep_prefix(&prefix);
        assert!(crate::transport::state::leftovers(&prefix).is_empty());
    }

    /// A producer whose consumer has not yet received from it sends ten messages into a
    /// queue of two as fast as it can, while the consumer, slow to wake, answers the hello
    /// 200 ms after its doorbell rang: all ten arrive, because `open` waited for that answer.
    /// (Without the wait, the first two filled the queue and the other eight were dropped.)
    #[test]
    fn a_fast_producer_loses_nothing_to_a_consumer_made_before_it() {
        let depth = 2;
        let Pair { prefix, node, take_tx, got_rx, consumer, ready_rx: _ready } =
            Pair::start("pwhello", depth, Duration::from_millis(200));
        // Ten takes, queued up before the producer exists: the consumer takes as fast as it can.
        for _ in 0..10 {
            take_tx.send(()).unwrap();
        }
        let mut out = Out::open(&node, std::slice::from_ref(&Pair::spec(depth)), 8).unwrap();
        for b in 0..10u8 {
            send_byte(&mut out, b);
        }
        let got: Vec<u8> = (0..10).map(|_| got_rx.recv_timeout(Duration::from_secs(10)).unwrap()).collect();
        assert_eq!(got, (0..10u8).collect::<Vec<_>>());
        drop(take_tx);
        consumer.join().unwrap();
        drop((out, node));
        crate::transport::state::sweep_prefix(&prefix);
        assert!(crate::transport::state::leftovers(&prefix).is_empty());
    }
}
