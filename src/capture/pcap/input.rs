//! Where a [`super::PcapReader`] gets its bytes: a memory-mapped file, read in place, or any
//! byte stream, read into a record buffer.
//!
//! A capture file is mapped where the system allows it (a regular, non-empty file): records
//! are then read where they lie in the page cache, with no `read()` copy into a buffer and
//! no copy from that buffer into the record buffer. Pipes, sockets, terminals and files that
//! `mmap` refuses are read through `read()` instead, as is any [`Read`] given to
//! `from_reader`. Both give the same bytes, and so the same records and errors.
//!
//! A file that grows while it is replayed (a capture still being written) is read on past
//! the end of the mapping with `read()`. A file cut shorter while mapped is the one thing
//! a mapping cannot survive: reading a page past the new end raises SIGBUS. Replaying a
//! capture that another program truncates at the same time is not supported.

use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom};
use std::ops::Range;
use std::ptr::NonNull;

/// How far ahead of the read position the mapped bytes are prefetched (see
/// `Mapped::prefetch`): a third of a DUAL lidar packet's fragments.
const PREFETCH_AHEAD: usize = 8 << 10;

/// How many bytes of the mapping are entered into the page tables at once, ahead of the
/// read position (see `Mapped::populate`): a few dozen lidar packets.
const POPULATE_WINDOW: usize = 1 << 20;

/// A read-only private mapping of a whole file, unmapped on drop.
struct Map {
    ptr: NonNull<u8>,
    len: usize,
    /// The system's page size (a power of two).
    page: usize,
}

// SAFETY: the mapping is read-only memory owned by this value alone; reading it from any
// thread is as sound as reading it from the thread that mapped it.
unsafe impl Send for Map {}
// SAFETY: as above; `&Map` only ever reads.
unsafe impl Sync for Map {}

impl Map {
    /// Maps `file` if it is a regular, non-empty file that `mmap` accepts; `None` otherwise
    /// (the caller then reads it).
    fn of(file: &File) -> Option<Map> {
        use std::os::fd::AsRawFd;
        let meta = file.metadata().ok()?;
        if !meta.file_type().is_file() {
            return None;
        }
        let len = usize::try_from(meta.len()).ok().filter(|&l| l > 0)?;
        // SAFETY: a fresh mapping at an address of the kernel's choosing, of a descriptor
        // that is open for the duration of the call; nothing is overwritten.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ,
                libc::MAP_PRIVATE,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return None;
        }
        // SAFETY: `p..p + len` is the mapping just made. The advice (read ahead, drop pages
        // behind) changes no contents, and failing to take it is harmless.
        unsafe { libc::madvise(p, len, libc::MADV_SEQUENTIAL) };
        let page = crate::pages::size().unwrap_or(4096);
        Some(Map {
            ptr: NonNull::new(p.cast())?,
            len,
            page,
        })
    }

    fn bytes(&self) -> &[u8] {
        // SAFETY: `ptr..ptr + len` is mapped readable until `drop`, and `&self` keeps it so
        // for the borrow. The file could be changed under the mapping by another program
        // (the module docs say what is not supported); for the bytes of a capture being
        // replayed that would be a corrupt capture, which the parser handles as any other.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl Drop for Map {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `of`, unmapped once; no borrow of it outlives `self`.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), self.len) };
    }
}

/// A mapped file and the read position in it.
struct Mapped {
    map: Map,
    pos: usize,
    /// The mapping up to here has been populated (`populate`); the whole mapping once
    /// populating is found unsupported.
    populated: usize,
    /// The file, kept to read what was appended after it was mapped.
    file: File,
    /// Set once reading goes past the end of the mapping in a file that has grown.
    tail: Option<BufReader<File>>,
}

impl Mapped {
    /// Before `n` bytes are read at `pos`: makes sure the page tables map them, and up to
    /// [`POPULATE_WINDOW`] beyond, with one `madvise(MADV_POPULATE_READ)` per window. A
    /// mapping starts with no page mapped, and each first touch of its pages would otherwise
    /// be a page fault (the kernel maps 16 pages around it): per DUAL lidar packet two
    /// exceptions into the kernel. Measured with `examples/pcap_profile` (file -> scans
    /// alone, a virtual machine): 0-6% faster, the mapping work itself (~20% of the time)
    /// being unchanged, as it is for any reader of a mapping. Populating a window in one
    /// call does the same mapping work without them, and only for what is about to be read,
    /// so a capture of many gigabytes is not read in at open (as `MAP_POPULATE` would). The
    /// advice changes no contents; kernels before 5.14 refuse it (EINVAL), and then pages are
    /// faulted in as before.
    #[inline]
    fn populate(&mut self, n: usize) {
        if self.pos + n <= self.populated {
            return;
        }
        let from = self.populated.max(self.pos) & !(self.map.page - 1);
        let to = (self.pos + n + POPULATE_WINDOW).min(self.map.len);
        // SAFETY: `from..to` lies within the mapping (`from` page-aligned, as the mapping's
        // start is), which stays mapped while `self.map` lives; populating reads nothing
        // into the program and writes nothing.
        let r = unsafe {
            libc::madvise(
                self.map.ptr.as_ptr().add(from).cast(),
                to - from,
                libc::MADV_POPULATE_READ,
            )
        };
        // Refused (an old kernel) or failed part way (an I/O error, a file cut short): stop
        // asking; reading the pages faults them in, or reports the error, as without it.
        self.populated = if r == 0 { to } else { self.map.len };
    }

    /// Before `n` bytes are read at `pos`: asks for the bytes `PREFETCH_AHEAD` further on.
    /// The first read of a capture's bytes comes from memory (the page cache), and without
    /// this the copy out of the mapping waits for each line (the hardware prefetcher stops at
    /// every page); measured in the decode bench, file -> scans ran ~15% faster with it.
    #[inline]
    fn prefetch(&self, n: usize) {
        #[cfg(target_arch = "x86_64")]
        {
            use core::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
            let bytes = self.map.bytes();
            let from = (self.pos + PREFETCH_AHEAD) & !63;
            let to = (self.pos + PREFETCH_AHEAD + n).min(bytes.len());
            for at in (from..to).step_by(64) {
                if let Some(b) = bytes.get(at) {
                    // SAFETY: PREFETCHT0 is part of SSE, which every x86_64 CPU has; a
                    // prefetch only hints the cache, never faults (a page not mapped in yet
                    // is skipped), and reads or writes nothing visible to the program.
                    unsafe { _mm_prefetch::<_MM_HINT_T0>(std::ptr::from_ref(b).cast()) };
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = n;
    }
}

enum Kind<R> {
    Stream(R),
    Mapped(Box<Mapped>),
}

/// The reader's byte source and the current record (the bytes of the last `read_record`).
pub(super) struct Input<R> {
    kind: Kind<R>,
    /// Holds records read from a stream (or across the end of a mapping); allocated when
    /// first needed, so a mapped file never has one.
    buffer: Box<[u8]>,
    /// The current record: `buffer[..n]` from a stream, or a range of the mapping.
    record: Record,
}

#[derive(Clone)]
enum Record {
    Buffer(usize),
    Mapped(Range<usize>),
}

impl<R: Read> Input<R> {
    /// Reads `input` through a record buffer of `capacity` bytes.
    pub(super) fn stream(input: R, capacity: usize) -> Self {
        Input {
            kind: Kind::Stream(input),
            buffer: vec![0u8; capacity].into_boxed_slice(),
            record: Record::Buffer(0),
        }
    }

    /// Whether the input is a mapped file.
    #[cfg(test)]
    pub(super) fn is_mapped(&self) -> bool {
        matches!(self.kind, Kind::Mapped(_))
    }

    /// The current record's bytes: what the last [`Input::read_record`] read.
    pub(super) fn record(&self) -> &[u8] {
        match (&self.record, &self.kind) {
            (Record::Mapped(r), Kind::Mapped(m)) => m.map.bytes().get(r.clone()).unwrap_or(&[]),
            (Record::Buffer(n), _) => self.buffer.get(..*n).unwrap_or(&[]),
            (Record::Mapped(_), Kind::Stream(_)) => &[],
        }
    }

    /// Makes the next `n` bytes the current record; returns how many there were (fewer at
    /// the end of the input). `n` is at most `capacity` (the caller's record limit).
    pub(super) fn read_record(&mut self, n: usize, capacity: usize) -> io::Result<usize> {
        if let Kind::Mapped(m) = &mut self.kind {
            if m.tail.is_none() && m.pos + n <= m.map.len {
                m.populate(n);
                m.prefetch(n);
                self.record = Record::Mapped(m.pos..m.pos + n);
                m.pos += n;
                return Ok(n);
            }
        }
        // A stream, or a read across the end of the mapping: through the buffer.
        if self.buffer.len() < capacity {
            self.buffer = vec![0u8; capacity].into_boxed_slice();
        }
        let n = n.min(self.buffer.len());
        let got = self.read_into(n)?;
        self.record = Record::Buffer(got);
        Ok(got)
    }

    /// Reads into the start of the buffer, up to `n` bytes.
    fn read_into(&mut self, n: usize) -> io::Result<usize> {
        let Input { kind, buffer, .. } = self;
        let buf = buffer.get_mut(..n).unwrap_or(&mut []);
        read_full(kind, buf)
    }

    /// Fills `buf` as far as the input goes; returns how much was read.
    pub(super) fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        read_full(&mut self.kind, buf)
    }

    /// Skips `n` bytes; returns how many there were.
    pub(super) fn skip(&mut self, n: u64) -> io::Result<u64> {
        if let Kind::Mapped(m) = &mut self.kind {
            if m.tail.is_none() {
                let left = (m.map.len - m.pos) as u64;
                if n <= left {
                    m.pos += n as usize;
                    return Ok(n);
                }
            }
        }
        match &mut self.kind {
            Kind::Stream(r) => io::copy(&mut r.take(n), &mut io::sink()),
            Kind::Mapped(m) => {
                let from_map = (m.map.len - m.pos) as u64;
                m.pos = m.map.len;
                match m.tail_reader()? {
                    Some(t) => Ok(from_map + io::copy(&mut t.take(n - from_map), &mut io::sink())?),
                    None => Ok(from_map),
                }
            }
        }
    }
}

impl Input<BufReader<File>> {
    /// Maps `file` where it can, else reads it through a buffer.
    pub(super) fn file(file: File, capacity: usize) -> Self {
        match Map::of(&file) {
            Some(map) => Input {
                kind: Kind::Mapped(Box::new(Mapped {
                    map,
                    pos: 0,
                    populated: 0,
                    file,
                    tail: None,
                })),
                buffer: Box::new([]),
                record: Record::Buffer(0),
            },
            None => Self::stream(BufReader::with_capacity(1 << 16, file), capacity),
        }
    }
}

impl Mapped {
    /// The reader for what follows the mapping, once the file has grown past it; `None`
    /// while it has not (the end of the mapping is the end of the file).
    fn tail_reader(&mut self) -> io::Result<Option<&mut BufReader<File>>> {
        if self.tail.is_none() {
            let len = self.file.metadata()?.len();
            if len <= self.map.len as u64 {
                return Ok(None);
            }
            let mut f = self.file.try_clone()?;
            f.seek(SeekFrom::Start(self.map.len as u64))?;
            self.tail = Some(BufReader::with_capacity(1 << 16, f));
        }
        Ok(self.tail.as_mut())
    }
}

/// Reads until `buf` is full or the input ends; returns how much was read.
fn read_full<R: Read>(kind: &mut Kind<R>, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    if let Kind::Mapped(m) = kind {
        if m.tail.is_none() {
            m.populate(buf.len().min(m.map.len - m.pos));
            m.prefetch(buf.len());
            let bytes = m.map.bytes();
            let k = buf.len().min(bytes.len() - m.pos);
            if let (Some(d), Some(s)) = (buf.get_mut(..k), bytes.get(m.pos..m.pos + k)) {
                d.copy_from_slice(s);
            }
            m.pos += k;
            n = k;
            if n == buf.len() {
                return Ok(n);
            }
        }
    }
    let r: &mut dyn Read = match kind {
        Kind::Stream(r) => r,
        Kind::Mapped(m) => match m.tail_reader()? {
            Some(t) => t,
            None => return Ok(n),
        },
    };
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}
