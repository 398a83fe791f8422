//! Process-wide caches of an FMU library whose heap is freed when the library is unloaded.
//!
//! Why (issue 14): importers such as fmpy `dlopen` the FMU binary for every instance and
//! `dlclose` it in fmi2FreeInstance. Each load starts with fresh statics, so a `OnceLock<ModelInfo>`
//! is built again, and the heap of the previous one (variable names, units, descriptions) was
//! never freed: the process grew by about 24 KiB per instance with circulation.fmu and 13 KiB
//! with heart3d.fmu. [`UnloadCell`] is a `OnceLock` that registers its value; `export_fmu!`
//! puts [`free_all`] into the library's `.fini_array`, which the dynamic loader runs when it
//! unmaps the library (at `dlclose` or at process exit).

use std::sync::Mutex;
use std::sync::atomic::{AtomicPtr, Ordering};

/// Registered cells: the cell's pointer and the function that drops what it points to.
type Entry = (&'static AtomicPtr<()>, unsafe fn(*mut ()));
static REGISTRY: Mutex<Vec<Entry>> = Mutex::new(Vec::new());

/// A lazily initialised static value, freed by [`free_all`].
pub struct UnloadCell<T> {
    ptr: AtomicPtr<()>,
    init: Mutex<()>,
    _t: std::marker::PhantomData<T>,
}

impl<T> Default for UnloadCell<T> {
    fn default() -> Self {
        Self::new()
    }
}

/// # Safety
/// `p` came from `Box::<T>::into_raw` and is dropped once.
unsafe fn drop_box<T>(p: *mut ()) {
    drop(unsafe { Box::from_raw(p as *mut T) });
}

impl<T> UnloadCell<T> {
    pub const fn new() -> Self {
        UnloadCell {
            ptr: AtomicPtr::new(std::ptr::null_mut()),
            init: Mutex::new(()),
            _t: std::marker::PhantomData,
        }
    }
}

impl<T: Send + Sync + 'static> UnloadCell<T> {
    /// The value, built by `f` on first use. The reference is valid until the library is
    /// unloaded (nothing of the library runs after that).
    pub fn get_or_init(&'static self, f: impl FnOnce() -> T) -> &'static T {
        let p = self.ptr.load(Ordering::Acquire);
        if !p.is_null() {
            // SAFETY: set once below from a live Box; freed only by free_all at unload.
            return unsafe { &*(p as *const T) };
        }
        let _g = self.init.lock().unwrap_or_else(|e| e.into_inner());
        let p = self.ptr.load(Ordering::Acquire);
        if !p.is_null() {
            // SAFETY: as above.
            return unsafe { &*(p as *const T) };
        }
        let b = Box::into_raw(Box::new(f())) as *mut ();
        REGISTRY
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((&self.ptr, drop_box::<T>));
        self.ptr.store(b, Ordering::Release);
        // SAFETY: just created.
        unsafe { &*(b as *const T) }
    }
}

/// Free every registered value (and the registry). Called from the library's `.fini_array`
/// entry that `export_fmu!` emits; a cell used afterwards would build its value again.
pub fn free_all() {
    free_where(|_| true);
}

/// Free the registered values whose cell matches `pick`.
fn free_where(pick: impl Fn(&AtomicPtr<()>) -> bool) {
    let entries: Vec<Entry> = {
        let mut r = REGISTRY.lock().unwrap_or_else(|e| e.into_inner());
        let (take, keep) = std::mem::take(&mut *r).into_iter().partition(|e| pick(e.0));
        *r = keep;
        take
    };
    for (cell, drop_fn) in entries {
        let p = cell.swap(std::ptr::null_mut(), Ordering::AcqRel);
        if !p.is_null() {
            // SAFETY: registered together with the matching drop function; swapped out once.
            unsafe { drop_fn(p) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    static DROPS: AtomicUsize = AtomicUsize::new(0);
    struct Counted(u32);
    impl Drop for Counted {
        fn drop(&mut self) {
            DROPS.fetch_add(1, Ordering::SeqCst);
        }
    }

    /// The value is built once, freed by free_all exactly once, and built again on a later use
    /// (what happens to a library that is loaded again). Only this test's cell is freed: other
    /// tests of this binary hold references into theirs.
    #[test]
    fn built_once_freed_once_rebuilt_after_free() {
        static C: UnloadCell<Counted> = UnloadCell::new();
        let mut built = 0;
        assert_eq!(
            C.get_or_init(|| {
                built += 1;
                Counted(7)
            })
            .0,
            7
        );
        assert_eq!(C.get_or_init(|| unreachable!()).0, 7);
        assert_eq!(built, 1);
        let mine = |c: &AtomicPtr<()>| std::ptr::eq(c, &C.ptr);
        free_where(mine);
        assert_eq!(DROPS.load(Ordering::SeqCst), 1);
        assert_eq!(C.get_or_init(|| Counted(8)).0, 8);
        free_where(mine);
        assert_eq!(DROPS.load(Ordering::SeqCst), 2);
        free_where(mine);
        assert_eq!(DROPS.load(Ordering::SeqCst), 2);
    }
}
