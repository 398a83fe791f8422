//! SIGINT and SIGTERM in `cosim` (issue 14).
//!
//! The first signal asks the step loop to stop after the current communication step (which the
//! coupler completes or rolls back as usual): the run then ends like a diagnosed stop, with every
//! row flushed, `meta.toml`, `diagnosis.txt` (where it stopped) and `report.md` written, and the
//! process exits with 128 + the signal number. A second signal ends the process at once, but
//! never in the middle of a write of rows or of a results file: writers hold [`write_guard`]
//! and the exit waits for it, so no file ends in a broken row.
//!
//! The signals are blocked in every thread (threads inherit the mask of the main thread, which
//! blocks them before any other thread exists, FMU worker pools included) and received by one
//! thread with `sigwait`, so no code runs in an asynchronous signal handler.

use std::sync::atomic::{AtomicI32, AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

static FIRST: AtomicI32 = AtomicI32::new(0);
static COUNT: AtomicUsize = AtomicUsize::new(0);
static WRITE: Mutex<()> = Mutex::new(());

/// Held while bytes of a results file are being written; the immediate exit waits for it.
pub fn write_guard() -> MutexGuard<'static, ()> {
    WRITE.lock().unwrap_or_else(|e| e.into_inner())
}

/// The first signal received, if any (a stop was asked for).
pub fn requested() -> Option<i32> {
    match FIRST.load(Ordering::Acquire) {
        0 => None,
        s => Some(s),
    }
}

pub fn name(sig: i32) -> &'static str {
    match sig {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// Install the handling for this process. Call first thing in `main`, before any thread starts.
pub fn install() {
    // SAFETY: plain libc calls on a local signal set.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        if libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) != 0 {
            return;
        }
        let set_copy = set;
        let spawned = std::thread::Builder::new()
            .name("cosim-signals".into())
            .spawn(move || {
                loop {
                    let mut sig: libc::c_int = 0;
                    if libc::sigwait(&set_copy, &mut sig) != 0 {
                        continue;
                    }
                    if COUNT.fetch_add(1, Ordering::AcqRel) == 0 {
                        FIRST.store(sig, Ordering::Release);
                        eprintln!(
                            "\ncosim: {} received: finishing the current step, then writing the results (send it again to stop at once)",
                            name(sig)
                        );
                    } else {
                        let _g = write_guard();
                        eprintln!("\ncosim: {} received again: stopping now", name(sig));
                        crate::unpack::remove_all();
                        libc::_exit(128 + sig);
                    }
                }
            });
        if spawned.is_err() {
            // No receiver: restore the default behaviour rather than ignore the signals.
            libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut());
        }
    }
}
