//! Helper threads for the scoring stage's rollouts: started once, woken for each frame's
//! work, and allocation-free per frame (a mutex, two condition variables and a pointer to the
//! caller's closure; `tests/no_alloc.rs` counts the stage with them).
//!
//! [`Helpers::run`] calls `job(0)` on the calling thread and `job(1..threads)` on the helpers,
//! and returns when every call has returned. The closure lives on the caller's stack; the
//! helpers reach it through a raw pointer that is valid for exactly that long, since `run`
//! does not return (nor unwind) before every helper is done with it.

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

/// The caller's closure, lifetime erased: valid while [`Helpers::run`] waits.
#[derive(Clone, Copy)]
struct JobPtr(*const (dyn Fn(usize) + Sync));

// SAFETY: the pointee is `Sync` (shared by reference between the threads), and `run` keeps it
// alive until every helper has finished calling it.
unsafe impl Send for JobPtr {}

struct State {
    /// Bumped for every job; a helper runs each generation once.
    generation: u64,
    job: Option<JobPtr>,
    /// Helpers still running the current job.
    running: usize,
    /// A helper's job panicked (the caller re-raises it).
    panicked: bool,
    shutdown: bool,
}

struct Shared {
    state: Mutex<State>,
    /// Wakes the helpers: a new generation, or shutdown.
    start: Condvar,
    /// Wakes the caller: the last helper is done.
    done: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // the state is left consistent at every unlock: a poisoned lock is still usable
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// `threads - 1` helper threads (none for 1) that [`Helpers::run`] spreads a job over.
pub(crate) struct Helpers {
    threads: usize,
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
}

impl core::fmt::Debug for Helpers {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Helpers")
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

impl Helpers {
    /// Starts `threads - 1` helpers. Where one cannot be started the job runs on fewer
    /// threads (the same answers, later), logged.
    pub(crate) fn new(threads: usize) -> Self {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                job: None,
                running: 0,
                panicked: false,
                shutdown: false,
            }),
            start: Condvar::new(),
            done: Condvar::new(),
        });
        let mut handles = Vec::with_capacity(threads.saturating_sub(1));
        for i in 1..threads.max(1) {
            let s = Arc::clone(&shared);
            match std::thread::Builder::new()
                .name(format!("scoring-{i}"))
                .spawn(move || helper(&s, i))
            {
                Ok(h) => handles.push(h),
                Err(e) => {
                    tracing::warn!(error = %e, threads, started = i, "scoring helper thread not started: fewer threads");
                    break;
                }
            }
        }
        Helpers {
            threads: handles.len() + 1,
            shared,
            handles,
        }
    }

    /// The threads a job runs on, the caller's included.
    pub(crate) fn threads(&self) -> usize {
        self.threads
    }

    /// Calls `job(i)` for every `i` in `0..self.threads()`: 0 on this thread, the others on
    /// the helpers, at once; returns when all have returned. A panic in any of them is
    /// re-raised here, after the others are done.
    pub(crate) fn run(&self, job: &(dyn Fn(usize) + Sync)) {
        if self.threads == 1 {
            job(0);
            return;
        }
        // SAFETY: only the lifetime is erased; the pointer is dropped from the state, and no
        // helper holds it, before this function returns or unwinds (below)
        let ptr = JobPtr(unsafe {
            std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const (dyn Fn(usize) + Sync)>(
                job as *const _,
            )
        });
        {
            let mut st = self.shared.lock();
            st.generation = st.generation.wrapping_add(1);
            st.job = Some(ptr);
            st.running = self.threads - 1;
            st.panicked = false;
        }
        self.shared.start.notify_all();
        let mine = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(0)));
        let helper_panicked = {
            let mut st = self.shared.lock();
            while st.running > 0 {
                st = self
                    .shared
                    .done
                    .wait(st)
                    .unwrap_or_else(PoisonError::into_inner);
            }
            st.job = None;
            st.panicked
        };
        if let Err(p) = mine {
            std::panic::resume_unwind(p);
        }
        assert!(!helper_panicked, "a scoring helper thread panicked");
    }
}

fn helper(shared: &Shared, index: usize) {
    let mut seen = 0u64;
    let mut st = shared.lock();
    loop {
        while st.generation == seen && !st.shutdown {
            st = shared
                .start
                .wait(st)
                .unwrap_or_else(PoisonError::into_inner);
        }
        if st.shutdown {
            return;
        }
        seen = st.generation;
        let Some(JobPtr(job)) = st.job else {
            continue;
        };
        drop(st);
        // SAFETY: `run` keeps the closure alive until `running` is back to 0 (below)
        let result =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| unsafe { (*job)(index) }));
        st = shared.lock();
        st.panicked |= result.is_err();
        st.running -= 1;
        if st.running == 0 {
            shared.done.notify_one();
        }
    }
}

impl Clone for Helpers {
    /// As many threads, started anew.
    fn clone(&self) -> Self {
        Helpers::new(self.threads)
    }
}

impl Drop for Helpers {
    fn drop(&mut self) {
        self.shared.lock().shutdown = true;
        self.shared.start.notify_all();
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn every_index_runs_once_per_call_on_as_many_threads() {
        let h = Helpers::new(3);
        assert_eq!(h.threads(), 3);
        let hits: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
        let caller = std::thread::current().id();
        let on_caller = AtomicUsize::new(usize::MAX);
        for _ in 0..200 {
            h.run(&|i| {
                hits[i].fetch_add(1, Ordering::Relaxed);
                if std::thread::current().id() == caller {
                    on_caller.store(i, Ordering::Relaxed);
                }
            });
        }
        assert!(hits.iter().all(|c| c.load(Ordering::Relaxed) == 200));
        assert_eq!(
            on_caller.load(Ordering::Relaxed),
            0,
            "index 0 runs on the caller"
        );
    }

    #[test]
    fn a_borrowed_result_is_complete_when_run_returns() {
        let h = Helpers::new(2);
        for round in 0..100 {
            let slots: Vec<Mutex<usize>> = (0..2).map(|_| Mutex::new(0)).collect();
            h.run(&|i| {
                std::thread::yield_now();
                *slots[i].lock().expect("not poisoned") = round * 10 + i;
            });
            assert_eq!(*slots[0].lock().expect("not poisoned"), round * 10);
            assert_eq!(*slots[1].lock().expect("not poisoned"), round * 10 + 1);
        }
    }

    #[test]
    fn a_helpers_panic_reaches_the_caller_and_the_helpers_go_on() {
        let h = Helpers::new(2);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            h.run(&|i| assert!(i != 1, "helper job fails"));
        }));
        assert!(r.is_err());
        let n = AtomicUsize::new(0);
        h.run(&|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn one_thread_runs_on_the_caller_alone() {
        let h = Helpers::new(1);
        assert_eq!(h.threads(), 1);
        let n = AtomicUsize::new(0);
        h.run(&|i| {
            assert_eq!(i, 0);
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 1);
    }
}
