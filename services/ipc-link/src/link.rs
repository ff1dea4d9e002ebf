//! Typed links: one publish-subscribe service plus one event service of the same name, so a
//! receiver can sleep in a WaitSet until the sender says a sample is there.

use core::cell::Cell;
use core::fmt::Debug;
use core::marker::PhantomData;
use core::ops::{Deref, DerefMut};
use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ipc_types::{ZeroCopySend, Zeroable};

use crate::compat::{self, PubSubNeeds};
use crate::config::{IpcSettings, ServiceNames};
use crate::error::LinkError;

type Srv = ipc::Service;

/// Installs iceoryx2's SIGINT/SIGTERM handlers now. A stage calls this first thing in `main`:
/// a signal that comes during start-up (config, model load) is then remembered and ends the
/// first WaitSet wait cleanly, with the node's files removed, instead of killing the process
/// by the default action and leaving its shared memory behind. Returns true when a
/// termination was already requested (the caller should just exit).
pub fn catch_termination_signals() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// One process's handle on the iceoryx2 instance selected by the settings' prefix: the node
/// every port of this process hangs off. Single-threaded (`ipc::Service`): the stages keep all
/// ports on their main thread.
pub struct Ipc {
    node: Node<Srv>,
    settings: IpcSettings,
}

impl Ipc {
    /// Creates the node `node_name` with the iceoryx2 config file of the settings (if any) and
    /// the settings' prefix, which separates pipelines (and parallel tests) sharing a host.
    pub fn open(settings: &IpcSettings, node_name: &str) -> Result<Self, LinkError> {
        settings.validate()?;
        // iceoryx2 logs to stderr on its own; keep it to warnings unless IOX2_LOG_LEVEL says more.
        set_log_level_from_env_or(LogLevel::Warn);
        let config = settings.iceoryx2_config()?;
        let name = NodeName::new(node_name).map_err(|e| LinkError::InvalidName {
            what: "node name",
            value: node_name.to_string(),
            source: Box::new(e),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Srv>()
            .map_err(|e| LinkError::node(node_name, "creating it", e))?;
        // A SIGINT/SIGTERM from here on is seen by the first WaitSet wait, which ends the
        // loop; the handlers themselves are in place since `catch_termination_signals`.
        catch_termination_signals();
        Ok(Self {
            node,
            settings: settings.clone(),
        })
    }

    /// Tidies the domain of `settings` (its prefix) after its processes have gone: removes the
    /// resources of nodes that died without cleaning up (a killed stage) and, when no node of
    /// the domain is alive any more, the per-domain node-counter segment iceoryx2 keeps for the
    /// domain's lifetime (`<prefix>...node...global_mgmt` in /dev/shm). The owner of a domain
    /// (the launcher, a test) calls this when its last process has exited, so a stopped
    /// pipeline leaves nothing in /dev/shm.
    pub fn clean_domain(settings: &IpcSettings) -> Result<DomainCleanup, LinkError> {
        settings.validate()?;
        let config = settings.iceoryx2_config()?;
        let mut cleanup = DomainCleanup::default();
        Node::<Srv>::list(&config, |state| {
            match state {
                NodeState::Alive(_) => cleanup.alive_nodes += 1,
                NodeState::Dead(dead) => {
                    if dead
                        .blocking_remove_stale_resources(Duration::from_secs(1))
                        .is_ok()
                    {
                        cleanup.dead_nodes_removed += 1;
                    }
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                    cleanup.alive_nodes += 1;
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| LinkError::node(format!("domain {}", settings.prefix), "listing nodes", e))?;
        if cleanup.alive_nodes == 0 {
            // A process killed while it was still creating its node (SIGTERM right after
            // exec, SIGKILL) leaves files no node listing reaches; with no live node left,
            // everything named for this domain is stale.
            cleanup.stale_files_removed = remove_domain_files(&config, &settings.prefix);
            // SAFETY: iceoryx2 requires that no process uses the domain while its management
            // segment is removed; the listing above found no live node in it, and the caller
            // owns the prefix (no one else starts nodes in it).
            cleanup.removed_domain_segment =
                unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Srv>(&config) }.map_err(
                    |e| {
                        LinkError::node(
                            format!("domain {}", settings.prefix),
                            "removing the management segment",
                            e,
                        )
                    },
                )?;
        }
        Ok(cleanup)
    }

    /// Removes the resources of the domain's nodes whose process has died (a killed stage):
    /// its ports leave the services, so a publisher waiting on the dead subscriber's full
    /// buffer (`RetryUntilDelivered`) goes on, and a restarted stage finds its port slots free.
    /// Live nodes are untouched. Returns how many dead nodes were removed. The launcher calls
    /// it as soon as it has reaped a stage that died; a stage's own node creation does the same
    /// (`cleanup-dead-nodes-on-creation` in `config/iceoryx2.toml`), but only once it starts.
    pub fn remove_dead_nodes(settings: &IpcSettings) -> Result<usize, LinkError> {
        settings.validate()?;
        let config = settings.iceoryx2_config()?;
        remove_dead_nodes_of(&config)
            .map_err(|e| LinkError::node(format!("domain {}", settings.prefix), "listing nodes", e))
    }

    /// Before a pipeline starts in the domain of `settings`: removes the nodes that died
    /// without cleaning up (a run killed with SIGKILL; their services go with them when no live
    /// process holds them) and checks that every link service that already exists (opened by
    /// an outside client, say) offers what the stages will ask for. Returns how many dead nodes
    /// were removed, or [`LinkError::Incompatible`] for the first service the stages could not
    /// open: one line that says what differs, who holds it and the settings to use.
    pub fn prepare_domain(
        settings: &IpcSettings,
        names: &ServiceNames,
    ) -> Result<usize, LinkError> {
        use ipc_types::{
            EgoStatus, FeatureTensors, ObjectList, PerceptionFrame, PlanCandidates, SafeTrajectory,
        };
        let removed = Self::remove_dead_nodes(settings)?;
        let ipc = Self::open(settings, "launcher-check")?;
        ipc.check_existing::<PerceptionFrame>(&names.perception_frame)?;
        ipc.check_existing::<FeatureTensors>(&names.feature_tensors)?;
        ipc.check_existing::<PlanCandidates>(&names.plan_candidates)?;
        ipc.check_existing::<SafeTrajectory>(&names.safe_trajectory)?;
        ipc.check_existing::<EgoStatus>(&names.ego_status)?;
        ipc.check_existing::<ObjectList>(&names.object_list)?;
        Ok(removed)
    }

    /// [`LinkError::Incompatible`] when the publish-subscribe or event service `name` exists
    /// with less than the link needs (or another payload type); Ok when it is fine or absent.
    fn check_existing<T: Debug + ZeroCopySend + 'static>(
        &self,
        name: &str,
    ) -> Result<(), LinkError> {
        let needs = Self::needs_of::<T>(&self.settings);
        let service_name = Self::service_name(name)?;
        let pubsub = self
            .node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .open();
        match pubsub {
            Ok(service) => {
                let shortfalls = needs.shortfalls(service.static_config());
                if !shortfalls.is_empty() {
                    return Err(compat::incompatible_pubsub(
                        name,
                        shortfalls,
                        compat::holders(&service, self.node.id()),
                        &needs,
                        String::new(),
                    ));
                }
            }
            Err(PublishSubscribeOpenError::DoesNotExist) => {}
            Err(e) => {
                return Err(compat::incompatible_pubsub(
                    name,
                    Vec::new(),
                    "a process that is still running".into(),
                    &needs,
                    format!("{e:?} (another payload type: a client built for another contract?)"),
                ));
            }
        }
        let s = &self.settings;
        if let Ok(events) = self.node.service_builder(&service_name).event().open() {
            let c = events.static_config();
            let mut short = Vec::new();
            for (key, found, needed) in [
                ("max_notifiers", c.max_notifiers(), s.max_publishers),
                ("max_listeners", c.max_listeners(), s.max_subscribers),
                ("max_nodes", c.max_nodes(), s.max_nodes),
            ] {
                if found < needed {
                    short.push(format!("{key} {found} (needs >= {needed})"));
                }
            }
            if !short.is_empty() {
                return Err(LinkError::Incompatible {
                    service: format!("{name} (event)"),
                    found: short.join(", "),
                    holders: compat::holders(&events, self.node.id()),
                    remedy: format!(
                        "stop them and open the event service with max_notifiers({}), \
                         max_listeners({}), max_nodes({}) (docs/outside-clients.md)",
                        s.max_publishers, s.max_subscribers, s.max_nodes
                    ),
                });
            }
        }
        Ok(())
    }

    pub fn settings(&self) -> &IpcSettings {
        &self.settings
    }

    pub(crate) fn node(&self) -> &Node<Srv> {
        &self.node
    }

    pub(crate) fn service_name(name: &str) -> Result<ServiceName, LinkError> {
        ServiceName::new(name).map_err(|e| LinkError::InvalidName {
            what: "service name",
            value: name.to_string(),
            source: Box::new(e),
        })
    }

    /// What every opener of the publish-subscribe link of payload `T` names (see
    /// [`crate::compat`]).
    pub(crate) fn needs_of<T: 'static>(s: &IpcSettings) -> PubSubNeeds {
        PubSubNeeds {
            buffer: s.subscriber_buffer,
            borrowed: s.subscriber_max_borrowed,
            history: Self::history_of::<T>(s),
            subscribers: s.max_subscribers,
            publishers: s.max_publishers,
            nodes: s.max_nodes,
        }
    }

    /// Opens (or creates) the publish-subscribe service `name`. iceoryx2 lets the first opener
    /// of a name create the service with its settings (see [`crate::compat`]): when the
    /// service exists with less than this link needs, the nodes of dead processes are removed
    /// (their service goes with them) and the open is tried once more; a service still held
    /// by a live process is refused with [`LinkError::Incompatible`], which says what differs,
    /// who holds it and how to open it instead.
    fn pubsub<T: Debug + ZeroCopySend + 'static>(
        &self,
        name: &str,
    ) -> Result<publish_subscribe::PortFactory<Srv, T, ()>, LinkError> {
        let needs = Self::needs_of::<T>(&self.settings);
        let service_name = Self::service_name(name)?;
        let open = || {
            self.node
                .service_builder(&service_name)
                .publish_subscribe::<T>()
                // No accepted frame may be lost: a full subscriber buffer makes the sender
                // wait (RetryUntilDelivered below) instead of overwriting the oldest frame.
                .enable_safe_overflow(false)
                .subscriber_max_buffer_size(needs.buffer)
                .subscriber_max_borrowed_samples(needs.borrowed)
                .history_size(needs.history)
                .max_subscribers(needs.subscribers)
                .max_publishers(needs.publishers)
                .max_nodes(needs.nodes)
                .open_or_create()
        };
        let first = match open() {
            Ok(service) => return Ok(service),
            Err(e) if compat::is_pubsub_mismatch(&e) => e,
            Err(e) => {
                return Err(LinkError::service(
                    name,
                    "open publish-subscribe service",
                    e,
                ));
            }
        };
        let removed = remove_dead_nodes_of(self.node.config()).unwrap_or(0);
        if removed > 0
            && let Ok(service) = open()
        {
            tracing::info!(
                service = name,
                dead_nodes = removed,
                "a stale service with other settings was left by a dead process: removed"
            );
            return Ok(service);
        }
        // Still there: a live process holds it. Open it without requirements to say what it is.
        let existing = self
            .node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .open();
        let (shortfalls, holders) = match &existing {
            Ok(service) => (
                needs.shortfalls(service.static_config()),
                compat::holders(service, self.node.id()),
            ),
            Err(_) => (Vec::new(), "a process that is still running".to_string()),
        };
        Err(compat::incompatible_pubsub(
            name,
            shortfalls,
            holders,
            &needs,
            format!("{first:?}"),
        ))
    }

    /// The history of a publish-subscribe service of payload `T`: `frame_history` (at most the
    /// buffer) for PerceptionFrame, 0 for the rest. Every process opening the service asks for
    /// the same, so the order they start in does not matter.
    fn history_of<T: 'static>(s: &IpcSettings) -> usize {
        if core::any::TypeId::of::<T>() == core::any::TypeId::of::<ipc_types::PerceptionFrame>() {
            s.frame_history.min(s.subscriber_buffer)
        } else {
            0
        }
    }

    fn event(&self, name: &str) -> Result<event::PortFactory<Srv>, LinkError> {
        let s = &self.settings;
        let service_name = Self::service_name(name)?;
        let open = || {
            self.node
                .service_builder(&service_name)
                .event()
                .max_notifiers(s.max_publishers)
                .max_listeners(s.max_subscribers)
                .max_nodes(s.max_nodes)
                .open_or_create()
        };
        let first = match open() {
            Ok(service) => return Ok(service),
            Err(e) if compat::is_event_mismatch(&e) => e,
            Err(e) => return Err(LinkError::service(name, "open event service", e)),
        };
        if remove_dead_nodes_of(self.node.config()).unwrap_or(0) > 0
            && let Ok(service) = open()
        {
            return Ok(service);
        }
        let holders = match self.node.service_builder(&service_name).event().open() {
            Ok(service) => compat::holders(&service, self.node.id()),
            Err(_) => "a process that is still running".to_string(),
        };
        Err(LinkError::Incompatible {
            service: format!("{name} (event)"),
            found: format!("{first:?}"),
            holders,
            remedy: format!(
                "stop them and open the event service with max_notifiers({}), \
                 max_listeners({}), max_nodes({}) (docs/outside-clients.md)",
                s.max_publishers, s.max_subscribers, s.max_nodes
            ),
        })
    }

    /// Publishers of pub-sub service `name` now, all processes (0 when nobody has opened it).
    /// Each stage creates its subscriber before its publisher, so a stage's output publisher
    /// says that its input subscriber is attached too, whoever else subscribes to the input.
    pub fn publisher_count<T: Debug + ZeroCopySend>(&self, name: &str) -> usize {
        self.port_counts::<T>(name).0
    }

    /// Subscribers connected to the publish-subscribe service `name` of payload `T` (opened,
    /// not created: 0 when nobody has opened it yet). The feed uses it at start-up to wait
    /// until every stage has attached before the first frame goes out.
    pub fn subscriber_count<T: Debug + ZeroCopySend>(&self, name: &str) -> usize {
        self.port_counts::<T>(name).1
    }

    /// (publishers, subscribers) of pub-sub service `name`, opened, not created: (0, 0) when
    /// nobody has opened it yet.
    fn port_counts<T: Debug + ZeroCopySend>(&self, name: &str) -> (usize, usize) {
        let Ok(service_name) = Self::service_name(name) else {
            return (0, 0);
        };
        match self
            .node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .open()
        {
            Ok(service) => {
                let c = service.dynamic_config();
                (c.number_of_publishers(), c.number_of_subscribers())
            }
            Err(_) => (0, 0),
        }
    }

    /// The sending end of link `name`.
    pub fn publisher<T: Debug + ZeroCopySend + Zeroable>(
        &self,
        name: &str,
    ) -> Result<LinkPublisher<T>, LinkError> {
        let service = self.pubsub::<T>(name)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .create()
            .map_err(|e| LinkError::service(name, "create publisher", e))?;
        let events = self.event(name)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| LinkError::service(name, "create notifier", e))?;
        Ok(LinkPublisher {
            name: name.to_string(),
            service,
            publisher,
            _events: events,
            notifier,
            short_sends: Cell::new(0),
            was_short: Cell::new(false),
        })
    }

    /// The receiving end of link `name`.
    pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
        &self,
        name: &str,
    ) -> Result<LinkSubscriber<T>, LinkError> {
        let service = self.pubsub::<T>(name)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(self.settings.subscriber_buffer)
            // exactly the link's own history, whatever a service created by another
            // process keeps (a restarted stage must not be handed old samples of the others)
            .history_request(Self::history_of::<T>(&self.settings))
            .create()
            .map_err(|e| LinkError::service(name, "create subscriber", e))?;
        let events = self.event(name)?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| LinkError::service(name, "create listener", e))?;
        Ok(LinkSubscriber {
            name: name.to_string(),
            service,
            subscriber,
            _events: events,
            listener,
            _not_send: PhantomData,
        })
    }
}

/// Removes the resources of the dead nodes of the domain of `config`; how many were removed.
fn remove_dead_nodes_of(config: &Config) -> Result<usize, iceoryx2::node::NodeListFailure> {
    let mut removed = 0;
    Node::<Srv>::list(config, |state| {
        if let NodeState::Dead(dead) = state
            && dead
                .blocking_remove_stale_resources(Duration::from_secs(1))
                .is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    })?;
    Ok(removed)
}

/// What [`Ipc::clean_domain`] found and removed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DomainCleanup {
    /// Nodes still alive (or not inspectable): the domain segment was kept.
    pub alive_nodes: usize,
    pub dead_nodes_removed: usize,
    pub removed_domain_segment: bool,
    /// Files of half-created nodes removed (see [`Ipc::clean_domain`]).
    pub stale_files_removed: usize,
}

/// Whether `name` is an iceoryx2 file of domain `prefix`: the prefix, then a 40-digit hex
/// service hash or the node files' `node` stem. The tail keeps domain `emoe_` from matching
/// the files of a domain `emoe_x_`.
fn is_domain_file(name: &str, prefix: &str) -> bool {
    let Some(rest) = name.strip_prefix(prefix) else {
        return false;
    };
    let hash = rest.len() > 40 && rest.as_bytes()[..40].iter().all(u8::is_ascii_hexdigit);
    hash || rest.starts_with("node.") || rest.starts_with("node_")
}

/// Removes the domain's files from /dev/shm and iceoryx2's root directory (and the node
/// directories they leave empty). Only called when no node of the domain is alive.
fn remove_domain_files(config: &Config, prefix: &str) -> usize {
    fn walk(dir: &std::path::Path, prefix: &str, removed: &mut usize, depth: usize) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            if path.is_dir() && depth > 0 {
                walk(&path, prefix, removed, depth - 1);
                // a node's directory (named by its numeric id) is empty once its files are
                // gone; remove_dir leaves a directory that still holds another domain's files
                let is_node_dir = e
                    .file_name()
                    .to_string_lossy()
                    .bytes()
                    .all(|b| b.is_ascii_digit());
                if is_node_dir {
                    let _ = std::fs::remove_dir(&path);
                }
            } else if is_domain_file(&e.file_name().to_string_lossy(), prefix)
                && std::fs::remove_file(&path).is_ok()
            {
                *removed += 1;
            }
        }
    }
    let mut removed = 0;
    walk(std::path::Path::new("/dev/shm"), prefix, &mut removed, 0);
    let root = config.global.root_path().to_string();
    walk(std::path::Path::new(&root), prefix, &mut removed, 3);
    removed
}

/// The sending end of a link: a publisher and the notifier that wakes the receivers.
pub struct LinkPublisher<T: Debug + ZeroCopySend + Zeroable + 'static> {
    name: String,
    service: publish_subscribe::PortFactory<Srv, T, ()>,
    publisher: Publisher<Srv, T, ()>,
    _events: event::PortFactory<Srv>,
    notifier: Notifier<Srv>,
    /// Sends that reached fewer subscribers than the service counted (see [`Loan::send`]).
    short_sends: Cell<u64>,
    was_short: Cell<bool>,
}

impl<T: Debug + ZeroCopySend + Zeroable + 'static> LinkPublisher<T> {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Connects subscribers that came since the last send now and hands them the link's
    /// history (a restarted stage gets the frames in flight), then wakes the receivers. A
    /// publisher otherwise does this at its next send, which a feed waiting for answers may
    /// not make.
    pub fn refresh_connections(&self) -> Result<(), LinkError> {
        self.publisher
            .update_connections()
            .map_err(|e| LinkError::service(&self.name, "connect to subscribers", e))?;
        self.announce()
    }

    /// Wakes the receivers without a sample (a stage that just came up tells the feed, which
    /// then refreshes its connections).
    pub fn announce(&self) -> Result<(), LinkError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| LinkError::service(&self.name, "notify", e))
    }

    /// Subscribers connected to this link now (all processes).
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Sends so far that reached fewer subscribers than the service counted: a sample lost for
    /// some subscriber (see [`Loan::send`]).
    pub fn short_sends(&self) -> u64 {
        self.short_sends.get()
    }

    /// Sends a copy of `value` until every subscriber the link counts has it (at most
    /// `timeout`), for a feed whose every message must arrive (the live inputs). A publisher
    /// blocks on a full buffer only once the subscriber has received from it; before that (the
    /// subscriber has not woken since this publisher appeared) a full buffer drops the sample
    /// and the send reaches fewer subscribers than the link has. Such a message is sent again,
    /// so none is lost; a subscriber that did get it sees it twice.
    pub fn send_copy_to_all(&self, value: &T, timeout: Duration) -> Result<(), LinkError>
    where
        T: Copy,
    {
        let give_up = std::time::Instant::now() + timeout;
        loop {
            let mut loan = self.loan_for_overwrite()?;
            *loan = *value;
            let delivered = loan.send()?;
            let subscribers = self.subscriber_count();
            if delivered >= subscribers {
                return Ok(());
            }
            if std::time::Instant::now() >= give_up {
                return Err(LinkError::service_stated(
                    &self.name,
                    "send to every subscriber",
                    format_args!("reached {delivered} of {subscribers} for {timeout:?}"),
                ));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Logs the start and the end of a run of sends that missed a subscriber: iceoryx2 does not
    /// report a sample it dropped for a receiver, only how many it reached.
    fn note_delivery(&self, delivered: usize) {
        let subscribers = self.subscriber_count();
        let short = delivered < subscribers;
        if short {
            self.short_sends.set(self.short_sends.get() + 1);
            if !self.was_short.get() {
                tracing::warn!(
                    link = %self.name,
                    delivered,
                    subscribers,
                    "a sample reached fewer subscribers than the link has: a subscriber that has \
                     not received since this publisher appeared and whose buffer is full (or one \
                     that is gone) misses it"
                );
            }
        } else if self.was_short.get() {
            tracing::info!(
                link = %self.name,
                short_sends = self.short_sends.get(),
                "every subscriber reached again"
            );
        }
        self.was_short.set(short);
    }

    /// Loans a sample in shared memory and zeroes it in place: the writer then fills what it
    /// uses and every other byte the receiver sees is zero. Costs one memset of `size_of::<T>()`.
    pub fn loan_zeroed(&self) -> Result<Loan<'_, T>, LinkError> {
        let mut uninit = self
            .publisher
            .loan_uninit()
            .map_err(|e| LinkError::service(&self.name, "loan", e))?;
        ipc_types::zeroed_in_place(uninit.payload_mut());
        // SAFETY: zeroed_in_place initialised every byte, and all-zero is a valid T (Zeroable).
        let sample = unsafe { uninit.assume_init() };
        Ok(Loan { sample, link: self })
    }

    /// Loans a sample without clearing it, for writers that overwrite every byte themselves
    /// (the tensorizer's contract). The slot holds the bytes of an earlier sample or the zeroes
    /// of a fresh segment; both are valid values of the contract's plain-data types, so handing
    /// out `&mut T` is sound, but stale values stay wherever the writer does not write.
    pub fn loan_for_overwrite(&self) -> Result<Loan<'_, T>, LinkError> {
        let uninit = self
            .publisher
            .loan_uninit()
            .map_err(|e| LinkError::service(&self.name, "loan", e))?;
        // SAFETY: the shared-memory data segment is zero-filled when created (ftruncate on a
        // POSIX shm object) and later only written with whole T values, so the bytes are
        // initialised; the Zeroable message types are arrays of integers and floats for which
        // every bit pattern is a valid value.
        let sample = unsafe { uninit.assume_init() };
        Ok(Loan { sample, link: self })
    }
}

/// A loaned sample being written in place. `send` publishes it and wakes the receivers;
/// dropping it unsent hands the slot back.
pub struct Loan<'a, T: Debug + ZeroCopySend + Zeroable + 'static> {
    sample: SampleMut<Srv, T, ()>,
    link: &'a LinkPublisher<T>,
}

impl<T: Debug + ZeroCopySend + Zeroable + 'static> Loan<'_, T> {
    /// Publishes the sample (no copy: receivers map the same memory) and notifies the
    /// listeners. Returns how many subscribers received it. That can be fewer than are
    /// connected without any error: iceoryx2 drops a sample for a subscriber whose buffer is
    /// full and whose end of the connection is not attached yet (it has not received since this
    /// publisher appeared; `docs/pipeline.md`, "When a sample can be lost"). Such a send is
    /// counted ([`LinkPublisher::short_sends`]) and the first of a run is logged.
    pub fn send(self) -> Result<usize, LinkError> {
        let link = self.link;
        let delivered = self
            .sample
            .send()
            .map_err(|e| LinkError::service(&link.name, "send", e))?;
        link.notifier
            .notify()
            .map_err(|e| LinkError::service(&link.name, "notify", e))?;
        link.note_delivery(delivered);
        Ok(delivered)
    }
}

impl<T: Debug + ZeroCopySend + Zeroable + 'static> Deref for Loan<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

impl<T: Debug + ZeroCopySend + Zeroable + 'static> DerefMut for Loan<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        self.sample.payload_mut()
    }
}

/// A received sample held in shared memory; dropping it hands the slot back to the publisher.
pub struct Received<T: Debug + ZeroCopySend + 'static> {
    sample: iceoryx2::sample::Sample<Srv, T, ()>,
}

impl<T: Debug + ZeroCopySend + 'static> Deref for Received<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

/// The receiving end of a link: a subscriber and the listener a WaitSet sleeps on.
pub struct LinkSubscriber<T: Debug + ZeroCopySend + 'static> {
    name: String,
    service: publish_subscribe::PortFactory<Srv, T, ()>,
    subscriber: Subscriber<Srv, T, ()>,
    _events: event::PortFactory<Srv>,
    listener: Listener<Srv>,
    // ipc::Service ports are single-threaded.
    _not_send: PhantomData<*const ()>,
}

impl<T: Debug + ZeroCopySend + 'static> LinkSubscriber<T> {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Publishers connected to this link now.
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// Subscribers connected to this link now, this one included.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Consumes the pending wake-ups, then hands every waiting sample to `handler` in order, as
    /// `&T` pointing into the shared-memory segment (no copy). Returns how many were handled.
    /// Consuming the events first means a sample sent during the drain leaves an event behind,
    /// so the next wait wakes for it instead of sleeping on it.
    pub fn drain(
        &self,
        mut handler: impl FnMut(&T) -> Result<(), LinkError>,
    ) -> Result<usize, LinkError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| LinkError::service(&self.name, "consume events", e))?;
        let mut handled = 0;
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| LinkError::service(&self.name, "receive", e))?;
            let Some(sample) = sample else {
                return Ok(handled);
            };
            handler(sample.payload())?;
            handled += 1;
        }
    }

    /// Attaches this end to every publisher of the link now. A publisher waits for a full
    /// receiver only once the receiver has attached (before, it drops instead of blocking on a
    /// port that may never read), and attaching otherwise happens lazily at the first receive;
    /// a stage calls this once its ports are up, before it reports ready.
    pub fn connect(&self) -> Result<(), LinkError> {
        self.subscriber
            .update_connections()
            .map_err(|e| LinkError::service(&self.name, "connect to publishers", e))
    }

    /// Takes the next waiting sample, keeping it in shared memory for as long as the returned
    /// [`Received`] lives (at most [`IpcSettings::subscriber_max_borrowed`] at a time): for a
    /// stage that must hold a frame until its answer comes (the safety stage), without a copy.
    /// Consume the wake-ups with [`LinkSubscriber::consume_events`] first.
    pub fn take(&self) -> Result<Option<Received<T>>, LinkError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| LinkError::service(&self.name, "receive", e))?;
        Ok(sample.map(|sample| Received { sample }))
    }

    /// Consumes the pending wake-ups (before taking samples with [`LinkSubscriber::take`]).
    pub fn consume_events(&self) -> Result<(), LinkError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| LinkError::service(&self.name, "consume events", e))?;
        Ok(())
    }

    pub(crate) fn listener(&self) -> &Listener<Srv> {
        &self.listener
    }
}

#[cfg(test)]
mod tests {
    use super::is_domain_file;

    #[test]
    fn domain_files_are_told_apart_from_a_longer_prefix() {
        let hash = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        assert!(is_domain_file(
            &format!("emoe_{hash}_node.0_10_0.global_mgmt"),
            "emoe_"
        ));
        assert!(is_domain_file("emoe_node.details", "emoe_"));
        assert!(!is_domain_file(&format!("emoe_x_{hash}_1.data"), "emoe_"));
        assert!(is_domain_file(&format!("emoe_x_{hash}_1.data"), "emoe_x_"));
        assert!(!is_domain_file("other", "emoe_"));
    }
}
