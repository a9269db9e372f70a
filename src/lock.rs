//! Objects shared between Python threads: each keeps its Rust value behind a mutex, and a call
//! that finds it held waits with the GIL released, so the holder (which needs the GIL to return
//! to Python) can finish. Calls on one object run one at a time, in no set order.

use std::sync::{Mutex, MutexGuard, TryLockError};

use pyo3::prelude::*;

/// The value behind `m`, waiting with the GIL released while another thread holds it. Panics
/// are caught inside the work (`errors::run_detached`), before they reach a guard, so no lock
/// is poisoned; were one to be, its value is taken as it is.
pub fn lock<'a, T: Send>(py: Python<'_>, m: &'a Mutex<T>) -> MutexGuard<'a, T> {
    loop {
        match m.try_lock() {
            Ok(guard) => return guard,
            Err(TryLockError::Poisoned(p)) => return p.into_inner(),
            Err(TryLockError::WouldBlock) => py.detach(|| drop(m.lock())),
        }
    }
}
