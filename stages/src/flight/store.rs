//! Append-only arrays of plain records: what a stage keeps for a whole flight.
//!
//! compare keeps every camera pose and the drone's whole track, about 70 MB an hour (issue
//! 12's soak); on the heap, a day-long run would hold gigabytes. [`Store::in_file`] keeps
//! them in a file mapped into memory instead: the kernel reads pages in as they are used, and
//! [`Store::release`] hands back the resident ones, so the process's memory stays flat however
//! long the flight. The file is also the stage's checkpoint: a restarted life opens it again
//! and carries on. [`Store::in_memory`] is the same array on the heap, for offline runs.
//!
//! The file: a head of one page (magic, the record's size, the count of whole records), then
//! the records. The count is written after each record, so a process killed mid-record leaves
//! every record before it whole, and the count says where they end. Room is reserved with
//! `posix_fallocate` before it is written through the mapping: a full disk is then an error
//! that names the file, not a SIGBUS on the write.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use bytemuck::Pod;

/// The head: magic, record size (u64), count (u64); the records start a page in.
const HEAD: usize = 4096;
const MAGIC: [u8; 8] = *b"PWSTORE1";
const COUNT_AT: usize = 16;
/// The first room reserved, in records; it doubles as the store fills.
const FIRST_ROOM: usize = 4096;

/// One mapping of a store's file, shared by the store and its snapshots. A grown store maps
/// the file again; a snapshot keeps the older, shorter mapping, which sees the same pages.
struct Mapping {
    ptr: *mut u8,
    bytes: usize,
}

// The mapping is plain memory: the store writes only past the count any snapshot was given,
// and readers read only below their own count.
unsafe impl Send for Mapping {}
unsafe impl Sync for Mapping {}

impl Mapping {
    fn new(file: &File, bytes: usize) -> std::io::Result<Mapping> {
        // SAFETY: a fresh shared mapping of a file this process holds open for writing.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                bytes,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        Ok(Mapping { ptr: ptr.cast(), bytes })
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly what `new` mapped; no reference into it outlives `self`.
        unsafe { libc::munmap(self.ptr.cast(), self.bytes) };
    }
}

enum Back<T> {
    Heap(Vec<T>),
    /// The store's own file: appended to.
    File {
        file: File,
        path: PathBuf,
        map: Arc<Mapping>,
        room: usize,
    },
    /// A snapshot of a file store: read only, its count fixed when it was taken.
    View(Arc<Mapping>),
}

/// An append-only array of `T`, on the heap or in a mapped file.
pub struct Store<T: Pod> {
    back: Back<T>,
    len: usize,
}

impl<T: Pod> Default for Store<T> {
    fn default() -> Self {
        Store::in_memory(0)
    }
}

impl<T: Pod> std::fmt::Debug for Store<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match &self.back {
            Back::Heap(_) => "heap",
            Back::File { .. } => "file",
            Back::View(_) => "view",
        };
        write!(f, "Store({kind}, {} records)", self.len)
    }
}

impl<T: Pod> Store<T> {
    pub fn in_memory(capacity: usize) -> Self {
        Store { back: Back::Heap(Vec::with_capacity(capacity)), len: 0 }
    }

    /// The store kept in `path`. `carry_on`: a restarted stage's, which keeps the whole records
    /// an earlier life wrote there; otherwise the file starts empty.
    pub fn in_file(path: &Path, carry_on: bool) -> Result<Self, String> {
        let fail = |what: &str, e: std::io::Error| format!("{}: {what}: {e}", path.display());
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| fail("cannot open", e))?;
        let size = file.metadata().map_err(|e| fail("cannot read its size", e))?.len() as usize;
        let mut head = [0u8; COUNT_AT + 8];
        let kept = carry_on
            && size >= HEAD
            && std::os::unix::fs::FileExt::read_exact_at(&file, &mut head, 0).is_ok()
            && head[..8] == MAGIC
            && u64::from_ne_bytes(head[8..16].try_into().unwrap()) == Self::size() as u64;
        let len = if kept {
            (u64::from_ne_bytes(head[COUNT_AT..].try_into().unwrap()) as usize).min((size - HEAD) / Self::size())
        } else {
            0
        };
        if !kept {
            file.set_len(0).map_err(|e| fail("cannot empty it", e))?;
        }
        let room = FIRST_ROOM.max(len.next_power_of_two());
        let map = Self::reserve(&file, room).map_err(|e| fail("cannot make room", e))?;
        let mut s = Store { back: Back::File { file, path: path.to_path_buf(), map: Arc::new(map), room }, len };
        s.write_head();
        Ok(s)
    }

    fn size() -> usize {
        std::mem::size_of::<T>().max(1)
    }

    /// Room for `records` in the file, allocated on disk, and the file mapped whole.
    fn reserve(file: &File, records: usize) -> std::io::Result<Mapping> {
        let bytes = HEAD + records * Self::size();
        // SAFETY: plain call on an open descriptor.
        let r = unsafe { libc::posix_fallocate(file.as_raw_fd(), 0, bytes as libc::off_t) };
        if r != 0 {
            return Err(std::io::Error::from_raw_os_error(r));
        }
        Mapping::new(file, bytes)
    }

    fn write_head(&mut self) {
        if let Back::File { map, .. } = &self.back {
            // SAFETY: the head page is inside the mapping, and only the store writes it.
            unsafe {
                std::ptr::copy_nonoverlapping(MAGIC.as_ptr(), map.ptr, 8);
                (map.ptr.add(8) as *mut u64).write(Self::size() as u64);
            }
        }
        self.write_count();
    }

    /// The count of whole records, written after each record.
    fn write_count(&self) {
        if let Back::File { map, .. } = &self.back {
            // SAFETY: as in `write_head`.
            unsafe { std::ptr::write_volatile(map.ptr.add(COUNT_AT) as *mut u64, self.len as u64) };
        }
    }

    pub fn push(&mut self, value: T) -> Result<(), String> {
        match &mut self.back {
            Back::Heap(v) => v.push(value),
            Back::View(_) => return Err("a snapshot of a store is read only".into()),
            Back::File { file, path, map, room } => {
                if self.len == *room {
                    let grown = Self::reserve(file, *room * 2)
                        .map_err(|e| format!("{}: cannot make room for {} records: {e}", path.display(), *room * 2))?;
                    *map = Arc::new(grown);
                    *room *= 2;
                }
                // SAFETY: record `len` lies inside the mapping (len < room), past every record a
                // snapshot reads; HEAD and the record size keep it aligned for T.
                unsafe { (map.ptr.add(HEAD + self.len * Self::size()) as *mut T).write(value) };
            }
        }
        self.len += 1;
        self.write_count();
        Ok(())
    }

    /// Keeps the first `n` records (a restart's, to match another store's count).
    pub fn truncate(&mut self, n: usize) {
        if let Back::Heap(v) = &mut self.back {
            v.truncate(n);
        }
        if matches!(self.back, Back::View(_)) {
            return;
        }
        self.len = self.len.min(n);
        self.write_count();
    }

    pub fn as_slice(&self) -> &[T] {
        let map = match &self.back {
            Back::Heap(v) => return v,
            Back::File { map, .. } | Back::View(map) => map,
        };
        // SAFETY: the first `len` records were written as T (by this life, or an earlier one
        // of the same build: the head's record size matched); T is Pod, so any bytes are a T.
        unsafe { std::slice::from_raw_parts(map.ptr.add(HEAD) as *const T, self.len) }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The first `n` records (all, if fewer), for another thread, or for a reader that must
    /// not see what came after them: a copy on the heap, a view of the same pages for a file
    /// (the store goes on appending past it).
    pub fn prefix(&self, n: usize) -> Store<T> {
        let len = n.min(self.len);
        match &self.back {
            Back::Heap(v) => Store { back: Back::Heap(v[..len].to_vec()), len },
            Back::File { map, .. } | Back::View(map) => Store { back: Back::View(map.clone()), len },
        }
    }

    /// Hands the resident pages of a file store back to the kernel, but for those of the
    /// last `keep` records (the ones about to be used again). Nothing is lost: the pages are
    /// the file's, and a later read pages them in again.
    pub fn release(&self, keep: usize) {
        let Back::File { map, .. } = &self.back else { return };
        let page = 4096;
        let end = (HEAD + self.len.saturating_sub(keep) * Self::size()) / page * page;
        if end > HEAD {
            // SAFETY: whole pages inside the mapping; MADV_DONTNEED on a shared file mapping
            // drops only this process's view of them (dirty ones are still written back).
            unsafe { libc::madvise(map.ptr.add(HEAD).cast(), end - HEAD, libc::MADV_DONTNEED) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("posewatch-store-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A file store holds what a heap store holds, through growth, a release and a snapshot (a prefix);
    /// a restart carries on after the last whole record, and a first start empties the file.
    #[test]
    fn a_file_store_keeps_what_the_heap_keeps() {
        let d = dir("keeps");
        let path = d.join("s");
        let (mut heap, mut file) = (Store::<[f64; 3]>::in_memory(0), Store::<[f64; 3]>::in_file(&path, false).unwrap());
        for k in 0..10_000 {
            let v = [k as f64, -(k as f64), 0.5];
            heap.push(v).unwrap();
            file.push(v).unwrap();
            if k == 5000 {
                file.release(10);
            }
        }
        let snap = file.prefix(file.len());
        file.push([1.0; 3]).unwrap();
        assert_eq!(snap.len(), 10_000);
        assert_eq!(snap.as_slice(), heap.as_slice());
        assert!(
            snap.prefix(snap.len()).len() == 10_000 && Store::push(&mut file.prefix(file.len()), [0.0; 3]).is_err()
        );
        assert_eq!(file.prefix(5).as_slice(), &heap.as_slice()[..5]);
        drop(file);
        let again = Store::<[f64; 3]>::in_file(&path, true).unwrap();
        assert_eq!(again.len(), 10_001);
        assert_eq!(&again.as_slice()[..10_000], heap.as_slice());
        // A record of another size is not read as these.
        assert_eq!(Store::<[f64; 2]>::in_file(&path, true).unwrap().len(), 0);
        assert_eq!(Store::<[f64; 3]>::in_file(&path, false).unwrap().len(), 0);
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// A process killed while writing a record leaves the count at the records before it: a
    /// count written by hand past the file's end is cut to what the file holds.
    #[test]
    fn a_count_past_the_end_is_cut_to_the_whole_records() {
        let d = dir("cut");
        let path = d.join("s");
        let mut s = Store::<u64>::in_file(&path, false).unwrap();
        for k in 0..100 {
            s.push(k).unwrap();
        }
        drop(s);
        let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        std::os::unix::fs::FileExt::write_all_at(&f, &1_000_000u64.to_ne_bytes(), COUNT_AT as u64).unwrap();
        f.set_len((HEAD + 8 * 50 + 3) as u64).unwrap();
        let s = Store::<u64>::in_file(&path, true).unwrap();
        assert_eq!(s.as_slice(), (0..50).collect::<Vec<u64>>().as_slice());
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// A full disk is an error naming the file, not a SIGBUS: a store that fills its first
    /// room (4096 records of 4 KiB, 16 MiB) asks for 32 MiB, which a file-size limit of
    /// 20 MiB refuses as a full disk would. The limit is the process's, so the check runs in
    /// a child: this test binary again, with only the test below.
    #[test]
    fn no_room_names_the_file() {
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "flight::store::tests::no_room_in_a_child", "--nocapture", "--test-threads", "1"])
            .env("POSEWATCH_STORE_NO_ROOM", "1")
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && text.contains("refused:") && text.contains("cannot make room"),
            "{text}{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    #[test]
    fn no_room_in_a_child() {
        if std::env::var_os("POSEWATCH_STORE_NO_ROOM").is_none() {
            return;
        }
        let d = dir("room");
        let path = d.join("s");
        let mut s = Store::<[u8; 4096]>::in_file(&path, false).unwrap();
        // SAFETY: plain calls; this process runs only this test.
        unsafe {
            let mut r = std::mem::zeroed::<libc::rlimit>();
            libc::getrlimit(libc::RLIMIT_FSIZE, &mut r);
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            assert_eq!(
                libc::setrlimit(libc::RLIMIT_FSIZE, &libc::rlimit { rlim_cur: 20 << 20, rlim_max: r.rlim_max }),
                0
            );
        }
        let e = (0..FIRST_ROOM + 1).find_map(|_| s.push([7; 4096]).err()).expect("the second room is past the limit");
        assert!(e.contains(&path.display().to_string()), "{e}");
        assert_eq!(s.len(), FIRST_ROOM);
        assert!(s.as_slice().iter().all(|r| r[4095] == 7));
        println!("refused: {e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
