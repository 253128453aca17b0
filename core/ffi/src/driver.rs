//! One long-lived job on the handle's rayon pool that runs the handle's calls, so that the
//! engine's parallel loops start on a worker of that pool. Why: `ThreadPool::install` from a C
//! thread queues each call through rayon's injector, which allocates a block every 63 calls;
//! handing a call to a waiting worker through a mutex and a condition variable allocates
//! nothing.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};

/// A call lent to the worker: the closure with its borrow's lifetime erased. Valid until the
/// worker sets the slot to `Done`, which `Driver::run` waits for before it returns.
struct Call(*mut (dyn FnMut() + Send + 'static));

// SAFETY: the pointee is `Send` (the closure's type says so) and only the worker calls it,
// while the lending thread waits.
unsafe impl Send for Call {}

enum Slot {
    /// No call pending.
    Idle,
    /// A call for the worker.
    Pending(Call),
    /// The worker finished the call.
    Done,
    /// The worker should stop.
    Quit,
}

struct Shared {
    slot: Mutex<Slot>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // A panic never happens while the lock is held (calls run outside it).
        self.slot.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn wait<'a>(&self, guard: MutexGuard<'a, Slot>) -> MutexGuard<'a, Slot> {
        self.changed.wait(guard).unwrap_or_else(|e| e.into_inner())
    }
}

/// The pool and its call-running worker (the pool's threads end once the worker has returned
/// and the pool is dropped).
pub(crate) struct Driver {
    shared: Arc<Shared>,
    _pool: rayon::ThreadPool,
}

impl Driver {
    /// A pool of `threads` workers (0: one per core), one of which waits for calls.
    pub(crate) fn new(threads: usize) -> Result<Self, rayon::ThreadPoolBuildError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("svseg-{i}"))
            .build()?;
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot::Idle),
            changed: Condvar::new(),
        });
        let worker = Arc::clone(&shared);
        pool.spawn(move || serve(&worker));
        Ok(Driver {
            shared,
            _pool: pool,
        })
    }

    /// Runs `f` on the pool's call worker and returns when it has finished. Callers hold the
    /// handle exclusively, so one call at a time is pending.
    pub(crate) fn run(&self, f: &mut (dyn FnMut() + Send)) {
        let f: *mut (dyn FnMut() + Send + '_) = f;
        // SAFETY: only the lifetime changes (same fat pointer layout). The pointer is used by
        // the worker until it marks the slot `Done`, and this function does not return (so the
        // borrow of `f` does not end) before it sees `Done`.
        let f: *mut (dyn FnMut() + Send + 'static) = unsafe { core::mem::transmute(f) };
        let mut slot = self.shared.lock();
        *slot = Slot::Pending(Call(f));
        self.shared.changed.notify_all();
        while !matches!(*slot, Slot::Done) {
            slot = self.shared.wait(slot);
        }
        *slot = Slot::Idle;
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        *self.shared.lock() = Slot::Quit;
        self.shared.changed.notify_all();
    }
}

/// The worker's loop: run each pending call, mark it done, stop on `Quit`.
fn serve(shared: &Shared) {
    let mut slot = shared.lock();
    loop {
        match core::mem::replace(&mut *slot, Slot::Idle) {
            Slot::Pending(Call(f)) => {
                drop(slot);
                // SAFETY: `Driver::run` keeps the closure alive and unaliased until `Done`.
                let f = unsafe { &mut *f };
                // The callers catch panics inside their closures; a panic that escaped
                // would end this job, so catch it here too and still report completion.
                let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
                slot = shared.lock();
                *slot = Slot::Done;
                shared.changed.notify_all();
            }
            Slot::Quit => return,
            other => {
                *slot = other;
                slot = shared.wait(slot);
            }
        }
    }
}
