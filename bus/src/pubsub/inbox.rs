//! The queue between Zenoh's receive thread and the node: bounded, never blocks the receive thread.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// What happens when the node reads slower than samples arrive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Keep the oldest `n` (a stream where every sample matters); newer ones are dropped and counted.
    Fifo(usize),
    /// Keep the newest `n` (sensor data, state); older ones are dropped and counted.
    Latest(usize),
    /// Keep the newest `n` of each key (commands on `<robot>/arm/cmd/<source>`: one source per key), at
    /// most [`MAX_KEYS`] keys' worth: a flood from one source pushes out only its own older samples, never
    /// another's, and never a new one.
    NewestPerKey(usize),
}

/// How many keys' worth a [`Delivery::NewestPerKey`] inbox holds before it drops the oldest sample of all
/// (a flood spread over many keys, which the router's access control allows only on `--insecure`).
pub const MAX_KEYS: usize = 16;

impl Delivery {
    /// How many samples it keeps of one key (a ROS 2 subscription's depth).
    pub(crate) fn depth(self) -> usize {
        match self {
            Delivery::Fifo(n) | Delivery::Latest(n) | Delivery::NewestPerKey(n) => n.max(1),
        }
    }

    fn capacity(self) -> usize {
        match self {
            Delivery::Fifo(n) | Delivery::Latest(n) => n.max(1),
            Delivery::NewestPerKey(n) => n.max(1) * MAX_KEYS,
        }
    }
}

pub(crate) struct Inbox<T> {
    queue: Mutex<VecDeque<T>>,
    ready: Condvar,
    delivery: Delivery,
    /// The key of an item, for [`Delivery::NewestPerKey`].
    key_of: fn(&T) -> &str,
    /// With [`Delivery::NewestPerKey`], how many samples of each key were dropped (at most [`MAX_KEYS`]
    /// keys by name, the rest under [`OTHER_KEYS`]): whose flood it was.
    drops_per_key: Mutex<BTreeMap<String, u64>>,
}

/// Where drops of keys past the first [`MAX_KEYS`] are counted.
pub const OTHER_KEYS: &str = "(others)";

impl<T> Inbox<T> {
    /// An inbox whose items have no key ([`Delivery::NewestPerKey`] then keeps the newest overall).
    pub fn new(delivery: Delivery) -> Self {
        Self::keyed(delivery, |_| "")
    }

    /// An inbox whose items' keys `key_of` reads.
    pub fn keyed(delivery: Delivery, key_of: fn(&T) -> &str) -> Self {
        Self {
            queue: Mutex::new(VecDeque::new()),
            ready: Condvar::new(),
            delivery,
            key_of,
            drops_per_key: Mutex::new(BTreeMap::new()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<T>> {
        // A panic while holding this lock cannot leave the queue inconsistent (push/pop are single calls).
        self.queue.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queues `item`; returns true when an item was dropped to respect the capacity.
    pub fn push(&self, item: T) -> bool {
        let mut q = self.lock();
        let mut dropped_key = None;
        if let Delivery::NewestPerKey(n) = self.delivery {
            let key = (self.key_of)(&item);
            let same: Vec<usize> = (0..q.len())
                .filter(|&i| (self.key_of)(&q[i]) == key)
                .collect();
            if same.len() >= n.max(1) {
                q.remove(same[0]);
                dropped_key = Some(key.to_string());
            }
        }
        let mut dropped = dropped_key.is_some();
        if q.len() >= self.delivery.capacity() {
            match self.delivery {
                Delivery::Fifo(_) => return true,
                Delivery::Latest(_) => {
                    q.pop_front();
                    dropped = true;
                }
                Delivery::NewestPerKey(_) => {
                    if let Some(oldest) = q.pop_front() {
                        dropped_key = Some((self.key_of)(&oldest).to_string());
                    }
                    dropped = true;
                }
            }
        }
        q.push_back(item);
        drop(q);
        self.ready.notify_one();
        if let Some(key) = dropped_key {
            let mut counts = self.drops_per_key.lock().unwrap_or_else(|p| p.into_inner());
            let key = if counts.contains_key(&key) || counts.len() < MAX_KEYS {
                key
            } else {
                OTHER_KEYS.to_string()
            };
            *counts.entry(key).or_default() += 1;
        }
        dropped
    }

    /// How many samples of each key were dropped so far ([`Delivery::NewestPerKey`] only).
    pub fn drops_per_key(&self) -> BTreeMap<String, u64> {
        self.drops_per_key
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    pub fn try_recv(&self) -> Option<T> {
        self.lock().pop_front()
    }

    pub fn recv_timeout(&self, timeout: Duration) -> Option<T> {
        let deadline = Instant::now() + timeout;
        let mut q = self.lock();
        loop {
            if let Some(item) = q.pop_front() {
                return Some(item);
            }
            let left = deadline.checked_duration_since(Instant::now())?;
            q = self
                .ready
                .wait_timeout(q, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    pub fn drain(&self) -> Vec<T> {
        self.lock().drain(..).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_on_one_key_never_pushes_out_another_key_s_samples() {
        let inbox: Inbox<(String, u32)> = Inbox::keyed(Delivery::NewestPerKey(2), |(k, _)| k);
        inbox.push(("cmd/teleop".into(), 1));
        let mut dropped = 0;
        for i in 0..10_000 {
            dropped += inbox.push(("cmd/intruder".into(), i)) as u32;
        }
        inbox.push(("cmd/teleop".into(), 2));
        assert_eq!(dropped, 9_998, "the flood drops only its own older samples");
        assert_eq!(
            inbox.drops_per_key(),
            BTreeMap::from([("cmd/intruder".to_string(), 9_998)]),
            "counted as the flood's"
        );
        let got = inbox.drain();
        let teleop: Vec<u32> = got
            .iter()
            .filter(|(k, _)| k == "cmd/teleop")
            .map(|x| x.1)
            .collect();
        let flood: Vec<u32> = got
            .iter()
            .filter(|(k, _)| k == "cmd/intruder")
            .map(|x| x.1)
            .collect();
        assert_eq!(
            teleop,
            [1, 2],
            "the controller's samples, in order, the newest included"
        );
        assert_eq!(flood, [9_998, 9_999], "the flood's newest two");
        // Spread over more keys than it holds, the oldest of all go first.
        let inbox: Inbox<(String, u32)> = Inbox::keyed(Delivery::NewestPerKey(1), |(k, _)| k);
        for i in 0..(MAX_KEYS as u32 + 5) {
            inbox.push((format!("k{i}"), i));
        }
        let got = inbox.drain();
        assert_eq!(got.len(), MAX_KEYS);
        assert_eq!(got.last().unwrap().1, MAX_KEYS as u32 + 4);
    }

    #[test]
    fn fifo_keeps_the_oldest_and_reports_drops() {
        let inbox = Inbox::new(Delivery::Fifo(2));
        assert!(!inbox.push(1));
        assert!(!inbox.push(2));
        assert!(inbox.push(3));
        assert_eq!(inbox.drain(), vec![1, 2]);
    }

    #[test]
    fn latest_keeps_the_newest() {
        let inbox = Inbox::new(Delivery::Latest(2));
        inbox.push(1);
        inbox.push(2);
        assert!(inbox.push(3));
        assert_eq!(inbox.drain(), vec![2, 3]);
    }

    #[test]
    fn recv_timeout_waits_for_a_push_from_another_thread() {
        let inbox = std::sync::Arc::new(Inbox::new(Delivery::Fifo(4)));
        let pusher = inbox.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            pusher.push(7);
        });
        assert_eq!(inbox.recv_timeout(Duration::from_secs(5)), Some(7));
        assert_eq!(inbox.recv_timeout(Duration::from_millis(10)), None);
        t.join().unwrap();
    }
}
