//! The link layer against real iceoryx2 shared memory: zero copy, no loss under back-pressure,
//! deadline wake-ups, and nothing left in /dev/shm afterwards. Each test has its own prefix, so
//! they run in parallel without seeing each other's services.

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use ipc_link::{Ipc, IpcSettings, LinkError, LoopControl, LoopExit, mapping_of, run_event_loop};
use ipc_types::{SafeTrajectory, monotonic_ns};

fn unique_prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "emoetest_{tag}_{}_{}_",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

fn shm_files_with(prefix: &str) -> Vec<String> {
    let mut found = Vec::new();
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        collect(std::path::Path::new(dir), prefix, &mut found);
    }
    found
}

fn collect(dir: &std::path::Path, prefix: &str, found: &mut Vec<String>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        if path.is_dir() {
            collect(&path, prefix, found);
        } else if e.file_name().to_string_lossy().contains(prefix) {
            found.push(path.display().to_string());
        }
    }
}

fn assert_domain_gone(settings: &IpcSettings) {
    let cleanup = Ipc::clean_domain(settings).expect("clean domain");
    assert_eq!(cleanup.alive_nodes, 0);
    let left = shm_files_with(&settings.prefix);
    assert!(left.is_empty(), "left behind after a clean stop: {left:?}");
}

#[test]
fn received_sample_is_the_publishers_shared_memory_and_nothing_is_left_behind() {
    let prefix = unique_prefix("zc");
    let settings = IpcSettings::default().with_prefix(&prefix);
    {
        let tx_ipc = Ipc::open(&settings, "tx").expect("node");
        let rx_ipc = Ipc::open(&settings, "rx").expect("node");
        let publisher = tx_ipc
            .publisher::<SafeTrajectory>("test/zero_copy")
            .expect("publisher");
        let subscriber = rx_ipc
            .subscriber::<SafeTrajectory>("test/zero_copy")
            .expect("subscriber");

        let mut loan = publisher.loan_zeroed().expect("loan");
        loan.header.frame_id = 7;
        loan.points[5][0] = 1.5;
        let written_at = &*loan as *const SafeTrajectory as usize;
        let written_map = mapping_of(written_at).expect("loan is mapped");
        assert_eq!(loan.send().expect("send"), 1, "one subscriber received it");

        let mut seen = Vec::new();
        subscriber
            .drain(|plan| {
                seen.push((
                    plan.header.frame_id,
                    plan.points[5][0],
                    plan as *const SafeTrajectory as usize,
                ));
                Ok(())
            })
            .expect("drain");
        assert_eq!(seen.len(), 1);
        let (frame_id, value, read_at) = seen[0];
        assert_eq!((frame_id, value), (7, 1.5));
        let read_map = mapping_of(read_at).expect("sample is mapped");
        let path = read_map
            .path
            .clone()
            .expect("a file-backed mapping, not heap");
        let path_text = path.display().to_string();
        assert!(
            path_text.starts_with("/dev/shm/") && path_text.contains(&prefix),
            "received sample lives in {path_text}, not in this test's shared memory"
        );
        // Same file, same offset: the receiver reads the very bytes the writer wrote.
        assert_eq!(written_map.path, read_map.path);
        assert_eq!(
            written_map.file_offset_of(written_at),
            read_map.file_offset_of(read_at)
        );
        assert!(
            !shm_files_with(&prefix).is_empty(),
            "services exist while the ports live"
        );
    }
    assert_domain_gone(&settings);
}

#[test]
fn full_buffers_make_the_sender_wait_and_no_sample_is_lost() {
    const FRAMES: u64 = 60;
    let prefix = unique_prefix("bp");
    let settings = IpcSettings {
        subscriber_buffer: 2,
        ..IpcSettings::default().with_prefix(&prefix)
    };
    let rx_ipc = Ipc::open(&settings, "rx").expect("node");
    let subscriber = rx_ipc
        .subscriber::<SafeTrajectory>("test/backpressure")
        .expect("subscriber");
    let tx_settings = settings.clone();
    let (publisher_up_tx, publisher_up) = std::sync::mpsc::channel::<()>();
    let (connected_tx, connected) = std::sync::mpsc::channel::<()>();
    // ipc::Service ports stay on the thread that made them: the sender builds its own node.
    let sender = std::thread::spawn(move || -> Result<(), LinkError> {
        let ipc = Ipc::open(&tx_settings, "tx")?;
        let publisher = ipc.publisher::<SafeTrajectory>("test/backpressure")?;
        publisher_up_tx.send(()).map_err(LinkError::handler)?;
        // A sender only waits for receivers that have attached their end of the connection;
        // before that a full buffer is dropped (iceoryx2 will not deadlock on a stranger).
        connected.recv().map_err(LinkError::handler)?;
        for id in 1..=FRAMES {
            let mut loan = publisher.loan_zeroed()?;
            loan.header.frame_id = id;
            loan.send()?;
        }
        Ok(())
    });
    publisher_up.recv().expect("publisher created");
    subscriber.connect().expect("connect");
    connected_tx.send(()).expect("sender waits");
    let mut received = Vec::new();
    let give_up_ns = monotonic_ns() + 20_000_000_000;
    let exit = run_event_loop(
        &[&subscriber],
        || Some(give_up_ns),
        |wake| {
            if wake.deadline_passed {
                return Ok(LoopControl::Stop);
            }
            subscriber.drain(|s| {
                received.push(s.header.frame_id);
                Ok(())
            })?;
            Ok(if received.len() as u64 == FRAMES {
                LoopControl::Stop
            } else {
                LoopControl::Continue
            })
        },
    )
    .expect("loop");
    assert_eq!(exit, LoopExit::Stopped);
    sender.join().expect("sender thread").expect("sender");
    drop(subscriber);
    drop(rx_ipc);
    assert_domain_gone(&settings);
    let expected: Vec<u64> = (1..=FRAMES).collect();
    assert_eq!(received, expected, "every frame exactly once, in order");
}

#[test]
fn the_loop_wakes_at_the_callers_deadline_without_data() {
    let prefix = unique_prefix("dl");
    let settings = IpcSettings::default().with_prefix(&prefix);
    let ipc = Ipc::open(&settings, "rx").expect("node");
    let subscriber = ipc
        .subscriber::<SafeTrajectory>("test/deadline")
        .expect("subscriber");
    let deadline_ns = monotonic_ns() + 20_000_000;
    let mut wakes = Vec::new();
    let exit = run_event_loop(
        &[&subscriber],
        || Some(deadline_ns),
        |wake| {
            wakes.push((wake.deadline_passed, wake.has_data(0), monotonic_ns()));
            Ok(if wake.deadline_passed {
                LoopControl::Stop
            } else {
                LoopControl::Continue
            })
        },
    )
    .expect("loop");
    assert_eq!(exit, LoopExit::Stopped);
    drop(subscriber);
    drop(ipc);
    assert_domain_gone(&settings);
    let &(passed, data, at_ns) = wakes.last().expect("woke at least once");
    assert!(passed && !data);
    assert!(at_ns >= deadline_ns, "never wakes before the deadline");
}

#[test]
fn a_bad_prefix_is_refused_with_its_key() {
    let settings = IpcSettings::default().with_prefix("no/slashes");
    let err = match Ipc::open(&settings, "x") {
        Ok(_) => panic!("a prefix with '/' must be refused"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("ipc.prefix"), "{err}");
}

#[test]
fn a_control_request_is_held_until_answered_and_the_client_wakes_for_the_reply() {
    use ipc_types::{ControlRequest, ControlResponse, control_kind};
    let prefix = unique_prefix("ctl");
    let settings = IpcSettings::default().with_prefix(&prefix);
    {
        let server_ipc = Ipc::open(&settings, "server").expect("node");
        let client_ipc = Ipc::open(&settings, "client").expect("node");
        let server = server_ipc
            .control_server::<ControlRequest, ControlResponse>("test/control")
            .expect("server");
        let client = client_ipc
            .control_client::<ControlRequest, ControlResponse>("test/control")
            .expect("client");
        assert_eq!(client.server_count(), 1);
        let pending = client
            .send(|r| *r = ControlRequest::status())
            .expect("send");
        // the server wakes in its loop for the request and holds it over several wakes
        let mut held = None;
        let exit = run_event_loop(
            &[&server],
            || Some(monotonic_ns() + 5_000_000_000),
            |wake| {
                assert!(wake.has_data(0), "woken by the request, not the timeout");
                server.consume_events()?;
                held = server.take()?;
                Ok(LoopControl::Stop)
            },
        )
        .expect("loop");
        assert_eq!(exit, LoopExit::Stopped);
        let held = held.expect("a request");
        assert_eq!(held.kind, control_kind::STATUS);
        assert!(held.client_connected());
        assert!(pending.try_take().expect("poll").is_none(), "no reply yet");
        assert!(server.take().expect("take").is_none(), "one request only");
        assert!(
            server
                .reply(held, |resp| {
                    resp.kind = control_kind::STATUS;
                    resp.frames = 42;
                })
                .expect("reply")
        );
        let reply = client
            .wait(&pending, Duration::from_secs(5))
            .expect("the reply arrives");
        assert_eq!((reply.kind, reply.frames), (control_kind::STATUS, 42));
        assert_eq!(reply.swaps, 0, "the rest of the reply is zeroed");

        // a request the server drops unanswered: the client is told, not left waiting
        let pending = client.send(|r| r.kind = 99).expect("send");
        let dropped = server.take().expect("take").expect("the second request");
        drop(dropped);
        let err = client
            .wait(&pending, Duration::from_secs(5))
            .expect_err("no reply");
        assert!(err.chain().contains("without a reply"), "{}", err.chain());
    }
    assert_domain_gone(&settings);
}

/// The loopback test once saw a slow extra subscriber miss frames 5-32 although the links use no
/// safe overflow and `RetryUntilDelivered`. This is the exact condition: iceoryx2's blocking send
/// waits on a full subscriber buffer only while *both* ends of the connection are attached
/// (`iceoryx2-cal` `zero_copy_connection/common.rs`, `blocking_send`: `is_connected()` or
/// `NoConnectedReceiverAndBufferIsFull`). A subscriber attaches its end when it receives (or
/// calls `connect()`) after the publisher appeared; until then the publisher fills its buffer and
/// drops the rest for it, reporting the drop only as a smaller delivery count.
#[test]
fn a_subscriber_that_has_not_received_since_the_publisher_appeared_loses_what_overflows() {
    const FRAMES: u64 = 12;
    let prefix = unique_prefix("unattached");
    let settings = IpcSettings::default().with_prefix(&prefix);
    let buffer = settings.subscriber_buffer as u64;
    {
        let rx_ipc = Ipc::open(&settings, "rx").expect("node");
        // the subscriber exists before the publisher (an observer started first) ...
        let subscriber = rx_ipc
            .subscriber::<SafeTrajectory>("test/unattached")
            .expect("subscriber");
        let tx_ipc = Ipc::open(&settings, "tx").expect("node");
        let publisher = tx_ipc
            .publisher::<SafeTrajectory>("test/unattached")
            .expect("publisher");
        // ... and is slow: it does not receive while the publisher sends
        let mut delivered = Vec::new();
        for id in 1..=FRAMES {
            let mut loan = publisher.loan_zeroed().expect("loan");
            loan.header.frame_id = id;
            delivered.push(loan.send().expect("send never fails for it"));
        }
        let mut received = Vec::new();
        subscriber
            .drain(|s| {
                received.push(s.header.frame_id);
                Ok(())
            })
            .expect("drain");
        assert_eq!(
            received,
            (1..=buffer).collect::<Vec<_>>(),
            "the buffer's worth arrives, the rest is dropped"
        );
        let mut expected = vec![1; buffer as usize];
        expected.resize(FRAMES as usize, 0);
        assert_eq!(delivered, expected, "send reports each drop as 0 receivers");
        assert_eq!(publisher.short_sends(), FRAMES - buffer);

        // once it has received (attached), a full buffer makes the sender wait again: nothing
        // more is lost (shown for a slow receiver below)
        let mut loan = publisher.loan_zeroed().expect("loan");
        loan.header.frame_id = FRAMES + 1;
        assert_eq!(loan.send().expect("send"), 1);
    }
    assert_domain_gone(&settings);
}

/// A deliberately slow subscriber beside a fast one, both attached before the first sample (what
/// `LinkSubscriber::connect` and the first receive do): the publisher waits for the slow one's
/// buffer, and both receive every frame exactly once, in order.
#[test]
fn a_slow_subscriber_that_has_attached_loses_nothing() {
    const FRAMES: u64 = 40;
    let prefix = unique_prefix("slow");
    let settings = IpcSettings::default().with_prefix(&prefix);
    let (tx_up, tx_is_up) = std::sync::mpsc::channel::<()>();
    let (go_tx, go) = std::sync::mpsc::channel::<()>();
    let tx_settings = settings.clone();
    let sender = std::thread::spawn(move || -> Result<u64, LinkError> {
        let ipc = Ipc::open(&tx_settings, "tx")?;
        let publisher = ipc.publisher::<SafeTrajectory>("test/slow")?;
        tx_up.send(()).map_err(LinkError::handler)?;
        go.recv().map_err(LinkError::handler)?;
        for id in 1..=FRAMES {
            let mut loan = publisher.loan_zeroed()?;
            loan.header.frame_id = id;
            loan.send()?;
        }
        Ok(publisher.short_sends())
    });
    let receiver = |name: &'static str, pause: Duration| {
        let settings = settings.clone();
        let (ready_tx, ready) = std::sync::mpsc::channel::<()>();
        let (attach_tx, attach) = std::sync::mpsc::channel::<()>();
        let handle = std::thread::spawn(move || -> Result<Vec<u64>, LinkError> {
            let ipc = Ipc::open(&settings, name)?;
            let subscriber = ipc.subscriber::<SafeTrajectory>("test/slow")?;
            ready_tx.send(()).map_err(LinkError::handler)?;
            attach.recv().map_err(LinkError::handler)?;
            subscriber.connect()?;
            ready_tx.send(()).map_err(LinkError::handler)?;
            let mut got = Vec::new();
            let give_up_ns = monotonic_ns() + 60_000_000_000;
            run_event_loop(
                &[&subscriber],
                || Some(give_up_ns),
                |wake| {
                    if wake.deadline_passed {
                        return Ok(LoopControl::Stop);
                    }
                    subscriber.drain(|s| {
                        got.push(s.header.frame_id);
                        // the deliberately slow consumer: it holds the sample a while
                        std::thread::sleep(pause);
                        Ok(())
                    })?;
                    Ok(if got.len() as u64 >= FRAMES {
                        LoopControl::Stop
                    } else {
                        LoopControl::Continue
                    })
                },
            )?;
            Ok(got)
        });
        (handle, ready, attach_tx)
    };
    let (fast, fast_ready, fast_attach) = receiver("fast", Duration::ZERO);
    let (slow, slow_ready, slow_attach) = receiver("slow", Duration::from_millis(15));
    fast_ready.recv().expect("fast subscriber up");
    slow_ready.recv().expect("slow subscriber up");
    tx_is_up.recv().expect("publisher up");
    fast_attach.send(()).expect("attach");
    slow_attach.send(()).expect("attach");
    fast_ready.recv().expect("fast attached");
    slow_ready.recv().expect("slow attached");
    go_tx.send(()).expect("go");
    let short = sender.join().expect("sender thread").expect("sender");
    let expected: Vec<u64> = (1..=FRAMES).collect();
    assert_eq!(fast.join().expect("fast").expect("fast loop"), expected);
    assert_eq!(slow.join().expect("slow").expect("slow loop"), expected);
    assert_eq!(short, 0, "no send missed a subscriber");
    assert_domain_gone(&settings);
}

/// A subscriber that connects after samples were sent gets only what the link's history keeps
/// (`[ipc].frame_history`, PerceptionFrame only); the other links keep none.
#[test]
fn a_late_subscriber_gets_only_the_history() {
    use ipc_types::PerceptionFrame;
    let prefix = unique_prefix("late");
    let settings = IpcSettings::default().with_prefix(&prefix);
    {
        let tx_ipc = Ipc::open(&settings, "tx").expect("node");
        let frames = tx_ipc
            .publisher::<PerceptionFrame>("test/late_frames")
            .expect("publisher");
        let plans = tx_ipc
            .publisher::<SafeTrajectory>("test/late_plans")
            .expect("publisher");
        for id in 1..=5 {
            let mut loan = frames.loan_zeroed().expect("loan");
            loan.header.frame_id = id;
            loan.send().expect("send");
            let mut loan = plans.loan_zeroed().expect("loan");
            loan.header.frame_id = id;
            loan.send().expect("send");
        }
        let rx_ipc = Ipc::open(&settings, "rx").expect("node");
        let frame_sub = rx_ipc
            .subscriber::<PerceptionFrame>("test/late_frames")
            .expect("subscriber");
        let plan_sub = rx_ipc
            .subscriber::<SafeTrajectory>("test/late_plans")
            .expect("subscriber");
        frames.refresh_connections().expect("hand over the history");
        plans.refresh_connections().expect("connect");
        let mut got_frames = Vec::new();
        frame_sub
            .drain(|f| {
                got_frames.push(f.header.frame_id);
                Ok(())
            })
            .expect("drain");
        let mut got_plans = Vec::new();
        plan_sub
            .drain(|p| {
                got_plans.push(p.header.frame_id);
                Ok(())
            })
            .expect("drain");
        assert_eq!(got_frames, vec![3, 4, 5], "frame_history = 3");
        assert!(got_plans.is_empty(), "{got_plans:?}");
    }
    assert_domain_gone(&settings);
}

/// A foreign client that created a link's service first with iceoryx2's own defaults (safe
/// overflow on, buffer 2, 2 borrowed samples) and still holds it: the link refuses with one line
/// that names the service, what differs, who holds it and the settings to use. Once the client
/// is gone the link opens.
#[test]
fn a_service_held_by_a_client_with_other_settings_is_refused_with_what_to_do() {
    use iceoryx2::prelude::*;
    let prefix = unique_prefix("foreign");
    let settings = IpcSettings::default().with_prefix(&prefix);
    {
        let mut config = Config::default();
        config.global.prefix = FileName::new(prefix.as_bytes()).expect("prefix");
        let node = NodeBuilder::new()
            .name(&NodeName::new("foreign-controller").expect("name"))
            .config(&config)
            .create::<ipc::Service>()
            .expect("foreign node");
        let service = node
            .service_builder(&ServiceName::new("test/foreign").expect("name"))
            .publish_subscribe::<SafeTrajectory>()
            .open_or_create()
            .expect("the foreign client creates the service");
        let _sub = service.subscriber_builder().create().expect("subscriber");

        let ipc = Ipc::open(&settings, "safety").expect("node");
        let err = match ipc.publisher::<SafeTrajectory>("test/foreign") {
            Ok(_) => panic!("a service with safe overflow on must be refused"),
            Err(e) => e.to_string(),
        };
        for part in [
            "\"test/foreign\"",
            "enable_safe_overflow true",
            "subscriber_max_buffer_size 2 (needs >= 4)",
            "subscriber_max_borrowed_samples 2 (needs >= 4)",
            "node \"foreign-controller\"",
            "subscriber_max_borrowed_samples(4)",
            "docs/outside-clients.md",
        ] {
            assert!(err.contains(part), "{part:?} missing from: {err}");
        }
        assert!(!err.contains('\n'), "one line: {err}");
        assert!(
            !err.contains("\"safety\""),
            "names itself as a holder: {err}"
        );
    }
    // the client has gone (its node dropped): the link creates the service with its settings
    {
        let ipc = Ipc::open(&settings, "safety").expect("node");
        let _publisher = ipc
            .publisher::<SafeTrajectory>("test/foreign")
            .expect("opens once the foreign client is gone");
    }
    assert_domain_gone(&settings);
}

/// A client that uses `config/iceoryx2.toml` and names no setting creates the services with the
/// pipeline's own values (the file's `[defaults.publish-subscribe]`), so every stage opens them.
#[test]
fn a_client_with_the_shipped_config_defaults_fits_every_link() {
    use iceoryx2::prelude::*;
    use ipc_types::{FeatureTensors, PerceptionFrame, PlanCandidates};
    let prefix = unique_prefix("defaults");
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let planner =
        ipc_link::PlannerConfig::load(&shipped.join("planner.toml")).expect("planner.toml");
    let settings = planner.ipc_for(Some(&prefix));
    let path = settings
        .iceoryx2_config
        .clone()
        .expect("planner.toml names iceoryx2.toml");
    let text = std::fs::read_to_string(&path).expect("iceoryx2.toml");
    let mut config: Config = toml::from_str(&text).expect("iceoryx2.toml parses");
    config.global.prefix = FileName::new(prefix.as_bytes()).expect("prefix");
    {
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .expect("client node");
        let open = |name: &str| ServiceName::new(name).expect("name");
        let frames = node
            .service_builder(&open("t/frames"))
            .publish_subscribe::<PerceptionFrame>()
            .open_or_create()
            .expect("frames");
        let tensors = node
            .service_builder(&open("t/tensors"))
            .publish_subscribe::<FeatureTensors>()
            .open_or_create()
            .expect("tensors");
        let candidates = node
            .service_builder(&open("t/candidates"))
            .publish_subscribe::<PlanCandidates>()
            .open_or_create()
            .expect("candidates");
        let plans = node
            .service_builder(&open("t/plans"))
            .publish_subscribe::<SafeTrajectory>()
            .open_or_create()
            .expect("plans");
        let _events = node
            .service_builder(&open("t/plans"))
            .event()
            .open_or_create()
            .expect("plan events");
        let _subs = (
            frames.subscriber_builder().create().expect("sub"),
            tensors.subscriber_builder().create().expect("sub"),
            candidates.subscriber_builder().create().expect("sub"),
            plans.subscriber_builder().create().expect("sub"),
        );
        let ipc = Ipc::open(&settings, "stage").expect("node");
        ipc.publisher::<PerceptionFrame>("t/frames")
            .expect("frames opens");
        ipc.subscriber::<PerceptionFrame>("t/frames")
            .expect("frames opens");
        ipc.publisher::<FeatureTensors>("t/tensors")
            .expect("tensors opens");
        ipc.publisher::<PlanCandidates>("t/candidates")
            .expect("candidates opens");
        ipc.publisher::<SafeTrajectory>("t/plans")
            .expect("plans opens");
        ipc.subscriber::<SafeTrajectory>("t/plans")
            .expect("plans opens");
    }
    assert_domain_gone(&settings);
}
