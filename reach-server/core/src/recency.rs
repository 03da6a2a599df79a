//! Least-recently-used order of a set of keys: what a size cap evicts first (the graph's
//! query-added nodes, the library's paths).

use std::collections::{BTreeSet, HashMap};
use std::hash::Hash;

/// Keys by last use. A use is a tick of the caller's clock ([`Recency::advance`]); keys used in
/// the same tick are ordered by key.
#[derive(Debug)]
pub struct Recency<K> {
    tick: u64,
    last_use: HashMap<K, u64>,
    order: BTreeSet<(u64, K)>,
}

impl<K> Default for Recency<K> {
    fn default() -> Recency<K> {
        Recency {
            tick: 0,
            last_use: HashMap::new(),
            order: BTreeSet::new(),
        }
    }
}

impl<K: Copy + Ord + Hash> Recency<K> {
    /// Tracks `key` (or refreshes it) as used now.
    pub fn touch(&mut self, key: K) {
        let tick = self.tick;
        if let Some(old) = self.last_use.insert(key, tick) {
            self.order.remove(&(old, key));
        }
        self.order.insert((tick, key));
    }

    /// Refreshes `key` if it is tracked; an untracked key stays untracked.
    pub fn refresh(&mut self, key: K) {
        if self.last_use.contains_key(&key) {
            self.touch(key);
        }
    }

    /// Stops tracking `key`.
    pub fn forget(&mut self, key: K) {
        if let Some(old) = self.last_use.remove(&key) {
            self.order.remove(&(old, key));
        }
    }

    /// Whether `key` is tracked.
    pub fn contains(&self, key: &K) -> bool {
        self.last_use.contains_key(key)
    }

    /// Keys tracked.
    pub fn len(&self) -> usize {
        self.last_use.len()
    }

    /// Whether no key is tracked.
    pub fn is_empty(&self) -> bool {
        self.last_use.is_empty()
    }

    /// Moves the clock on: later uses are newer than every use so far.
    pub fn advance(&mut self) {
        self.tick += 1;
    }

    /// The least recently used key not in `keep`.
    pub fn oldest(&self, keep: &[K]) -> Option<K> {
        self.order
            .iter()
            .map(|&(_, k)| k)
            .find(|k| !keep.contains(k))
    }

    /// Removes and returns up to `n` of the least recently used keys.
    pub fn pop_oldest(&mut self, n: usize) -> Vec<K> {
        let out: Vec<K> = self.order.iter().take(n).map(|&(_, k)| k).collect();
        for k in &out {
            self.forget(*k);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_oldest_use_goes_first_and_a_refresh_moves_a_key_back() {
        let mut r = Recency::default();
        for k in [3_u32, 1, 2] {
            r.touch(k);
            r.advance();
        }
        assert_eq!(r.oldest(&[]), Some(3));
        r.refresh(3);
        assert_eq!(r.oldest(&[]), Some(1));
        assert_eq!(r.oldest(&[1]), Some(2));
        // Untracked keys are not taken in by a refresh.
        r.refresh(9);
        assert!(!r.contains(&9));
        assert_eq!(r.pop_oldest(2), vec![1, 2]);
        assert_eq!(r.len(), 1);
        r.forget(3);
        assert!(r.is_empty());
        assert_eq!(r.oldest(&[]), None);
    }

    #[test]
    fn keys_used_in_one_tick_are_ordered_by_key() {
        let mut r = Recency::default();
        for k in [5_u32, 4, 6] {
            r.touch(k);
        }
        assert_eq!(r.pop_oldest(3), vec![4, 5, 6]);
    }
}
