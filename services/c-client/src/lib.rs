//! The C ABI of the pipeline's outside clients (`libemoe_client.so`, declared in
//! `include/emoe_client.h`, the messages in `ipc-types/include/emoe_contract.h`):
//!
//! - a **vehicle** in C feeding the live feed in lock-step: `emoe_live_connect` (waits until the
//!   pipeline of `launcher run --live --live-trigger ego_status` is up), `emoe_live_send` (one
//!   step's ObjectList and EgoStatus), `emoe_live_next_plan` (the SafeTrajectory of that frame);
//! - a **controller** in C taking the plans: `emoe_plans_open`, `emoe_plans_next`.
//!
//! Every port is opened with the pipeline's own settings (`config/planner.toml`'s `[ipc]`, the
//! contract's payload types), through the same `ipc-link` the stages use, so a C client can
//! come before or after the planner (`docs/outside-clients.md`). Handles are single-threaded
//! (iceoryx2 `ipc::Service` ports): use each from the thread that opened it. No function
//! panics across the boundary: a failure returns an error code and writes one line into the
//! caller's `err` buffer.
//!
//! Why not iceoryx2's own C bindings: crates.io carries `iceoryx2-ffi` only at 0.4.1, six
//! minor versions behind the 0.10 services of the pipeline (no compatible wire format), and the
//! 0.10 C bindings are built from the iceoryx2 source tree with CMake, which this build cannot
//! fetch. This library is the pipeline's client side, on the same Rust crates as the stages.

use std::ffi::{CStr, c_char, c_int};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use anyhow::{Context, anyhow, bail};
use ipc_link::{Ipc, LinkSubscriber, LoopControl, LoopExit, PlannerConfig, run_event_loop};
use ipc_types::{EgoStatus, ObjectList, SafeTrajectory, monotonic_ns};
use launcher::LiveClient;

/// Return codes (`EMOE_OK`, ... in `emoe_client.h`).
pub const EMOE_OK: c_int = 0;
pub const EMOE_TIMEOUT: c_int = 1;
pub const EMOE_ERROR: c_int = -1;
pub const EMOE_SIGNAL: c_int = -2;

/// A vehicle's lock-step client of the live feed.
pub struct EmoeLive {
    client: LiveClient,
}

/// A controller's subscription to the plans.
pub struct EmoePlans {
    // the port hangs off the node: dropped before it
    plans: LinkSubscriber<SafeTrajectory>,
    _ipc: Ipc,
}

/// Writes `msg` into the caller's buffer, truncated and NUL-terminated.
///
/// # Safety
/// `err` is null or points to `err_len` writable bytes.
unsafe fn write_err(err: *mut c_char, err_len: usize, msg: &str) {
    if err.is_null() || err_len == 0 {
        return;
    }
    let bytes = msg.as_bytes();
    let n = bytes.len().min(err_len - 1);
    // SAFETY: the caller gives err_len writable bytes at err; n + 1 <= err_len
    unsafe {
        core::ptr::copy_nonoverlapping(bytes.as_ptr(), err.cast::<u8>(), n);
        *err.add(n) = 0;
    }
}

/// Runs `f`, turning an error or a panic into `EMOE_ERROR` and a message in `err`.
///
/// # Safety
/// As [`write_err`].
unsafe fn guarded(
    err: *mut c_char,
    err_len: usize,
    f: impl FnOnce() -> anyhow::Result<c_int>,
) -> c_int {
    let outcome = catch_unwind(AssertUnwindSafe(f));
    let msg = match outcome {
        Ok(Ok(code)) => return code,
        Ok(Err(e)) => format!("{e:#}"),
        Err(_) => "internal error (panic) in libemoe_client".to_string(),
    };
    // SAFETY: forwarded from the caller
    unsafe { write_err(err, err_len, &msg) };
    EMOE_ERROR
}

/// The text of a C string argument; `None` for null.
///
/// # Safety
/// `s` is null or a NUL-terminated string.
unsafe fn text<'a>(s: *const c_char, what: &str) -> anyhow::Result<Option<&'a str>> {
    if s.is_null() {
        return Ok(None);
    }
    // SAFETY: the caller gives a NUL-terminated string
    let c = unsafe { CStr::from_ptr(s) };
    c.to_str()
        .map(Some)
        .map_err(|_| anyhow!("{what} is not UTF-8"))
}

/// The config (null: `config/planner.toml`) and the settings with the prefix (null: the
/// config's).
fn load(
    config_path: Option<&str>,
    prefix: Option<&str>,
) -> anyhow::Result<(PlannerConfig, ipc_link::IpcSettings)> {
    let path = PathBuf::from(config_path.unwrap_or("config/planner.toml"));
    let config =
        PlannerConfig::load(&path).with_context(|| format!("config {}", path.display()))?;
    let settings = config.ipc_for(prefix);
    Ok((config, settings))
}

/// The contract hash this library was built for (`EMOE_CONTRACT_HASH` of the header it
/// matches); a client compares it before it sends anything.
#[unsafe(no_mangle)]
pub extern "C" fn emoe_client_contract_hash() -> u64 {
    ipc_types::contract_hash()
}

/// Connects a vehicle to the live feed of the pipeline configured by `config_path` (null:
/// `config/planner.toml`) on `prefix` (null: the config's `[ipc].prefix`) and waits until it is
/// up (`[adapter].startup_timeout_ms`). Null on failure, the reason in `err`.
///
/// # Safety
/// `config_path` and `prefix` are null or NUL-terminated; `err` is null or has `err_len`
/// writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn emoe_live_connect(
    config_path: *const c_char,
    prefix: *const c_char,
    err: *mut c_char,
    err_len: usize,
) -> *mut EmoeLive {
    let mut out: *mut EmoeLive = core::ptr::null_mut();
    // SAFETY: the arguments as the caller promises
    unsafe {
        guarded(err, err_len, || {
            let (config, settings) =
                load(text(config_path, "config_path")?, text(prefix, "prefix")?)?;
            let client = LiveClient::connect(&config, &settings, "c-live-client")?;
            out = Box::into_raw(Box::new(EmoeLive { client }));
            Ok(EMOE_OK)
        })
    };
    out
}

/// Publishes one step: `objects` first, then `ego` (the adapter builds the frame when the
/// EgoStatus comes). `EMOE_OK` or `EMOE_ERROR`.
///
/// # Safety
/// `live` comes from `emoe_live_connect` and is not closed; `ego` and `objects` point to
/// valid messages; `err` as above.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn emoe_live_send(
    live: *mut EmoeLive,
    ego: *const EgoStatus,
    objects: *const ObjectList,
    err: *mut c_char,
    err_len: usize,
) -> c_int {
    // SAFETY: the pointers as the caller promises
    unsafe {
        guarded(err, err_len, || {
            let (Some(live), Some(ego), Some(objects)) =
                (live.as_ref(), ego.as_ref(), objects.as_ref())
            else {
                bail!("emoe_live_send: a null argument");
            };
            live.client.send(ego, objects)?;
            Ok(EMOE_OK)
        })
    }
}

/// Waits for the SafeTrajectory of the next frame (at most `[adapter].answer_timeout_ms`) and
/// copies it into `out`. `EMOE_OK`, or `EMOE_ERROR` (a timeout, a plan for another frame, a
/// termination signal).
///
/// # Safety
/// `live` as above; `out` points to writable memory for one `EmoeSafeTrajectory`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn emoe_live_next_plan(
    live: *mut EmoeLive,
    out: *mut SafeTrajectory,
    err: *mut c_char,
    err_len: usize,
) -> c_int {
    // SAFETY: the pointers as the caller promises
    unsafe {
        guarded(err, err_len, || {
            let (Some(live), false) = (live.as_mut(), out.is_null()) else {
                bail!("emoe_live_next_plan: a null argument");
            };
            let plan = live.client.next_answer()?;
            core::ptr::copy_nonoverlapping(plan as *const SafeTrajectory, out, 1);
            Ok(EMOE_OK)
        })
    }
}

/// Closes the live client (null is ignored).
///
/// # Safety
/// `live` comes from `emoe_live_connect` and is closed once.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn emoe_live_close(live: *mut EmoeLive) {
    if !live.is_null() {
        // SAFETY: made by Box::into_raw in emoe_live_connect, closed once
        drop(unsafe { Box::from_raw(live) });
    }
}

/// Subscribes to the pipeline's SafeTrajectory service (a controller, a monitor), before or
/// after the planner starts. Null on failure, the reason in `err`.
///
/// # Safety
/// As `emoe_live_connect`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn emoe_plans_open(
    config_path: *const c_char,
    prefix: *const c_char,
    err: *mut c_char,
    err_len: usize,
) -> *mut EmoePlans {
    let mut out: *mut EmoePlans = core::ptr::null_mut();
    // SAFETY: the arguments as the caller promises
    unsafe {
        guarded(err, err_len, || {
            let (config, settings) =
                load(text(config_path, "config_path")?, text(prefix, "prefix")?)?;
            let ipc = Ipc::open(&settings, "c-plan-client")?;
            let plans = ipc.subscriber::<SafeTrajectory>(&config.services.safe_trajectory)?;
            plans.connect()?;
            out = Box::into_raw(Box::new(EmoePlans { plans, _ipc: ipc }));
            Ok(EMOE_OK)
        })
    };
    out
}

/// Waits up to `timeout_ms` for the next plan and copies it into `out`: `EMOE_OK`,
/// `EMOE_TIMEOUT`, `EMOE_SIGNAL` (SIGINT/SIGTERM arrived) or `EMOE_ERROR`.
///
/// # Safety
/// `plans` comes from `emoe_plans_open` and is not closed; `out` as `emoe_live_next_plan`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn emoe_plans_next(
    plans: *mut EmoePlans,
    timeout_ms: u32,
    out: *mut SafeTrajectory,
    err: *mut c_char,
    err_len: usize,
) -> c_int {
    // SAFETY: the pointers as the caller promises
    unsafe {
        guarded(err, err_len, || {
            let (Some(p), false) = (plans.as_ref(), out.is_null()) else {
                bail!("emoe_plans_next: a null argument");
            };
            let give_up_ns = monotonic_ns() + u64::from(timeout_ms) * 1_000_000;
            let mut got = false;
            let take = || -> Result<bool, ipc_link::LinkError> {
                p.plans.consume_events()?;
                Ok(match p.plans.take()? {
                    Some(plan) => {
                        core::ptr::copy_nonoverlapping(&*plan as *const SafeTrajectory, out, 1);
                        true
                    }
                    None => false,
                })
            };
            got |= take()?;
            if got {
                return Ok(EMOE_OK);
            }
            let exit = run_event_loop(
                &[&p.plans],
                || Some(give_up_ns),
                |_| {
                    got |= take()?;
                    Ok(if got || monotonic_ns() >= give_up_ns {
                        LoopControl::Stop
                    } else {
                        LoopControl::Continue
                    })
                },
            )?;
            Ok(match (got, exit) {
                (true, _) => EMOE_OK,
                (false, LoopExit::Stopped) => EMOE_TIMEOUT,
                (false, _) => EMOE_SIGNAL,
            })
        })
    }
}

/// Closes the subscription (null is ignored).
///
/// # Safety
/// `plans` comes from `emoe_plans_open` and is closed once.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn emoe_plans_close(plans: *mut EmoePlans) {
    if !plans.is_null() {
        // SAFETY: made by Box::into_raw in emoe_plans_open, closed once
        drop(unsafe { Box::from_raw(plans) });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_written_truncated_and_terminated() {
        let mut buf = [0x7f_u8 as c_char; 8];
        // SAFETY: 8 writable bytes
        unsafe { write_err(buf.as_mut_ptr(), buf.len(), "a long message") };
        // SAFETY: write_err terminated it
        let s = unsafe { CStr::from_ptr(buf.as_ptr()) };
        assert_eq!(s.to_str().ok(), Some("a long "));
    }

    #[test]
    fn a_missing_config_is_an_error_with_its_path_not_a_crash() {
        let mut buf = [0 as c_char; 256];
        let path = c"/nonexistent/planner.toml";
        // SAFETY: valid strings and buffer
        let p = unsafe {
            emoe_plans_open(
                path.as_ptr(),
                core::ptr::null(),
                buf.as_mut_ptr(),
                buf.len(),
            )
        };
        assert!(p.is_null());
        // SAFETY: terminated by write_err
        let msg = unsafe { CStr::from_ptr(buf.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        assert!(msg.contains("/nonexistent/planner.toml"), "{msg}");
    }

    #[test]
    fn null_handles_are_refused() {
        let mut buf = [0 as c_char; 128];
        // SAFETY: null handles are what is tested; the buffer is valid
        let rc = unsafe {
            emoe_live_send(
                core::ptr::null_mut(),
                core::ptr::null(),
                core::ptr::null(),
                buf.as_mut_ptr(),
                buf.len(),
            )
        };
        assert_eq!(rc, EMOE_ERROR);
        // SAFETY: null is ignored
        unsafe { emoe_live_close(core::ptr::null_mut()) };
    }
}
