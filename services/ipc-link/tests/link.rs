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
        assert!(err.to_string().contains("without a reply"), "{err}");
    }
    assert_domain_gone(&settings);
}
