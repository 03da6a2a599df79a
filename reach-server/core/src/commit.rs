//! Group commit: an answer is acknowledged only once it is on disk, and one flush serves every
//! answer written before it started.
//!
//! A write runs inside [`GroupCommit::write`], which gives it a [`Ticket`] and notes its key
//! before it starts and marks it finished when it returns; a reader that found a record asks
//! [`GroupCommit::pending`] for the ticket of its key (none once it is durable). Either then
//! [`GroupCommit::wait`]s. The first waiter that finds no flush running leads: it notes the
//! newest ticket whose write and all earlier ones have finished (the flush covers those),
//! flushes, and wakes the others; those whose tickets the flush covered return, and one of the
//! rest leads the next flush. Under load the cost of a flush is shared by all the answers that
//! queued while the previous one ran (the leader-and-followers scheme of database write-ahead
//! logs). No thread of its own.

use std::collections::{BTreeSet, HashMap};
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};

use crate::store::StoreError;

/// When an answer written to the library counts as stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Durability {
    /// An answer is returned once it is on disk (group commit): a crash loses no answer a
    /// client has heard.
    Acknowledged,
    /// Answers are flushed in the background (the server's flush interval): a crash may lose
    /// the answers of the last flush interval, which were already returned.
    #[default]
    Periodic,
}

/// What a write is about: a library record's key.
pub type Key = [u8; 48];

/// A write to be made durable: its place in the order of writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Ticket(u64);

#[derive(Debug, Default)]
struct State {
    /// Tickets issued (the newest one's number).
    issued: u64,
    /// Tickets whose writes have not returned yet.
    writing: BTreeSet<u64>,
    /// The newest ticket of each key written and not yet durable.
    pending: HashMap<Key, u64>,
    /// Every ticket up to this one is durable.
    flushed: u64,
    /// A leader is flushing.
    flushing: bool,
    /// Flushes run (for tests and stats).
    flushes: u64,
    /// Tickets up to this one that were not durable when the store was replaced
    /// ([`GroupCommit::lose_pending`]): their writes went to a store that is gone.
    lost: u64,
}

/// Shared flushes for acknowledged writes; see the module documentation.
#[derive(Debug, Default)]
pub struct GroupCommit {
    state: Mutex<State>,
    done: Condvar,
}

impl GroupCommit {
    /// No writes yet.
    pub fn new() -> GroupCommit {
        GroupCommit::default()
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Runs the write `f` of `key` under a new ticket: issued (and the key noted as pending)
    /// before it starts, finished when it returns (whether or not it succeeded).
    pub fn write<T>(&self, key: Key, f: impl FnOnce() -> T) -> (T, Ticket) {
        let ticket = {
            let mut s = self.lock();
            s.issued += 1;
            let t = s.issued;
            s.writing.insert(t);
            s.pending.insert(key, t);
            Ticket(t)
        };
        let out = f();
        self.lock().writing.remove(&ticket.0);
        // A waiter may be held until this write finishes.
        self.done.notify_all();
        (out, ticket)
    }

    /// The ticket a reader of `key`'s record must wait for: that of the newest write of `key`
    /// not yet durable, or none.
    pub fn pending(&self, key: &Key) -> Option<Ticket> {
        self.lock().pending.get(key).map(|&t| Ticket(t))
    }

    /// The store is being replaced: every write issued so far and not yet durable is lost with
    /// the old store, and its waiters get an error instead of a flush of the new one. Call it
    /// with no write running (the old store released).
    pub fn lose_pending(&self) {
        let mut s = self.lock();
        s.lost = s.issued;
        s.pending.clear();
        self.done.notify_all();
    }

    /// Whether the write of `ticket` is durable already (never waits for a flush).
    pub fn is_durable(&self, ticket: Ticket) -> bool {
        self.lock().flushed >= ticket.0
    }

    /// Flushes run so far.
    pub fn flushes(&self) -> u64 {
        self.lock().flushes
    }

    /// Returns once the write of `ticket` is durable: after a flush that started after it was
    /// issued, run by this caller (`flush`) or by another waiter.
    ///
    /// # Errors
    /// The error of the flush this caller led; the write may then not be on disk.
    pub fn wait(
        &self,
        ticket: Ticket,
        flush: impl Fn() -> Result<(), StoreError>,
    ) -> Result<(), StoreError> {
        let mut s = self.lock();
        loop {
            if s.flushed >= ticket.0 {
                return Ok(());
            }
            if ticket.0 <= s.lost {
                return Err(StoreError::Backend {
                    path: "(reopened)".to_owned(),
                    message: "the solution library was reopened after a write failure before \
                              this answer reached the disk; ask again"
                        .to_owned(),
                });
            }
            // Only finished writes go to disk with a flush: one that would not cover this
            // ticket is not led (it waits for a flush running, or a write at or before it).
            let unfinished = s.writing.first().is_some_and(|&first| first <= ticket.0);
            if s.flushing || unfinished {
                s = self.done.wait(s).unwrap_or_else(PoisonError::into_inner);
                continue;
            }
            s.flushing = true;
            let target = s.writing.first().map_or(s.issued, |first| first - 1);
            drop(s);
            let result = flush();
            s = self.lock();
            s.flushing = false;
            s.flushes += 1;
            if result.is_ok() {
                s.flushed = s.flushed.max(target);
                let flushed = s.flushed;
                s.pending.retain(|_, t| *t > flushed);
            }
            // Woken either way: after a failure another waiter leads the next try.
            self.done.notify_all();
            result?;
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::time::Duration;

    use super::*;

    #[test]
    fn a_waiter_returns_only_after_a_flush_that_started_after_its_write() {
        let commit = Arc::new(GroupCommit::new());
        // What each flush covers: the writes finished when it started.
        let written = Arc::new(AtomicU64::new(0));
        let durable = Arc::new(AtomicU64::new(0));
        let threads: Vec<_> = (0..8)
            .map(|_| {
                let (commit, written, durable) = (
                    Arc::clone(&commit),
                    Arc::clone(&written),
                    Arc::clone(&durable),
                );
                std::thread::spawn(move || {
                    for _ in 0..50 {
                        let (mine, ticket) =
                            commit.write([0; 48], || written.fetch_add(1, Ordering::SeqCst) + 1);
                        commit
                            .wait(ticket, || {
                                let covered = written.load(Ordering::SeqCst);
                                std::thread::sleep(Duration::from_millis(1));
                                durable.fetch_max(covered, Ordering::SeqCst);
                                Ok(())
                            })
                            .unwrap();
                        // Counted apart from the tickets, so this fails if a waiter is let go
                        // before a flush that started after its write.
                        assert!(durable.load(Ordering::SeqCst) >= mine);
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        let flushes = commit.flushes();
        assert!(flushes >= 1);
        // Shared: eight writers queue while a 1 ms flush runs.
        assert!(
            flushes < 400,
            "{flushes} flushes for 400 writes: none shared"
        );
    }

    #[test]
    fn a_failed_flush_is_the_leaders_error_and_the_next_waiter_tries_again() {
        let commit = GroupCommit::new();
        let ((), ticket) = commit.write([1; 48], || ());
        let broken = || {
            Err(StoreError::Backend {
                path: "db".into(),
                message: "flushing to disk: No space left on device".into(),
            })
        };
        let err = commit.wait(ticket, broken).unwrap_err();
        assert!(err.to_string().contains("No space left"), "{err}");
        // Not durable: the next wait flushes again, and succeeds when the disk does.
        let tries = AtomicU64::new(0);
        commit
            .wait(ticket, || {
                tries.fetch_add(1, Ordering::SeqCst);
                Ok(())
            })
            .unwrap();
        assert_eq!(tries.load(Ordering::SeqCst), 1);
        // Durable now: no further flush for it, and a reader of its key need not wait.
        assert!(commit.is_durable(ticket));
        assert_eq!(commit.pending(&[1; 48]), None);
        commit.wait(ticket, || panic!("flushed twice")).unwrap();
    }

    #[test]
    fn writes_not_on_disk_when_the_store_is_replaced_are_errors_not_acknowledgements() {
        let commit = GroupCommit::new();
        let ((), durable) = commit.write([1; 48], || ());
        commit.wait(durable, || Ok(())).unwrap();
        let ((), lost) = commit.write([2; 48], || ());
        commit.lose_pending();
        assert_eq!(commit.pending(&[2; 48]), None);
        // A flush of the new store would succeed, but it does not hold this write.
        let err = commit.wait(lost, || Ok(())).unwrap_err();
        assert!(err.to_string().contains("reopened"), "{err}");
        assert!(commit.wait(durable, || panic!("durable already")).is_ok());
        // Writes to the new store are acknowledged as before.
        let ((), next) = commit.write([3; 48], || ());
        commit.wait(next, || Ok(())).unwrap();
        assert!(commit.is_durable(next));
    }

    #[test]
    fn a_flush_does_not_cover_a_write_still_running_nor_a_reader_who_saw_it() {
        let commit = Arc::new(GroupCommit::new());
        let flushes = Arc::new(AtomicU64::new(0));
        let flush = {
            let flushes = Arc::clone(&flushes);
            move || {
                flushes.fetch_add(1, Ordering::SeqCst);
                Ok(())
            }
        };
        let ((), first) = commit.write([1; 48], || ());
        let (go, wait_go) = std::sync::mpsc::channel::<()>();
        let (started, wait_started) = std::sync::mpsc::channel::<()>();
        let writer = {
            let commit = Arc::clone(&commit);
            std::thread::spawn(move || {
                commit.write([2; 48], || {
                    started.send(()).unwrap();
                    wait_go.recv().unwrap();
                })
            })
        };
        wait_started.recv().unwrap();
        // A reader who could see the running write's record waits for its ticket.
        let seen = commit
            .pending(&[2; 48])
            .expect("the running write is pending");
        assert_eq!(commit.pending(&[1; 48]), Some(first));
        assert_eq!(commit.pending(&[3; 48]), None, "a key never written");
        // The finished write is flushed; the running one is not covered by that flush.
        commit.wait(first, flush.clone()).unwrap();
        assert!(commit.is_durable(first));
        assert_eq!(commit.pending(&[1; 48]), None);
        assert_eq!(commit.pending(&[2; 48]), Some(seen));
        assert!(
            !commit.is_durable(seen),
            "a flush covered a write still running"
        );
        assert_eq!(flushes.load(Ordering::SeqCst), 1);
        let reader = {
            let (commit, flush) = (Arc::clone(&commit), flush.clone());
            std::thread::spawn(move || commit.wait(seen, flush))
        };
        std::thread::sleep(Duration::from_millis(50));
        // Held, not spinning on flushes that would not cover it.
        assert_eq!(flushes.load(Ordering::SeqCst), 1);
        assert!(!reader.is_finished());
        go.send(()).unwrap();
        let ((), ticket) = writer.join().unwrap();
        assert_eq!(ticket, seen);
        reader.join().unwrap().unwrap();
        assert!(commit.is_durable(seen));
        assert_eq!(flushes.load(Ordering::SeqCst), 2);
    }
}
