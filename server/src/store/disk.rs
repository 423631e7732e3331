//! The data directory: which file holds what, how a file is written, and what is set aside.
//!
//! A map `m` lives in `m.json` and its version record in `m.version`, both sealed
//! ([`super::seal`]); each is written to a temporary file of its own (`.m.json.N.tmp`,
//! `.m.version.N.tmp`, `N` counting this process's writes), fsynced, renamed into place
//! and the directory fsynced. The first two steps ([`DataDir::stage`]) need no lock: two
//! writes never share a temporary file, and only the rename ([`DataDir::commit`]) decides
//! which file is in place. At start-up every entry is looked at without opening anything
//! that could block (`symlink_metadata` first, then a non-blocking, no-follow open and a
//! second check on the open file). What cannot be loaded as the file its name promises —
//! a temporary file, a FIFO, directory or symlink, a damaged seal, a file naming another
//! map — is moved into `quarantine/` under a name that overwrites nothing, and logged.
//! Other files are left alone.
//!
//! The quarantine is bounded ([`DataDir::prune_quarantine`], once the store is open): it
//! keeps the newest files set aside while they are at most [`QUARANTINE_MAX_FILES`] and
//! [`QUARANTINE_MAX_BYTES`] (the newest is always kept, however large), and deletes the
//! older ones, each with a log line. A crash loop that leaves a temporary file at every
//! start cannot fill the disk; the files kept are the ones an operator looks at first.

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use polycbf_proto::{check_name, MapState};
use serde::{Deserialize, Serialize};

use super::seal::{seal, unseal};

/// The folder inside the data directory that set-aside files are moved to.
pub const QUARANTINE_DIR: &str = "quarantine";
/// The most files kept in the quarantine: enough for a few bad start-ups' worth (each
/// map's file and record, and the temporary files a kill leaves).
pub const QUARANTINE_MAX_FILES: usize = 64;
/// The most bytes kept in the quarantine (256 MiB): about ten copies of the largest map
/// file the limits allow (4,096 parts of 64 vertices, pretty-printed).
pub const QUARANTINE_MAX_BYTES: u64 = 256 << 20;
const MAP_SUFFIX: &str = ".json";
const RECORD_SUFFIX: &str = ".version";

/// A file set aside at start-up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Quarantined {
    /// Where it was.
    pub from: PathBuf,
    /// Where it is now.
    pub to: PathBuf,
    /// Why it was not loaded.
    pub reason: String,
}

/// A map file that read and parsed, not yet validated as a map.
#[derive(Debug)]
pub struct FoundMap {
    /// Its file name.
    pub file: String,
    /// Its content.
    pub state: MapState,
    /// Written before files were sealed: load it, and seal it.
    pub unsealed: bool,
}

/// What a start-up scan found.
#[derive(Debug, Default)]
pub struct Scan {
    /// Map files whose name and content agree.
    pub maps: Vec<FoundMap>,
    /// Version records: for each map, a version no acknowledged write of it is above.
    pub ceilings: BTreeMap<String, u64>,
    /// Files set aside.
    pub quarantined: Vec<Quarantined>,
}

/// The version record: an upper bound on the versions a map has acknowledged.
#[derive(Debug, Serialize, Deserialize)]
struct Record {
    map: String,
    ceiling: u64,
}

/// What a directory entry's name says it is.
#[derive(Debug, PartialEq, Eq)]
enum FileRole<'a> {
    Map(&'a str),
    Record(&'a str),
    Temporary,
    Other,
}

fn role(file: &str) -> FileRole<'_> {
    if file.starts_with('.') && file.ends_with(".tmp") {
        FileRole::Temporary
    } else if let Some(stem) = file.strip_suffix(MAP_SUFFIX) {
        FileRole::Map(stem)
    } else if let Some(stem) = file.strip_suffix(RECORD_SUFFIX) {
        FileRole::Record(stem)
    } else {
        FileRole::Other
    }
}

/// The data directory.
#[derive(Debug)]
pub struct DataDir {
    dir: PathBuf,
    /// Files staged so far: each temporary file's own number.
    staged: AtomicU64,
}

/// A file written and fsynced under a temporary name of its own, not yet in place:
/// [`DataDir::commit`] renames it over the file it stands for. Dropped uncommitted (a
/// write that failed or was built again), it is removed.
#[derive(Debug)]
pub struct Staged {
    tmp: PathBuf,
    to: PathBuf,
    committed: bool,
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            // What is left behind is set aside at the next start.
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

impl DataDir {
    /// `dir`, created if missing.
    pub fn open(dir: &Path) -> io::Result<Self> {
        fs::create_dir_all(dir)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            staged: AtomicU64::new(0),
        })
    }

    /// Reads every map file and version record, setting aside what does not load.
    pub fn scan(&self) -> io::Result<Scan> {
        let mut files = Vec::new();
        for entry in fs::read_dir(&self.dir)? {
            // A name that is not UTF-8 is no file of ours.
            if let Ok(name) = entry?.file_name().into_string() {
                files.push(name);
            }
        }
        files.sort();
        let mut scan = Scan::default();
        for file in &files {
            let stem = match role(file) {
                FileRole::Other => continue,
                FileRole::Temporary => {
                    let why = "a temporary file left by an interrupted write";
                    scan.quarantined.push(self.quarantine(file, why)?);
                    continue;
                }
                FileRole::Map(stem) | FileRole::Record(stem) => stem,
            };
            let loaded = check_name("map", stem)
                .map_err(|_| format!("{stem:?} is not a map name"))
                .and_then(|()| self.read_regular(file));
            let loaded = loaded.and_then(|bytes| match role(file) {
                FileRole::Map(_) => read_map(stem, &bytes).map(|(state, unsealed)| {
                    scan.maps.push(FoundMap {
                        file: file.clone(),
                        state,
                        unsealed,
                    })
                }),
                _ => read_record(stem, &bytes).map(|ceiling| {
                    scan.ceilings.insert(stem.to_string(), ceiling);
                }),
            });
            if let Err(why) = loaded {
                scan.quarantined.push(self.quarantine(file, &why)?);
            }
        }
        Ok(scan)
    }

    /// The bytes of `file` if it is a regular file; never blocks on a FIFO or device.
    fn read_regular(&self, file: &str) -> Result<Vec<u8>, String> {
        let path = self.dir.join(file);
        let meta = fs::symlink_metadata(&path).map_err(|e| format!("unreadable: {e}"))?;
        if !meta.file_type().is_file() {
            return Err(format!("not a regular file ({})", describe(&meta)));
        }
        let mut f = open_no_block(&path).map_err(|e| format!("unreadable: {e}"))?;
        let meta = f.metadata().map_err(|e| format!("unreadable: {e}"))?;
        if !meta.file_type().is_file() {
            return Err(format!("not a regular file ({})", describe(&meta)));
        }
        let mut bytes = Vec::with_capacity(meta.len() as usize);
        f.read_to_end(&mut bytes)
            .map_err(|e| format!("unreadable: {e}"))?;
        Ok(bytes)
    }

    /// Moves `file` into the quarantine folder, under its name and a suffix no other
    /// file there has, and logs it.
    pub fn quarantine(&self, file: &str, reason: &str) -> io::Result<Quarantined> {
        let folder = self.dir.join(QUARANTINE_DIR);
        fs::create_dir_all(&folder)?;
        let secs = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let mut n = 0u32;
        let to = loop {
            let to = folder.join(format!("{file}.{secs}.{n}"));
            match fs::symlink_metadata(&to) {
                Err(e) if e.kind() == io::ErrorKind::NotFound => break to,
                Err(e) => return Err(e),
                Ok(_) => n += 1,
            }
        };
        let from = self.dir.join(file);
        fs::rename(&from, &to)?;
        sync_dir(&folder)?;
        sync_dir(&self.dir)?;
        tracing::warn!(
            file = %from.display(),
            to = %to.display(),
            "set aside, not loaded: {reason}"
        );
        Ok(Quarantined {
            from,
            to,
            reason: reason.to_string(),
        })
    }

    /// Writes `state` to its map file, durably.
    pub fn write_map(&self, state: &MapState) -> io::Result<()> {
        self.commit(self.stage(state)?)
    }

    /// `state`'s map file, encoded, sealed, written and fsynced beside the directory's
    /// files, for [`DataDir::commit`] to put in place.
    pub fn stage(&self, state: &MapState) -> io::Result<Staged> {
        let body = serde_json::to_vec_pretty(state).expect("maps serialize");
        self.stage_sealed(&state.map, MAP_SUFFIX, "map", &body)
    }

    /// Puts `staged` in place of the file it stands for: a rename and a directory fsync.
    pub fn commit(&self, mut staged: Staged) -> io::Result<()> {
        fs::rename(&staged.tmp, &staged.to)?;
        staged.committed = true;
        sync_dir(&self.dir)
    }

    /// Records, durably, that `map` acknowledges no version above `ceiling`.
    pub fn write_record(&self, map: &str, ceiling: u64) -> io::Result<()> {
        let record = Record {
            map: map.to_string(),
            ceiling,
        };
        let body = serde_json::to_vec(&record).expect("records serialize");
        self.commit(self.stage_sealed(map, RECORD_SUFFIX, "record", &body)?)
    }

    /// Removes `map`'s file; its version record stays (see `MapStore`'s deletion).
    pub fn remove(&self, map: &str) -> io::Result<()> {
        fs::remove_file(self.path(map, MAP_SUFFIX))?;
        sync_dir(&self.dir)
    }

    /// Where `map`'s file is.
    pub fn map_path(&self, map: &str) -> PathBuf {
        self.path(map, MAP_SUFFIX)
    }

    fn path(&self, map: &str, suffix: &str) -> PathBuf {
        self.dir.join(format!("{map}{suffix}"))
    }

    fn stage_sealed(
        &self,
        map: &str,
        suffix: &str,
        field: &str,
        body: &[u8],
    ) -> io::Result<Staged> {
        let n = self.staged.fetch_add(1, Ordering::Relaxed);
        let staged = Staged {
            tmp: self.dir.join(format!(".{map}{suffix}.{n}.tmp")),
            to: self.path(map, suffix),
            committed: false,
        };
        let mut f = File::create(&staged.tmp)?;
        f.write_all(&seal(field, body))?;
        f.sync_all()?;
        Ok(staged)
    }

    /// Bounds the quarantine ([`QUARANTINE_MAX_FILES`], [`QUARANTINE_MAX_BYTES`]); returns
    /// what it deleted.
    pub fn prune_quarantine(&self) -> io::Result<Vec<PathBuf>> {
        self.prune_quarantine_to(QUARANTINE_MAX_FILES, QUARANTINE_MAX_BYTES)
    }

    /// Keeps the newest set-aside files (by the time in their names) while they are at
    /// most `files` and `bytes`, the newest whatever its size, and deletes the rest, each
    /// logged. Entries whose names are not of [`DataDir::quarantine`]'s making are left
    /// alone and not counted.
    fn prune_quarantine_to(&self, files: usize, bytes: u64) -> io::Result<Vec<PathBuf>> {
        let folder = self.dir.join(QUARANTINE_DIR);
        let entries = match fs::read_dir(&folder) {
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
            entries => entries?,
        };
        let mut held = Vec::new();
        for entry in entries {
            let entry = entry?;
            let Ok(name) = entry.file_name().into_string() else {
                continue;
            };
            let Some(when) = set_aside_at(&name) else {
                continue;
            };
            // Not followed: a symlink counts as itself, a directory as its own entry.
            let meta = entry.metadata()?;
            held.push((when, name, meta.len(), meta.is_dir()));
        }
        held.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| b.1.cmp(&a.1)));
        let (mut kept, mut total) = (0, 0u64);
        let mut deleted = Vec::new();
        for (_, name, len, is_dir) in held {
            let fits = kept < files && total.saturating_add(len) <= bytes;
            if kept == 0 || (fits && deleted.is_empty()) {
                kept += 1;
                total = total.saturating_add(len);
                continue;
            }
            let path = folder.join(&name);
            if is_dir {
                fs::remove_dir_all(&path)?;
            } else {
                fs::remove_file(&path)?;
            }
            tracing::warn!(
                file = %path.display(),
                "deleted from the quarantine, which keeps the newest {files} files and \
                 {bytes} bytes"
            );
            deleted.push(path);
        }
        if !deleted.is_empty() {
            sync_dir(&folder)?;
        }
        Ok(deleted)
    }
}

/// When a quarantined entry was set aside, from its name `{file}.{secs}.{n}`: the
/// seconds, then the file's name and counter, which order the entries one start-up's scan
/// set aside in the same second as it set them aside.
fn set_aside_at(name: &str) -> Option<(u64, String, u32)> {
    let (rest, n) = name.rsplit_once('.')?;
    let (file, secs) = rest.rsplit_once('.')?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if file.is_empty() || !digits(secs) || !digits(n) {
        return None;
    }
    Some((secs.parse().ok()?, file.to_string(), n.parse().ok()?))
}

/// A map file's state, and whether it was unsealed; the error says why it is no map `stem`.
fn read_map(stem: &str, bytes: &[u8]) -> Result<(MapState, bool), String> {
    let (body, unsealed) = match unseal("map", bytes) {
        Ok(Some(body)) => (body, false),
        Ok(None) => (bytes, true),
        Err(e) => return Err(e.to_string()),
    };
    let state: MapState =
        serde_json::from_slice(body).map_err(|e| format!("not a map file: {e}"))?;
    if state.map != stem {
        return Err(format!(
            "it holds map {:?}, and map {stem:?}'s file is {stem}{MAP_SUFFIX}",
            state.map
        ));
    }
    Ok((state, unsealed))
}

fn read_record(stem: &str, bytes: &[u8]) -> Result<u64, String> {
    let body = unseal("record", bytes)
        .map_err(|e| e.to_string())?
        .ok_or("not a sealed version record")?;
    let record: Record =
        serde_json::from_slice(body).map_err(|e| format!("not a version record: {e}"))?;
    if record.map != stem {
        return Err(format!(
            "it records map {:?}, and map {stem:?}'s record is {stem}{RECORD_SUFFIX}",
            record.map
        ));
    }
    Ok(record.ceiling)
}

fn describe(meta: &fs::Metadata) -> &'static str {
    let t = meta.file_type();
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
        if t.is_block_device() || t.is_char_device() {
            return "a device";
        }
    }
    if t.is_symlink() {
        "a symbolic link"
    } else if t.is_dir() {
        "a directory"
    } else {
        "not a file"
    }
}

/// Opens for reading without following a symlink or waiting on a FIFO's writer, should
/// the entry have changed since it was looked at.
fn open_no_block(path: &Path) -> io::Result<File> {
    let mut options = OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK | libc::O_NOFOLLOW);
    }
    options.open(path)
}

fn sync_dir(dir: &Path) -> io::Result<()> {
    File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_say_what_a_file_is() {
        assert_eq!(role("warehouse.json"), FileRole::Map("warehouse"));
        assert_eq!(role("warehouse.bak.json"), FileRole::Map("warehouse.bak"));
        assert_eq!(role("warehouse.version"), FileRole::Record("warehouse"));
        assert_eq!(role(".warehouse.json.tmp"), FileRole::Temporary);
        assert_eq!(role(".warehouse.version.tmp"), FileRole::Temporary);
        assert_eq!(role(".warehouse.json.17.tmp"), FileRole::Temporary);
        assert_eq!(role("README"), FileRole::Other);
        assert_eq!(role(QUARANTINE_DIR), FileRole::Other);
    }

    #[test]
    fn quarantine_overwrites_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let data = DataDir::open(dir.path()).unwrap();
        let mut moved = Vec::new();
        for k in 0..3 {
            fs::write(dir.path().join("x.json"), format!("{k}")).unwrap();
            moved.push(data.quarantine("x.json", "test").unwrap().to);
        }
        for (k, to) in moved.iter().enumerate() {
            assert_eq!(fs::read_to_string(to).unwrap(), format!("{k}"));
        }
    }

    /// A staged file is in place only once committed; one dropped uncommitted leaves
    /// nothing behind, and two staged for one map never share a temporary file.
    #[test]
    fn a_staged_map_is_in_place_only_once_committed() {
        let dir = tempfile::tempdir().unwrap();
        let data = DataDir::open(dir.path()).unwrap();
        let state = |version| MapState {
            map: "m".into(),
            version,
            ..MapState::default()
        };
        let (first, second) = (
            data.stage(&state(1)).unwrap(),
            data.stage(&state(2)).unwrap(),
        );
        assert_ne!(first.tmp, second.tmp);
        assert!(!data.map_path("m").exists());
        drop(first);
        data.commit(second).unwrap();
        let mut names: Vec<String> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, ["m.json"]);
        let (loaded, unsealed) = read_map("m", &fs::read(data.map_path("m")).unwrap()).unwrap();
        assert_eq!((loaded.version, unsealed), (2, false));
    }

    #[test]
    fn set_aside_names_say_when() {
        assert_eq!(
            set_aside_at("a.b.json.1700000000.2"),
            Some((1_700_000_000, "a.b.json".into(), 2))
        );
        for name in [
            "notes.txt",
            "x.json.12",
            ".12.3",
            "x.json.12.",
            "x.json.-1.0",
        ] {
            assert_eq!(set_aside_at(name), None, "{name}");
        }
    }

    /// The newest files are kept, up to the count and the bytes; the newest always;
    /// what is not of the quarantine's making is neither counted nor deleted.
    #[test]
    fn the_quarantine_keeps_the_newest_within_its_bounds() {
        let dir = tempfile::tempdir().unwrap();
        let data = DataDir::open(dir.path()).unwrap();
        let folder = dir.path().join(QUARANTINE_DIR);
        fs::create_dir_all(&folder).unwrap();
        let names: Vec<String> = (0..10).map(|k| format!("x.json.{}.0", 1000 + k)).collect();
        for (k, name) in names.iter().enumerate() {
            fs::write(folder.join(name), vec![b'x'; 100 * (k + 1)]).unwrap();
        }
        fs::create_dir(folder.join("d.json.999.0")).unwrap();
        fs::write(folder.join("notes.txt"), "the operator's own").unwrap();
        let left = || {
            let mut names: Vec<String> = fs::read_dir(&folder)
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect();
            names.sort();
            names
        };

        // By count: the four newest.
        let deleted = data.prune_quarantine_to(4, u64::MAX).unwrap();
        assert_eq!(deleted.len(), 7, "{deleted:?}");
        let mut want: Vec<String> = names[6..].to_vec();
        want.push("notes.txt".into());
        want.sort();
        assert_eq!(left(), want);

        // By bytes: 1,000 + 900 fit in 2,000, 800 more do not.
        data.prune_quarantine_to(64, 2000).unwrap();
        let mut want: Vec<String> = names[8..].to_vec();
        want.push("notes.txt".into());
        want.sort();
        assert_eq!(left(), want);

        // The newest is kept even when it alone is over.
        data.prune_quarantine_to(64, 10).unwrap();
        assert_eq!(left(), ["notes.txt", names[9].as_str()]);
        assert!(data.prune_quarantine_to(64, 10).unwrap().is_empty());
    }
}
