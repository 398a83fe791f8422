//! Unpacked FMU archives in the temp folder: `cosim-<pid>-<n>-<stem>`.
//!
//! An [`crate::fmu::Fmu`] removes its folder when dropped. Two exits skip that: the immediate exit
//! on a second SIGINT/SIGTERM ([`crate::signals`], `_exit`), which calls [`remove_all`] first, and a
//! process killed outright (SIGKILL, OOM killer, a crash), whose folders the next `cosim` that
//! unpacks sweeps ([`sweep_stale`]): a heart3d FMU is tens of MB, and a day of killed runs had
//! filled /tmp with 8 GB of them.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
const PREFIX: &str = "cosim-";

/// Unpack a `.fmu` archive into a fresh folder of this process.
pub fn unpack(path: &Path) -> Result<PathBuf, String> {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    static SWEPT: std::sync::Once = std::sync::Once::new();
    SWEPT.call_once(|| {
        sweep_stale(&std::env::temp_dir());
    });
    let f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut z = zip::ZipArchive::new(f)
        .map_err(|e| format!("{}: not an FMU (zip) archive: {e}", path.display()))?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let dir = std::env::temp_dir().join(format!("{PREFIX}{}-{n}-{stem}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    lock().push(dir.clone());
    z.extract(&dir)
        .map_err(|e| format!("{}: unpacking: {e}", path.display()))?;
    Ok(dir)
}

/// Remove one folder made by [`unpack`] (the FMU's drop).
pub fn remove(dir: &Path) {
    lock().retain(|d| d != dir);
    let _ = std::fs::remove_dir_all(dir);
}

/// Remove every folder this process unpacked (before an immediate exit).
pub fn remove_all() {
    // try_lock: the immediate exit must not wait on a thread stopped inside unpack.
    if let Ok(mut g) = LIVE.try_lock() {
        for d in g.drain(..) {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

fn lock() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// The pid in a folder name of [`unpack`]'s form, `cosim-<pid>-<n>-<stem>`.
fn owner_pid(name: &str) -> Option<i32> {
    let mut parts = name.strip_prefix(PREFIX)?.splitn(3, '-');
    let pid = parts.next()?.parse::<i32>().ok()?;
    parts.next()?.parse::<usize>().ok()?;
    parts.next().filter(|s| !s.is_empty())?;
    (pid > 0).then_some(pid)
}

fn alive(pid: i32) -> bool {
    // SAFETY: kill(pid, 0) only checks for existence and permission.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

/// Remove the unpacked FMUs of processes that no longer exist. Only folders of [`unpack`]'s
/// name form that hold a `modelDescription.xml` are touched; a pid that is alive (or reused by
/// another process) keeps its folders.
pub fn sweep_stale(tmp: &Path) -> usize {
    let Ok(rd) = std::fs::read_dir(tmp) else {
        return 0;
    };
    let me = std::process::id() as i32;
    let mut removed = 0;
    for e in rd.flatten() {
        let name = e.file_name();
        let Some(pid) = name.to_str().and_then(owner_pid) else {
            continue;
        };
        let p = e.path();
        if pid == me || alive(pid) || !p.join("modelDescription.xml").is_file() {
            continue;
        }
        if std::fs::remove_dir_all(&p).is_ok() {
            removed += 1;
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_parsed_strictly() {
        assert_eq!(owner_pid("cosim-123-0-heart3d"), Some(123));
        assert_eq!(owner_pid("cosim-123-4-my-fmu"), Some(123));
        assert_eq!(owner_pid("cosim-plot-123"), None);
        assert_eq!(owner_pid("cosim-123-x-heart3d"), None);
        assert_eq!(owner_pid("cosim-123-0-"), None);
        assert_eq!(owner_pid("other-123-0-a"), None);
    }

    /// A dead process's folder goes, a live one's and a look-alike without a model description stay.
    #[test]
    fn sweep_removes_only_dead_owners_folders() {
        let tmp = std::env::temp_dir().join(format!("cosim-sweep-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        // A pid that exited: a child we waited for.
        let dead = std::process::Command::new("true")
            .spawn()
            .and_then(|mut c| c.wait().map(|_| c.id()))
            .expect("spawn true") as i32;
        let me = std::process::id() as i32;
        let mk = |name: &str, md: bool| {
            let d = tmp.join(name);
            std::fs::create_dir_all(d.join("binaries")).unwrap();
            if md {
                std::fs::write(d.join("modelDescription.xml"), "<x/>").unwrap();
            }
            d
        };
        let gone = mk(&format!("cosim-{dead}-0-heart3d"), true);
        let not_fmu = mk(&format!("cosim-{dead}-1-other"), false);
        let mine = mk(&format!("cosim-{me}-0-circulation"), true);
        let init = mk("cosim-1-0-circulation", true); // pid 1 is always alive
        assert_eq!(sweep_stale(&tmp), 1);
        assert!(!gone.exists());
        assert!(not_fmu.exists() && mine.exists() && init.exists());
        std::fs::remove_dir_all(&tmp).unwrap();
    }
}
