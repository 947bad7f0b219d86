//! A run's files: its prefix (which names every shared-memory and bookkeeping file iceoryx2
//! makes for it, so two runs never meet), the iceoryx2 configuration it gives, and the walk
//! that finds and removes what a run or a crashed one left in /dev/shm and /tmp/iceoryx2,
//! never following a link or entering another user's folder.

use iceoryx2::prelude::*;

pub use crate::tick::limits::PREFIX_CHARS_MAX;

/// Checks a run prefix: it names files, so letters, digits and '-' only ('_' separates the
/// prefix from iceoryx2's own part of a file name, so no prefix can be the start of another).
pub fn check_prefix(prefix: &str) -> Result<(), String> {
    if prefix.is_empty() || prefix.len() > PREFIX_CHARS_MAX || !prefix.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
        return Err(format!("DPM prefix {prefix:?}: use 1 to {PREFIX_CHARS_MAX} letters, digits or '-'"));
    }
    Ok(())
}

/// The iceoryx2 configuration of a run: the default one with the run's file prefix.
pub fn iox_config(prefix: &str) -> Result<Config, String> {
    check_prefix(prefix)?;
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(file_prefix(prefix).as_bytes()).map_err(|e| format!("DPM: file prefix: {e:?}"))?;
    Ok(cfg)
}

/// The file-name prefix of a run's shared-memory and bookkeeping files.
pub fn file_prefix(prefix: &str) -> String {
    format!("knee_{prefix}_")
}

/// Removes what crashed processes of this run's prefix left behind.
pub fn cleanup_dead_nodes(prefix: &str) -> Result<usize, String> {
    let cfg = iox_config(prefix)?;
    let mut removed = 0;
    Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| format!("DPM: listing nodes: {e:?}"))?;
    Ok(removed)
}

/// Where iceoryx2 keeps a run's files: shared memory and its own bookkeeping.
const RUN_FILE_DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];

/// How deep below a root the walk looks (iceoryx2 nests two levels) and how many entries it
/// reads in all: whatever else lies there, the walk ends.
const WALK_DEPTH_MAX: usize = 4;
const WALK_ENTRIES_MAX: usize = 200_000;

/// Regular files under `roots` whose name starts with `file_prefix` and that this user owns.
/// `/dev/shm` and `/tmp` are writable by every user, and the cleanup may run as root: the walk
/// never follows a symbolic link (not to a file, not to a folder), never enters a folder
/// another user owns, and reads a bounded number of entries, so a planted link, loop or
/// deep tree can neither redirect it nor keep it from ending.
fn files_of(roots: &[&std::path::Path], file_prefix: &str, mut f: impl FnMut(&std::path::Path, &std::ffi::OsStr)) {
    use std::os::unix::fs::MetadataExt;
    // SAFETY: geteuid takes nothing and cannot fail.
    let uid = unsafe { libc::geteuid() };
    let mut budget = WALK_ENTRIES_MAX;
    let mut stack: Vec<(std::path::PathBuf, usize)> = roots.iter().map(|r| (r.to_path_buf(), 0)).collect();
    while let Some((dir, depth)) = stack.pop() {
        // The folder itself must not be a link (a root included) and must be this user's or
        // root's (the shared /dev/shm and /tmp/iceoryx2 made by another run's user are root's
        // or sticky and still read-only to us for what is not ours).
        let Ok(meta) = std::fs::symlink_metadata(&dir) else { continue };
        if !meta.file_type().is_dir() || (meta.uid() != uid && meta.uid() != 0 && depth > 0) {
            continue;
        }
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for e in entries.flatten() {
            if budget == 0 {
                return;
            }
            budget -= 1;
            let Ok(kind) = e.file_type() else { continue }; // lstat: a link is a link
            if kind.is_dir() {
                if depth + 1 < WALK_DEPTH_MAX {
                    stack.push((e.path(), depth + 1));
                }
            } else if kind.is_file() && e.file_name().to_string_lossy().starts_with(file_prefix) && e.metadata().is_ok_and(|m| m.uid() == uid) {
                f(&e.path(), &e.file_name());
            }
        }
    }
}

/// Every file of a run (by its prefix) in iceoryx2's directories: see [`files_of`].
pub fn run_files(prefix: &str) -> Result<Vec<std::path::PathBuf>, String> {
    run_files_in(&RUN_FILE_DIRS.map(std::path::Path::new), prefix)
}

/// As [`run_files`], under other roots (tests plant files there).
pub fn run_files_in(roots: &[&std::path::Path], prefix: &str) -> Result<Vec<std::path::PathBuf>, String> {
    check_prefix(prefix)?;
    let mut found = vec![];
    files_of(roots, &file_prefix(prefix), |p, _| found.push(p.to_path_buf()));
    Ok(found)
}

/// Removes `files` if each is still a regular file of this user (checked again right before:
/// a file swapped for a link in between is left alone).
fn remove_files(files: &[std::path::PathBuf]) -> Result<usize, String> {
    use std::os::unix::fs::MetadataExt;
    // SAFETY: geteuid takes nothing and cannot fail.
    let uid = unsafe { libc::geteuid() };
    let mut removed = 0;
    for f in files {
        match std::fs::symlink_metadata(f) {
            Ok(m) if m.file_type().is_file() && m.uid() == uid => {
                std::fs::remove_file(f).map_err(|e| format!("DPM: removing {}: {e}", f.display()))?;
                removed += 1;
            }
            _ => {}
        }
    }
    Ok(removed)
}

/// Run prefixes named by files under `roots` (`knee_<prefix>_…`, this user's regular files).
pub fn run_prefixes_in(roots: &[&std::path::Path]) -> std::collections::BTreeSet<String> {
    let mut prefixes = std::collections::BTreeSet::new();
    files_of(roots, "knee_", |_, name| {
        if let Some((prefix, _)) = name.to_string_lossy().strip_prefix("knee_").and_then(|r| r.split_once('_')) {
            if check_prefix(prefix).is_ok() {
                prefixes.insert(prefix.to_string());
            }
        }
    });
    prefixes
}

/// After a run, removes what iceoryx2 leaves of it (dead nodes' resources and the run's
/// management segment). Refuses while a node of the run is still alive.
pub fn remove_run_files(prefix: &str) -> Result<usize, String> {
    cleanup_dead_nodes(prefix)?;
    let cfg = iox_config(prefix)?;
    let mut alive = 0;
    Node::<ipc::Service>::list(&cfg, |state| {
        // Only a node known to be dead is not attached: one being created (undefined) or
        // another user's (inaccessible) may be alive.
        if !matches!(state, NodeState::<ipc::Service>::Dead(_)) {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| format!("DPM: listing nodes: {e:?}"))?;
    if alive > 0 {
        return Err(format!("DPM {prefix}: {alive} process(es) of the run are still attached; stop them first"));
    }
    remove_files(&run_files(prefix)?)
}

/// Prefixes of runs whose files are still here but none of whose processes is alive (a
/// crashed run), after removing their files. Runs with a live process are left alone.
pub fn clean_stale_runs() -> Result<Vec<String>, String> {
    let mut cleaned = vec![];
    for prefix in run_prefixes_in(&RUN_FILE_DIRS.map(std::path::Path::new)) {
        if remove_run_files(&prefix).is_ok() {
            cleaned.push(prefix);
        }
    }
    Ok(cleaned)
}

#[cfg(test)]
mod cleanup_tests {
    use super::*;
    use std::os::unix::fs::symlink;
    use std::path::Path;

    /// A private root with what a hostile user could plant in /dev/shm or /tmp/iceoryx2.
    #[test]
    fn the_walk_finds_only_this_runs_regular_files_and_always_ends() {
        let root = std::env::temp_dir().join(format!("knee-walk-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let shm = root.join("shm");
        let outside = root.join("outside");
        std::fs::create_dir_all(&shm).unwrap();
        std::fs::create_dir_all(&outside).unwrap();
        let ours = shm.join("knee_pfx_1234.data");
        std::fs::write(&ours, b"ours").unwrap();
        // A link named as ours, to a file that must survive; a link to a folder; a loop.
        let victim = outside.join("knee_pfx_victim");
        std::fs::write(&victim, b"not the run's").unwrap();
        symlink(&victim, shm.join("knee_pfx_link")).unwrap();
        symlink(&outside, shm.join("to_outside")).unwrap();
        symlink(&shm, shm.join("loop")).unwrap();
        // Another run's prefix that starts like ours, a folder and a FIFO named as ours.
        std::fs::write(shm.join("knee_pfxx_other"), b"").unwrap();
        std::fs::create_dir(shm.join("knee_pfx_dir")).unwrap();
        let fifo = std::ffi::CString::new(shm.join("knee_pfx_fifo").to_str().unwrap()).unwrap();
        // SAFETY: mkfifo reads the NUL-terminated path the CString holds for the call.
        assert_eq!(unsafe { libc::mkfifo(fifo.as_ptr(), 0o600) }, 0);
        // A tree deeper than iceoryx2 ever nests, and a wide one.
        let mut deep = shm.join("deep");
        for i in 0..64 {
            deep = deep.join(format!("d{i}"));
        }
        std::fs::create_dir_all(&deep).unwrap();
        std::fs::write(deep.join("knee_pfx_deep"), b"").unwrap();
        let nested = shm.join("services");
        std::fs::create_dir(&nested).unwrap();
        std::fs::write(nested.join("knee_pfx_svc.service"), b"").unwrap();
        for i in 0..2000 {
            std::fs::write(shm.join(format!("noise{i}")), b"").unwrap();
        }
        let roots: [&Path; 2] = [&shm, &root.join("absent")];
        let mut found = run_files_in(&roots, "pfx").unwrap();
        found.sort();
        assert_eq!(found, vec![ours.clone(), nested.join("knee_pfx_svc.service")]);
        assert_eq!(run_prefixes_in(&roots).into_iter().collect::<Vec<_>>(), vec!["pfx".to_string(), "pfxx".to_string()]);
        // A root that is itself a link is not entered.
        let linked_root = root.join("linked");
        symlink(&shm, &linked_root).unwrap();
        assert!(run_files_in(&[&linked_root], "pfx").unwrap().is_empty());
        assert_eq!(remove_files(&found).unwrap(), 2);
        assert!(victim.exists() && !ours.exists());
        // Swapped for a link between the walk and the removal: left alone.
        std::fs::write(&ours, b"ours").unwrap();
        let listed = run_files_in(&roots, "pfx").unwrap();
        std::fs::remove_file(&ours).unwrap();
        symlink(&victim, &ours).unwrap();
        assert_eq!(listed, vec![ours.clone()]);
        assert_eq!(remove_files(&listed).unwrap(), 0, "the link put in its place is left alone");
        assert!(victim.exists());
        std::fs::remove_dir_all(&root).unwrap();
    }
}
