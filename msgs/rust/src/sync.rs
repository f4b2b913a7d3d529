//! Locks that survive a panicking holder.
//!
//! Every lock in agent_driver guards data that a panic cannot leave half-written (a
//! counter list, a ring of frames, a connection), so a poisoned lock still holds
//! consistent data; one panicking task must not take every later caller down with it.

use std::sync::{Mutex, MutexGuard, RwLock, RwLockReadGuard, RwLockWriteGuard};

/// [`Mutex::lock`] that recovers the guard from a poisoned lock.
///
/// ```
/// use std::sync::Mutex;
/// use agent_driver_interfaces::sync::LockExt;
///
/// let m = Mutex::new(1);
/// let _ = std::panic::catch_unwind(|| {
///     let _g = m.lock().unwrap();
///     panic!("a holder panics");
/// });
/// assert!(m.is_poisoned());
/// *m.lock_or_recover() += 1;
/// assert_eq!(*m.lock_or_recover(), 2);
/// ```
pub trait LockExt<T: ?Sized> {
    /// The guard, whether or not a previous holder panicked.
    fn lock_or_recover(&self) -> MutexGuard<'_, T>;
}

impl<T: ?Sized> LockExt<T> for Mutex<T> {
    fn lock_or_recover(&self) -> MutexGuard<'_, T> {
        self.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// [`RwLock::read`] / [`RwLock::write`] that recover the guard from a poisoned lock.
pub trait RwLockExt<T: ?Sized> {
    /// The read guard, whether or not a previous writer panicked.
    fn read_or_recover(&self) -> RwLockReadGuard<'_, T>;
    /// The write guard, whether or not a previous writer panicked.
    fn write_or_recover(&self) -> RwLockWriteGuard<'_, T>;
}

impl<T: ?Sized> RwLockExt<T> for RwLock<T> {
    fn read_or_recover(&self) -> RwLockReadGuard<'_, T> {
        self.read().unwrap_or_else(|p| p.into_inner())
    }

    fn write_or_recover(&self) -> RwLockWriteGuard<'_, T> {
        self.write().unwrap_or_else(|p| p.into_inner())
    }
}
