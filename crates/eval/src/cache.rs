//! The on-disk cache shared by every stage.
//!
//! Each stage's output is stored under `<cache>/<stage>/<key>/`, where the
//! key is a stable hash of the stage name, a format version, the stage's
//! configuration and the keys of its inputs. The hash is BLAKE3 over the
//! configuration's JSON serialisation (struct fields in declaration order),
//! so it does not depend on the order of keys in a TOML file, on the build
//! or on the machine. Writes are atomic; reads verify a checksum and report
//! a corrupt entry instead of using it.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;

/// A stable cache key: 32 hex digits of a BLAKE3 hash.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CacheKey(String);

impl CacheKey {
    /// The key of a stage output: stage name, format version, the stage's
    /// configuration and the keys of its inputs.
    pub fn new<T: Serialize>(stage: &str, version: u32, config: &T, inputs: &[&CacheKey]) -> Self {
        let mut hasher = blake3::Hasher::new();
        hasher.update(stage.as_bytes());
        hasher.update(&[0]);
        hasher.update(&version.to_le_bytes());
        let json = serde_json::to_vec(config).expect("configuration structs always serialise");
        hasher.update(&(json.len() as u64).to_le_bytes());
        hasher.update(&json);
        for input in inputs {
            hasher.update(input.0.as_bytes());
        }
        Self::from_hash(hasher.finalize())
    }

    /// The key of raw bytes (an image file, a list of pairs).
    pub fn of_bytes(bytes: &[u8]) -> Self {
        Self::from_hash(blake3::hash(bytes))
    }

    fn from_hash(hash: blake3::Hash) -> Self {
        Self(hash.to_hex()[..32].to_string())
    }

    /// The key as text (a folder or file name).
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The full 32 bytes of the hash of this key, for formats that store a
    /// fixed-size training-set hash.
    pub fn digest(&self) -> [u8; 32] {
        *blake3::hash(self.0.as_bytes()).as_bytes()
    }
}

impl std::fmt::Display for CacheKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The cache folder of one run of the pipeline, locked against a second
/// writer for as long as this value lives.
pub struct Cache {
    root: PathBuf,
    _lock: fs::File,
}

impl Cache {
    /// The cache folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Opens (creating it if needed) the cache in `root` and takes its lock;
    /// fails at once, naming the lock file, if another run holds it.
    pub fn open(root: &Path) -> Result<Self> {
        fs::create_dir_all(root)
            .with_context(|| format!("creating the cache folder {}", root.display()))?;
        let lock_path = root.join("cache.lock");
        let lock = fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .with_context(|| format!("opening {}", lock_path.display()))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => bail!(
                "another run is using the cache {} (lock {} is held); wait for it or pass another --cache-dir",
                root.display(),
                lock_path.display()
            ),
            Err(fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", lock_path.display()));
            }
        }
        remove_temporaries(root);
        Ok(Self {
            root: root.to_path_buf(),
            _lock: lock,
        })
    }

    /// The folder of one stage output, created if needed.
    pub fn entry_dir(&self, stage: &str, key: &CacheKey) -> Result<PathBuf> {
        let dir = self.root.join(stage).join(key.as_str());
        fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(dir)
    }
}

/// Removes the temporary files (`*.tmp`) that writers killed before their
/// rename left under `dir`; run with the cache's lock held, so no writer of
/// this cache is alive.
fn remove_temporaries(dir: &Path) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        match entry.file_type() {
            Ok(kind) if kind.is_dir() => remove_temporaries(&path),
            Ok(kind) if kind.is_file() && path.extension().is_some_and(|e| e == "tmp") => {
                let _ = fs::remove_file(&path);
            }
            _ => {}
        }
    }
}

const BLOB_MAGIC: &[u8; 8] = b"VSIMBLOB";

/// Writes `payload` atomically with a header (magic, length) and a BLAKE3
/// checksum, so that [`read_blob`] can tell a complete entry from a damaged one.
pub fn write_blob(path: &Path, payload: &[u8]) -> Result<()> {
    let mut bytes = Vec::with_capacity(payload.len() + 48);
    bytes.extend_from_slice(BLOB_MAGIC);
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(blake3::hash(payload).as_bytes());
    bytes.extend_from_slice(payload);
    dataset::write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))
}

/// What [`read_blob`] found.
pub enum Blob {
    /// No entry yet.
    Missing,
    /// The entry is damaged (truncated, wrong magic or checksum); the reason.
    Corrupt(String),
    /// The payload of a complete, verified entry.
    Valid(Vec<u8>),
}

/// Reads and verifies an entry written by [`write_blob`].
pub fn read_blob(path: &Path) -> Result<Blob> {
    let bytes = match fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Blob::Missing),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    if bytes.len() < 48 || &bytes[..8] != BLOB_MAGIC {
        return Ok(Blob::Corrupt("bad header".into()));
    }
    let length = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes")) as usize;
    let payload = &bytes[48..];
    if payload.len() != length {
        return Ok(Blob::Corrupt(format!(
            "{} payload bytes, header says {length}",
            payload.len()
        )));
    }
    if blake3::hash(payload).as_bytes() != &bytes[16..48] {
        return Ok(Blob::Corrupt("checksum mismatch".into()));
    }
    Ok(Blob::Valid(payload.to_vec()))
}

/// A stage output read from the cache or computed, with its stored bytes.
pub struct Cached<T> {
    /// The output.
    pub value: T,
    /// Its bytes as stored (the payload of its blob).
    pub bytes: Vec<u8>,
    /// Whether it came from the cache.
    pub from_cache: bool,
}

/// The one way a cached stage output is read or made: the blob at `path`
/// if it is complete and `decode` accepts it; else `compute` runs and its
/// bytes are stored. A damaged or unreadable entry is named in a warning
/// (with `what` it holds) and recomputed, never used and never silently
/// replaced.
pub fn get_or_compute<T>(
    path: &Path,
    what: &str,
    decode: impl FnOnce(&[u8]) -> std::result::Result<T, String>,
    compute: impl FnOnce() -> Result<(T, Vec<u8>)>,
) -> Result<Cached<T>> {
    match read_blob(path)? {
        Blob::Valid(bytes) => match decode(&bytes) {
            Ok(value) => {
                return Ok(Cached {
                    value,
                    bytes,
                    from_cache: true,
                });
            }
            Err(why) => eprintln!(
                "warning: recomputing the {what} in {}: it is unreadable ({why})",
                path.display()
            ),
        },
        Blob::Corrupt(why) => eprintln!(
            "warning: recomputing the {what} in {}: it is damaged ({why})",
            path.display()
        ),
        Blob::Missing => {}
    }
    let (value, bytes) = compute()?;
    write_blob(path, &bytes)?;
    Ok(Cached {
        value,
        bytes,
        from_cache: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cache_opens_clean_of_temporary_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let deep = dir.path().join("features").join("key");
        std::fs::create_dir_all(&deep).expect("mkdir");
        std::fs::write(deep.join(".a.surf.123-4.tmp"), b"half").expect("stale");
        std::fs::write(deep.join("a.surf"), b"kept").expect("entry");
        let _cache = Cache::open(dir.path()).expect("opens");
        assert!(!deep.join(".a.surf.123-4.tmp").exists());
        assert!(deep.join("a.surf").exists());
    }

    #[test]
    fn get_or_compute_reads_verified_entries_and_recomputes_damaged_ones() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("entry");
        let decode = |bytes: &[u8]| -> std::result::Result<u32, String> {
            std::str::from_utf8(bytes)
                .map_err(|e| e.to_string())?
                .parse()
                .map_err(|e: std::num::ParseIntError| e.to_string())
        };
        let computed = std::cell::Cell::new(0);
        let compute = |value: u32| {
            computed.set(computed.get() + 1);
            Ok((value, value.to_string().into_bytes()))
        };
        let first = get_or_compute(&path, "number", decode, || compute(7)).expect("computed");
        assert!(!first.from_cache && first.value == 7);
        let again = get_or_compute(&path, "number", decode, || compute(8)).expect("cached");
        assert!(again.from_cache && again.value == 7 && computed.get() == 1);
        // A flipped byte: damaged, recomputed.
        let mut bytes = std::fs::read(&path).expect("read");
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&path, &bytes).expect("damage");
        let repaired = get_or_compute(&path, "number", decode, || compute(9)).expect("recomputed");
        assert!(!repaired.from_cache && repaired.value == 9 && computed.get() == 2);
        // A verified entry the decoder refuses: recomputed too.
        write_blob(&path, b"not a number").expect("write");
        let refused = get_or_compute(&path, "number", decode, || compute(10)).expect("recomputed");
        assert!(!refused.from_cache && refused.value == 10);
        assert_eq!(
            get_or_compute(&path, "number", decode, || compute(11))
                .expect("cached")
                .value,
            10
        );
    }

    #[derive(Serialize)]
    struct Config {
        a: u32,
        b: f64,
    }

    #[test]
    fn keys_depend_on_every_part() {
        let base = CacheKey::new("stage", 1, &Config { a: 1, b: 0.5 }, &[]);
        assert_eq!(
            base,
            CacheKey::new("stage", 1, &Config { a: 1, b: 0.5 }, &[])
        );
        assert_ne!(
            base,
            CacheKey::new("stage", 2, &Config { a: 1, b: 0.5 }, &[])
        );
        assert_ne!(
            base,
            CacheKey::new("other", 1, &Config { a: 1, b: 0.5 }, &[])
        );
        assert_ne!(
            base,
            CacheKey::new("stage", 1, &Config { a: 1, b: 0.25 }, &[])
        );
        assert_ne!(
            base,
            CacheKey::new("stage", 1, &Config { a: 1, b: 0.5 }, &[&base])
        );
        assert_eq!(base.as_str().len(), 32);
    }

    #[test]
    fn blob_round_trip_and_damage_detection() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("entry.bin");
        assert!(matches!(read_blob(&path).expect("read"), Blob::Missing));
        write_blob(&path, b"hello world").expect("write");
        assert!(matches!(read_blob(&path).expect("read"), Blob::Valid(p) if p == b"hello world"));
        let mut bytes = fs::read(&path).expect("read");
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        fs::write(&path, &bytes).expect("write");
        assert!(matches!(read_blob(&path).expect("read"), Blob::Corrupt(_)));
        fs::write(&path, &bytes[..20]).expect("write");
        assert!(matches!(read_blob(&path).expect("read"), Blob::Corrupt(_)));
    }

    #[test]
    fn second_cache_on_the_same_folder_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let first = Cache::open(dir.path()).expect("first");
        let second = Cache::open(dir.path());
        assert!(second.is_err());
        drop(first);
        assert!(Cache::open(dir.path()).is_ok());
    }
}
