//! The queue between Zenoh's receive thread and the node: bounded, never blocks the receive thread.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// What happens when the node reads slower than samples arrive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Keep the oldest `n` (a stream where every sample matters); newer ones are dropped and counted.
    Fifo(usize),
    /// Keep the newest `n` (sensor data, state); older ones are dropped and counted.
    Latest(usize),
}

impl Delivery {
    fn capacity(self) -> usize {
        match self {
            Delivery::Fifo(n) | Delivery::Latest(n) => n.max(1),
        }
    }
}

pub(crate) struct Inbox<T> {
    queue: Mutex<VecDeque<T>>,
    ready: Condvar,
    delivery: Delivery,
}

impl<T> Inbox<T> {
    pub fn new(delivery: Delivery) -> Self {
        Self {
            queue: Mutex::new(VecDeque::new()),
            ready: Condvar::new(),
            delivery,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<T>> {
        // A panic while holding this lock cannot leave the queue inconsistent (push/pop are single calls).
        self.queue.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queues `item`; returns true when an item was dropped to respect the capacity.
    pub fn push(&self, item: T) -> bool {
        let mut q = self.lock();
        let dropped = if q.len() >= self.delivery.capacity() {
            match self.delivery {
                Delivery::Fifo(_) => return true,
                Delivery::Latest(_) => {
                    q.pop_front();
                    true
                }
            }
        } else {
            false
        };
        q.push_back(item);
        drop(q);
        self.ready.notify_one();
        dropped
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
