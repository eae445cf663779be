//! The last resort: an all-closed state for every open valve output, from anywhere in the
//! process, for the exits on which no destructor runs — a panic hook (with `panic = "abort"` or a
//! panic while unwinding), a second signal that ends the process at once, `process::exit`.
//!
//! Every serial and UDP output registers a closer when it opens (a clone of its port or socket
//! and a pre-encoded all-closed frame) and removes it when it is dropped; a GPIO output sets its
//! lines inactive in its own `Drop`. [`close_all_now`] runs every closer. The orderly way out is
//! still `OutputBank::close_all` and the sinks' `Drop`; this is for when those cannot run.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

type Closer = Box<dyn FnMut() + Send>;

static CLOSERS: Mutex<Vec<(u64, Closer)>> = Mutex::new(Vec::new());
static NEXT_ID: AtomicU64 = AtomicU64::new(0);

/// A registered closer; dropping it removes it.
#[derive(Debug)]
pub struct EmergencyClose {
    id: u64,
}

impl EmergencyClose {
    /// Registers `close`, which must send an all-closed state and never block for long.
    pub fn register(close: impl FnMut() + Send + 'static) -> Self {
        let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
        let mut closers = CLOSERS.lock().unwrap_or_else(|p| p.into_inner());
        closers.push((id, Box::new(close)));
        Self { id }
    }
}

impl Drop for EmergencyClose {
    fn drop(&mut self) {
        let mut closers = CLOSERS.lock().unwrap_or_else(|p| p.into_inner());
        closers.retain(|(id, _)| *id != self.id);
    }
}

/// Runs every registered closer and returns how many ran. Safe to call from a panic hook: if the
/// registry is held by the panicking thread itself, nothing runs (the sinks' `Drop` remains).
pub fn close_all_now() -> usize {
    let mut closers = match CLOSERS.try_lock() {
        Ok(c) => c,
        Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner(),
        Err(std::sync::TryLockError::WouldBlock) => return 0,
    };
    for (_, close) in closers.iter_mut() {
        close();
    }
    closers.len()
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::AtomicUsize;

    use super::*;

    #[test]
    fn registered_closers_run_until_dropped() {
        let calls = Arc::new(AtomicUsize::new(0));
        let c = calls.clone();
        let handle = EmergencyClose::register(move || {
            c.fetch_add(1, Ordering::SeqCst);
        });
        assert!(close_all_now() >= 1);
        assert_eq!(calls.load(Ordering::SeqCst), 1);
        drop(handle);
        close_all_now();
        assert_eq!(calls.load(Ordering::SeqCst), 1);
    }
}
