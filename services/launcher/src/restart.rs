//! The restart budget of one stage: how many restarts a window allows and how long to wait
//! before each (exponential back-off), from `[supervision]` of planner.toml.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use ipc_link::SupervisionConfig;

/// One restart the launcher made: which stage, how it had ended, after what back-off.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Restart {
    pub stage: &'static str,
    /// How the process ended (`signal: 9 (SIGKILL)`, `exit status: 1`).
    pub exit: String,
    /// This stage's restart number in the run, from 1.
    pub attempt: u32,
    pub backoff: Duration,
}

/// The deaths of one stage within the window, and what to do about the next.
#[derive(Debug, Clone)]
pub struct RestartPolicy {
    config: SupervisionConfig,
    /// When each restart within the window was granted, oldest first.
    recent: VecDeque<Instant>,
    total: u32,
}

impl RestartPolicy {
    pub fn new(config: &SupervisionConfig) -> Self {
        RestartPolicy {
            config: config.clone(),
            recent: VecDeque::new(),
            total: 0,
        }
    }

    /// The stage died at `now`: the back-off to wait before restarting it, or `None` when it
    /// has used its budget (`max_restarts` within `restart_window_s`): it keeps dying.
    pub fn on_death(&mut self, now: Instant) -> Option<Duration> {
        let window = Duration::from_secs_f64(self.config.restart_window_s);
        while self
            .recent
            .front()
            .is_some_and(|&t| now.saturating_duration_since(t) >= window)
        {
            self.recent.pop_front();
        }
        if self.recent.len() >= self.config.max_restarts as usize {
            return None;
        }
        let doublings = self.recent.len().min(30) as u32;
        let backoff_ms = self
            .config
            .backoff_initial_ms
            .saturating_mul(1u64 << doublings)
            .min(self.config.backoff_max_ms);
        self.recent.push_back(now);
        self.total += 1;
        Some(Duration::from_millis(backoff_ms))
    }

    /// Restarts granted in the whole run.
    pub fn total(&self) -> u32 {
        self.total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> SupervisionConfig {
        SupervisionConfig {
            max_restarts: 3,
            restart_window_s: 10.0,
            backoff_initial_ms: 100,
            backoff_max_ms: 300,
        }
    }

    #[test]
    fn the_back_off_doubles_up_to_its_cap_and_the_budget_runs_out() {
        let mut p = RestartPolicy::new(&config());
        let t0 = Instant::now();
        let ms = |d: Option<Duration>| d.map(|d| d.as_millis());
        assert_eq!(ms(p.on_death(t0)), Some(100));
        assert_eq!(ms(p.on_death(t0 + Duration::from_secs(1))), Some(200));
        assert_eq!(ms(p.on_death(t0 + Duration::from_secs(2))), Some(300));
        // a fourth death within 10 s: it keeps dying
        assert_eq!(p.on_death(t0 + Duration::from_secs(3)), None);
        assert_eq!(p.total(), 3);
    }

    #[test]
    fn deaths_older_than_the_window_are_forgotten() {
        let mut p = RestartPolicy::new(&config());
        let t0 = Instant::now();
        for i in 0..3 {
            assert!(p.on_death(t0 + Duration::from_secs(i)).is_some());
        }
        // 10 s after the first: the first has left the window, the back-off starts again lower
        let later = p.on_death(t0 + Duration::from_secs(10));
        assert_eq!(later, Some(Duration::from_millis(300)));
        let p2 = p.on_death(t0 + Duration::from_secs(30));
        assert_eq!(p2, Some(Duration::from_millis(100)));
        assert_eq!(p.total(), 5);
    }

    #[test]
    fn no_budget_never_restarts() {
        let mut p = RestartPolicy::new(&SupervisionConfig {
            max_restarts: 0,
            ..config()
        });
        assert_eq!(p.on_death(Instant::now()), None);
    }
}
