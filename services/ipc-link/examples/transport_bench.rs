//! The transport measured against the alternative (issue 14): the pipeline's four messages sent
//! between two processes over iceoryx2 (zero-copy, the links the stages use: the publisher
//! copies the message into the loan, the subscriber reads it in place after the WaitSet wakes
//! it; `iceoryx2-inplace`: the producer wrote the message into the loan as it built it, as
//! the stages do, so only the header is written per message), over a Unix-domain socket with bincode serialisation (each field encoded, written,
//! read, decoded into a message), and over the same socket with the raw bytes (no
//! serialisation: the floor of any socket design). At 10, 100 and 1000 Hz; per message the
//! latency from the publisher starting the send to the subscriber holding a usable message, and
//! the CPU time both sides spent on it (thread CPU clocks, waiting excluded).
//!
//! ```text
//! cargo run --release -p ipc-link --example transport_bench -- --out docs/results/transport
//! ```
//! (`scripts/bench-transport.sh`). The parent process publishes; it starts itself again as the
//! subscriber (`--role subscriber`) for every case.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ipc_link::{Ipc, LoopControl, PlannerConfig, run_event_loop};
use ipc_types::prelude::*;
use ipc_types::{PrimitiveRun, ZeroCopySend, monotonic_ns, primitive_runs};

const MESSAGES: [&str; 4] = [
    "PerceptionFrame",
    "FeatureTensors",
    "PlanCandidates",
    "SafeTrajectory",
];
const TRANSPORTS: [&str; 4] = ["iceoryx2-inplace", "iceoryx2", "uds-bincode", "uds-raw"];

fn usage() -> ! {
    eprintln!(
        "usage: transport_bench [--out DIR] [--config planner.toml] [--seconds S] [--rates 10,100,1000] \
         [--max-messages N]"
    );
    std::process::exit(2)
}

/// CPU time of the calling thread, ns.
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec it is given.
    unsafe {
        libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The bytes of a message. The message types are `repr(C)` plain data (`Zeroable`), built
/// zeroed, so every byte, padding included, is initialised.
fn bytes_of<T: Zeroable>(m: &T) -> &[u8] {
    // SAFETY: see above; the slice lives as long as the borrow of `m`.
    unsafe { std::slice::from_raw_parts((m as *const T).cast::<u8>(), size_of::<T>()) }
}

fn bytes_of_mut<T: Zeroable>(m: &mut T) -> &mut [u8] {
    // SAFETY: every bit pattern is a valid value of these plain-data types.
    unsafe { std::slice::from_raw_parts_mut((m as *mut T).cast::<u8>(), size_of::<T>()) }
}

/// bincode, field by field over the contract's layout (fixed-width little-endian integers and
/// floats, as a serde-derived encoder of these structs would write them).
struct Bincode {
    runs: Vec<PrimitiveRun>,
}

const CFG: bincode::config::Configuration<bincode::config::LittleEndian, bincode::config::Fixint> =
    bincode::config::standard().with_fixed_int_encoding();

macro_rules! each {
    ($ty:expr, $mac:ident) => {
        match $ty {
            "u8" => $mac!(u8),
            "i8" => $mac!(i8),
            "u16" => $mac!(u16),
            "i16" => $mac!(i16),
            "u32" => $mac!(u32),
            "i32" => $mac!(i32),
            "f32" => $mac!(f32),
            "u64" => $mac!(u64),
            "i64" => $mac!(i64),
            "f64" => $mac!(f64),
            other => panic!("primitive {other}"),
        }
    };
}

impl Bincode {
    fn new(message: &str) -> Self {
        Self {
            runs: primitive_runs(message).expect("a message of the contract"),
        }
    }

    /// Encodes `src` into `out` (cleared first).
    fn encode(&self, src: &[u8], out: &mut Vec<u8>) {
        out.clear();
        for r in &self.runs {
            macro_rules! enc {
                ($t:ty) => {{
                    const N: usize = size_of::<$t>();
                    for i in 0..r.count {
                        let at = r.offset + i * N;
                        let mut raw = [0u8; N];
                        raw.copy_from_slice(&src[at..at + N]);
                        let v = <$t>::from_ne_bytes(raw);
                        bincode::encode_into_std_write(v, out, CFG).expect("encode");
                    }
                }};
            }
            each!(r.ty.as_str(), enc);
        }
    }

    /// Decodes `input` into `dst`; returns the bytes read.
    fn decode(&self, input: &[u8], dst: &mut [u8]) -> usize {
        let mut pos = 0;
        for r in &self.runs {
            macro_rules! dec {
                ($t:ty) => {{
                    const N: usize = size_of::<$t>();
                    for i in 0..r.count {
                        let (v, used): ($t, usize) =
                            bincode::decode_from_slice(&input[pos..], CFG).expect("decode");
                        pos += used;
                        let at = r.offset + i * N;
                        dst[at..at + N].copy_from_slice(&v.to_ne_bytes());
                    }
                }};
            }
            each!(r.ty.as_str(), dec);
        }
        pos
    }
}

/// The body every message carries (after its header): fixed-width encodings cost the same
/// whatever the values are; the subscriber checks the first message against it.
/// (The trailing bytes that round a message to its alignment stay zero: no encoder carries
/// them.)
fn fill_body(bytes: &mut [u8], message: &str) {
    let end = primitive_runs(message)
        .and_then(|r| {
            r.last()
                .map(|l| l.offset + l.count * ipc_types::primitive_size(&l.ty).unwrap_or(0))
        })
        .unwrap_or(bytes.len());
    for (i, b) in bytes[..end]
        .iter_mut()
        .enumerate()
        .skip(size_of::<Header>())
    {
        *b = (i % 7) as u8;
    }
}

/// Whether `bytes` carry that body and frame id `k + 1` (no message lost or reordered).
fn check(bytes: &[u8], k: usize, message: &str) {
    assert_eq!(
        header_of(bytes).frame_id,
        k as u64 + 1,
        "message {k} out of order"
    );
    if k == 0 {
        let mut want = bytes.to_vec();
        fill_body(&mut want, message);
        assert!(want == bytes, "the body arrived changed");
    }
}

/// What the subscriber reports for one case.
#[derive(serde::Serialize, serde::Deserialize, Debug)]
struct SubReport {
    latency_ns: Vec<u64>,
    cpu_ns: u64,
    wire_bytes: usize,
}

fn header_mut<'a, T: Zeroable>(m: &'a mut T, message: &str) -> &'a mut Header {
    // every message starts with its Header (the contract's layout: field 0 at offset 0)
    debug_assert!(
        ipc_types::layouts()
            .iter()
            .find(|s| s.name == message)
            .is_some_and(|s| s.fields[0].ty == "Header" && s.fields[0].offset == 0)
    );
    // SAFETY: as above, and Header is the first field of a repr(C) struct.
    unsafe { &mut *(m as *mut T).cast::<Header>() }
}

fn header_of(bytes: &[u8]) -> Header {
    // SAFETY: bytes start with a Header (see header_mut); read unaligned as a copy.
    unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<Header>()) }
}

// ---- the subscriber side -------------------------------------------------------------------

fn subscriber<T: Zeroable + core::fmt::Debug + ZeroCopySend + 'static>(
    transport: &str,
    message: &str,
    count: usize,
    config: &Path,
    prefix: &str,
    socket: &Path,
) -> SubReport {
    let mut latency = Vec::with_capacity(count);
    let mut cpu = 0u64;
    let mut wire = 0usize;
    match transport {
        "iceoryx2" | "iceoryx2-inplace" => {
            let cfg = PlannerConfig::load(config).expect("config");
            let settings = cfg.ipc_for(Some(prefix));
            let ipc = Ipc::open(&settings, "bench_sub").expect("node");
            let sub = ipc
                .subscriber::<T>(&format!("bench/{message}"))
                .expect("subscriber");
            sub.connect().expect("connect");
            println!("ready");
            std::io::stdout().flush().expect("stdout");
            wire = size_of::<T>();
            run_event_loop(
                &[&sub],
                || None,
                |_| {
                    sub.consume_events()?;
                    loop {
                        let c0 = thread_cpu_ns();
                        let Some(sample) = sub.take()? else { break };
                        // the message is usable in place: read its header
                        let sent = header_of(bytes_of(&*sample)).stamps[0].published_ns;
                        let now = monotonic_ns();
                        cpu += thread_cpu_ns() - c0;
                        check(bytes_of(&*sample), latency.len(), message);
                        drop(sample);
                        latency.push(now.saturating_sub(sent));
                    }
                    Ok(if latency.len() >= count {
                        LoopControl::Stop
                    } else {
                        LoopControl::Continue
                    })
                },
            )
            .expect("event loop");
        }
        "uds-bincode" | "uds-raw" => {
            let listener = UnixListener::bind(socket).expect("bind");
            println!("ready");
            std::io::stdout().flush().expect("stdout");
            let (mut stream, _) = listener.accept().expect("accept");
            let codec = Bincode::new(message);
            let mut msg = T::boxed_zeroed();
            let mut buf = vec![0u8; 2 * size_of::<T>() + 64];
            for _ in 0..count {
                let mut len = [0u8; 4];
                // the wait for the next message is not CPU spent on it: the clock starts once
                // its length prefix is in
                stream.read_exact(&mut len).expect("length");
                let c0 = thread_cpu_ns();
                let n = u32::from_le_bytes(len) as usize;
                stream.read_exact(&mut buf[..n]).expect("payload");
                let dst = bytes_of_mut(&mut *msg);
                if transport == "uds-raw" {
                    dst.copy_from_slice(&buf[..n]);
                } else {
                    let used = codec.decode(&buf[..n], dst);
                    assert_eq!(used, n, "decoded every byte");
                }
                let sent = header_mut(&mut *msg, message).stamps[0].published_ns;
                let now = monotonic_ns();
                cpu += thread_cpu_ns() - c0;
                check(bytes_of(&*msg), latency.len(), message);
                latency.push(now.saturating_sub(sent));
                wire = n;
            }
        }
        other => panic!("transport {other}"),
    }
    SubReport {
        latency_ns: latency,
        cpu_ns: cpu,
        wire_bytes: wire,
    }
}

// ---- the publisher side --------------------------------------------------------------------

struct Case<'a> {
    transport: &'a str,
    message: &'a str,
    rate_hz: u32,
    count: usize,
}

#[derive(serde::Serialize)]
struct CaseResult {
    transport: String,
    message: String,
    rate_hz: u32,
    messages: usize,
    message_bytes: usize,
    wire_bytes: usize,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    publisher_cpu_us_per_message: f64,
    subscriber_cpu_us_per_message: f64,
}

/// Nearest rank (`ipc_types::latency`) of nanosecond samples, in microseconds.
fn nearest_rank(sorted: &[u64], q: f64) -> f64 {
    ipc_types::latency::nearest_rank(sorted, q).map_or(f64::NAN, |ns| ns as f64 / 1e3)
}

fn publish<T: Zeroable + core::fmt::Debug + ZeroCopySend + 'static>(
    case: &Case,
    config: &Path,
    prefix: &str,
    socket: &Path,
) -> CaseResult {
    let _ = std::fs::remove_file(socket);
    let mut child = Command::new(std::env::current_exe().expect("this binary"))
        .args(["--role", "subscriber", "--transport", case.transport])
        .args([
            "--message",
            case.message,
            "--count",
            &case.count.to_string(),
        ])
        .arg("--config")
        .arg(config)
        .args(["--prefix", prefix])
        .arg("--socket")
        .arg(socket)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the subscriber");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let ready = lines.next().expect("a line").expect("read");
    assert_eq!(ready, "ready");

    let mut msg = T::boxed_zeroed();
    fill_body(bytes_of_mut(&mut *msg), case.message);
    header_mut(&mut *msg, case.message).contract_hash = contract_hash();
    let period = Duration::from_secs_f64(1.0 / case.rate_hz as f64);
    let mut cpu = 0u64;
    let codec = Bincode::new(case.message);
    let mut buf: Vec<u8> = Vec::with_capacity(2 * size_of::<T>() + 64);
    match case.transport {
        "iceoryx2" | "iceoryx2-inplace" => {
            let cfg = PlannerConfig::load(config).expect("config");
            let settings = cfg.ipc_for(Some(prefix));
            let ipc = Ipc::open(&settings, "bench_pub").expect("node");
            let publisher = ipc
                .publisher::<T>(&format!("bench/{}", case.message))
                .expect("publisher");
            while publisher.subscriber_count() == 0 {
                std::thread::sleep(Duration::from_millis(1));
                publisher.refresh_connections().expect("connections");
            }
            let start = Instant::now();
            for k in 0..case.count {
                std::thread::sleep(
                    (start + period * k as u32).saturating_duration_since(Instant::now()),
                );
                let c0 = thread_cpu_ns();
                header_mut(&mut *msg, case.message).stamps[0].published_ns = monotonic_ns();
                header_mut(&mut *msg, case.message).frame_id = k as u64 + 1;
                let mut loan = publisher.loan_for_overwrite().expect("loan");
                if case.transport == "iceoryx2" || k == 0 {
                    bytes_of_mut(&mut *loan).copy_from_slice(bytes_of(&*msg));
                } else {
                    // built in place: only the header is this message's own
                    *header_mut(&mut *loan, case.message) = *header_mut(&mut *msg, case.message);
                }
                loan.send().expect("send");
                cpu += thread_cpu_ns() - c0;
            }
            let out = collect(&mut child, lines);
            drop(publisher);
            result(case, size_of::<T>(), cpu, out)
        }
        _ => {
            let mut stream = loop {
                match UnixStream::connect(socket) {
                    Ok(s) => break s,
                    Err(_) => std::thread::sleep(Duration::from_millis(1)),
                }
            };
            let start = Instant::now();
            for k in 0..case.count {
                std::thread::sleep(
                    (start + period * k as u32).saturating_duration_since(Instant::now()),
                );
                let c0 = thread_cpu_ns();
                header_mut(&mut *msg, case.message).stamps[0].published_ns = monotonic_ns();
                header_mut(&mut *msg, case.message).frame_id = k as u64 + 1;
                let payload: &[u8] = if case.transport == "uds-raw" {
                    bytes_of(&*msg)
                } else {
                    codec.encode(bytes_of(&*msg), &mut buf);
                    &buf
                };
                stream
                    .write_all(&(payload.len() as u32).to_le_bytes())
                    .expect("write");
                stream.write_all(payload).expect("write");
                cpu += thread_cpu_ns() - c0;
            }
            let out = collect(&mut child, lines);
            result(case, size_of::<T>(), cpu, out)
        }
    }
}

fn collect(
    child: &mut std::process::Child,
    mut lines: std::io::Lines<BufReader<std::process::ChildStdout>>,
) -> SubReport {
    let line = lines.next().expect("the report").expect("read");
    let status = child.wait().expect("subscriber exits");
    assert!(status.success(), "subscriber failed: {status}");
    serde_json::from_str(&line).expect("report JSON")
}

fn result(case: &Case, message_bytes: usize, pub_cpu: u64, sub: SubReport) -> CaseResult {
    let mut l = sub.latency_ns;
    assert_eq!(l.len(), case.count, "every message received");
    l.sort_unstable();
    CaseResult {
        transport: case.transport.into(),
        message: case.message.into(),
        rate_hz: case.rate_hz,
        messages: case.count,
        message_bytes,
        wire_bytes: sub.wire_bytes,
        p50_us: nearest_rank(&l, 0.50),
        p99_us: nearest_rank(&l, 0.99),
        max_us: *l.last().unwrap_or(&0) as f64 / 1e3,
        publisher_cpu_us_per_message: pub_cpu as f64 / 1e3 / case.count as f64,
        subscriber_cpu_us_per_message: sub.cpu_ns as f64 / 1e3 / case.count as f64,
    }
}

fn dispatch_sub(
    message: &str,
    transport: &str,
    count: usize,
    config: &Path,
    prefix: &str,
    socket: &Path,
) -> SubReport {
    match message {
        "PerceptionFrame" => {
            subscriber::<PerceptionFrame>(transport, message, count, config, prefix, socket)
        }
        "FeatureTensors" => {
            subscriber::<FeatureTensors>(transport, message, count, config, prefix, socket)
        }
        "PlanCandidates" => {
            subscriber::<PlanCandidates>(transport, message, count, config, prefix, socket)
        }
        "SafeTrajectory" => {
            subscriber::<SafeTrajectory>(transport, message, count, config, prefix, socket)
        }
        other => panic!("message {other}"),
    }
}

fn dispatch_pub(case: &Case, config: &Path, prefix: &str, socket: &Path) -> CaseResult {
    match case.message {
        "PerceptionFrame" => publish::<PerceptionFrame>(case, config, prefix, socket),
        "FeatureTensors" => publish::<FeatureTensors>(case, config, prefix, socket),
        "PlanCandidates" => publish::<PlanCandidates>(case, config, prefix, socket),
        "SafeTrajectory" => publish::<SafeTrajectory>(case, config, prefix, socket),
        other => panic!("message {other}"),
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut role = String::from("publisher");
    let (mut transport, mut message, mut count) = (String::new(), String::new(), 0usize);
    let mut config = PathBuf::from("config/planner.toml");
    let mut prefix = format!("emoebench_{}_", std::process::id());
    let mut socket = std::env::temp_dir().join(format!("emoe-bench-{}.sock", std::process::id()));
    let mut out: Option<PathBuf> = None;
    let mut seconds = 10.0f64;
    let mut max_messages = 3000usize;
    let mut rates = vec![10u32, 100, 1000];
    while let Some(a) = args.next() {
        let mut v = || args.next().unwrap_or_else(|| usage());
        match a.as_str() {
            "--role" => role = v(),
            "--transport" => transport = v(),
            "--message" => message = v(),
            "--count" => count = v().parse().unwrap_or_else(|_| usage()),
            "--config" => config = PathBuf::from(v()),
            "--prefix" => prefix = v(),
            "--socket" => socket = PathBuf::from(v()),
            "--out" => out = Some(PathBuf::from(v())),
            "--seconds" => seconds = v().parse().unwrap_or_else(|_| usage()),
            "--max-messages" => max_messages = v().parse().unwrap_or_else(|_| usage()),
            "--rates" => {
                rates = v()
                    .split(',')
                    .map(|r| r.trim().parse().unwrap_or_else(|_| usage()))
                    .collect()
            }
            _ => usage(),
        }
    }
    if role == "subscriber" {
        let report = dispatch_sub(&message, &transport, count, &config, &prefix, &socket);
        println!("{}", serde_json::to_string(&report).expect("JSON"));
        return;
    }
    let mut results = Vec::new();
    for message in MESSAGES {
        for &rate_hz in &rates {
            let count = ((seconds * rate_hz as f64) as usize).clamp(20, max_messages);
            for transport in TRANSPORTS {
                let case = Case {
                    transport,
                    message,
                    rate_hz,
                    count,
                };
                let r = dispatch_pub(
                    &case,
                    &config,
                    &format!("{prefix}{}_", results.len()),
                    &socket,
                );
                eprintln!(
                    "{message:16} {rate_hz:5} Hz {transport:12} p50 {:8.1} us  p99 {:8.1} us  cpu {:7.1} + {:7.1} us",
                    r.p50_us,
                    r.p99_us,
                    r.publisher_cpu_us_per_message,
                    r.subscriber_cpu_us_per_message
                );
                results.push(r);
            }
        }
    }
    let _ = std::fs::remove_file(&socket);
    if let Some(dir) = out {
        std::fs::create_dir_all(&dir).expect("out dir");
        std::fs::write(
            dir.join("transport.json"),
            serde_json::to_string_pretty(&results).expect("JSON"),
        )
        .expect("write");
        std::fs::write(dir.join("transport.md"), table(&results)).expect("write");
        eprintln!("wrote {}/transport.{{md,json}}", dir.display());
    }
}

fn table(results: &[CaseResult]) -> String {
    let mut s = String::from(
        "| message | bytes | rate Hz | n | transport | p50 us | p99 us | max us | CPU us/msg (pub + sub) | p99 / in-place p99 |\n\
         | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for r in results {
        let base = results
            .iter()
            .find(|b| {
                b.transport == "iceoryx2-inplace"
                    && b.message == r.message
                    && b.rate_hz == r.rate_hz
            })
            .map_or(f64::NAN, |b| b.p99_us);
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} + {:.1} | {:.1}x |\n",
            r.message,
            r.message_bytes,
            r.rate_hz,
            r.messages,
            r.transport,
            r.p50_us,
            r.p99_us,
            r.max_us,
            r.publisher_cpu_us_per_message,
            r.subscriber_cpu_us_per_message,
            r.p99_us / base
        ));
    }
    s
}
