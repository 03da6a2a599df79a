//! When a caller's work must stop: a deadline, a cancellation flag, or both. Passed into the
//! engine and the graph (termination is the caller's, as OMPL's
//! `PlannerTerminationCondition`), which check it between heuristic pairs, between edge checks
//! and between the states of one edge check, so that work stops within one state check (or one
//! IK solve of a query endpoint) of the deadline or the cancellation. Transport-free: the
//! service sets the flag when a call's handler is dropped (the client cancelled, or the call's
//! deadline passed) through [`CancelOnDrop`].

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Why work stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Stopped {
    /// The caller cancelled (or went away).
    #[error("cancelled")]
    Cancelled,
    /// The deadline passed.
    #[error("deadline exceeded")]
    DeadlineExceeded,
}

/// A stop condition (cheap to clone; clones share the cancellation flag).
#[derive(Debug, Clone, Default)]
pub struct Stop {
    cancelled: Arc<AtomicBool>,
    deadline: Option<Instant>,
}

impl Stop {
    /// Never stops (unless [`Stop::cancel`] is called).
    pub fn never() -> Stop {
        Stop::default()
    }

    /// Stops at `deadline` when there is one, or when cancelled.
    pub fn at(deadline: Option<Instant>) -> Stop {
        Stop {
            cancelled: Arc::new(AtomicBool::new(false)),
            deadline,
        }
    }

    /// The deadline, if any.
    pub fn deadline(&self) -> Option<Instant> {
        self.deadline
    }

    /// Cancels: every clone's [`Stop::check`] fails from now on.
    pub fn cancel(&self) {
        self.cancelled.store(true, Ordering::Release);
    }

    /// `Err` once cancelled or past the deadline (cancellation wins when both hold).
    ///
    /// # Errors
    /// [`Stopped::Cancelled`] or [`Stopped::DeadlineExceeded`].
    pub fn check(&self) -> Result<(), Stopped> {
        if self.cancelled.load(Ordering::Acquire) {
            return Err(Stopped::Cancelled);
        }
        if self.deadline.is_some_and(|d| Instant::now() >= d) {
            return Err(Stopped::DeadlineExceeded);
        }
        Ok(())
    }

    /// A guard that cancels this stop when dropped: held by an async call handler, it turns the
    /// handler's being dropped (client cancellation, an expired deadline) into a cancellation
    /// the blocking work sees. [`CancelOnDrop::disarm`] keeps it from cancelling.
    pub fn cancel_on_drop(&self) -> CancelOnDrop {
        CancelOnDrop {
            stop: Some(self.clone()),
        }
    }
}

/// See [`Stop::cancel_on_drop`].
#[derive(Debug)]
pub struct CancelOnDrop {
    stop: Option<Stop>,
}

impl CancelOnDrop {
    /// The work finished: dropping the guard no longer cancels.
    pub fn disarm(mut self) {
        self.stop = None;
    }
}

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            stop.cancel();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn never_stops_until_cancelled_and_clones_share_the_flag() {
        let s = Stop::never();
        assert_eq!(s.check(), Ok(()));
        let c = s.clone();
        c.cancel();
        assert_eq!(s.check(), Err(Stopped::Cancelled));
    }

    #[test]
    fn a_passed_deadline_stops_a_future_one_does_not() {
        let past = Stop::at(Some(Instant::now() - Duration::from_millis(1)));
        assert_eq!(past.check(), Err(Stopped::DeadlineExceeded));
        let later = Stop::at(Some(Instant::now() + Duration::from_secs(3600)));
        assert_eq!(later.check(), Ok(()));
        later.cancel();
        assert_eq!(later.check(), Err(Stopped::Cancelled));
    }

    #[test]
    fn a_dropped_guard_cancels_a_disarmed_one_does_not() {
        let s = Stop::never();
        s.cancel_on_drop().disarm();
        assert_eq!(s.check(), Ok(()));
        drop(s.cancel_on_drop());
        assert_eq!(s.check(), Err(Stopped::Cancelled));
    }
}
