//! NumPy `.npz` archives (a zip of `.npy` members, stored or deflated): members are read on
//! demand by key, so a file may hold other keys (SMPL files carry strings and sparse
//! matrices we never touch) without failing the load.

use crate::npy::{NpyArray, NpyError};
use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::Path;

/// Why a member could not be read.
#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    #[error("cannot open: {0}")]
    Io(#[from] std::io::Error),
    #[error("not a readable npz (zip) archive: {0}")]
    Zip(String),
    #[error("key `{0}` is missing")]
    Missing(String),
    #[error("key `{key}`: {source}")]
    Npy { key: String, source: NpyError },
}

/// An open archive: a file ([`Npz::open`]) or any seekable bytes ([`Npz::from_reader`]).
pub struct Npz<R = BufReader<File>> {
    zip: zip::ZipArchive<R>,
}

impl Npz {
    pub fn open(path: &Path) -> Result<Npz, NpzError> {
        Npz::from_reader(BufReader::new(File::open(path)?))
    }
}

impl<R: Read + Seek> Npz<R> {
    /// Reads the archive's directory from `r` (members are read on demand).
    pub fn from_reader(r: R) -> Result<Npz<R>, NpzError> {
        let zip = zip::ZipArchive::new(r).map_err(|e| NpzError::Zip(e.to_string()))?;
        Ok(Npz { zip })
    }

    /// The keys (member names without `.npy`).
    pub fn keys(&self) -> Vec<String> {
        self.zip
            .file_names()
            .filter_map(|n| n.ok())
            .map(|n| n.trim_end_matches(".npy").to_string())
            .collect()
    }

    /// Reads and parses member `key` (`key.npy`).
    pub fn array(&mut self, key: &str) -> Result<NpyArray, NpzError> {
        let name = format!("{key}.npy");
        let mut member = match self.zip.by_name(&name) {
            Ok(m) => m,
            Err(zip::result::ZipError::FileNotFound) => return Err(NpzError::Missing(key.into())),
            Err(e) => return Err(NpzError::Zip(format!("member {name}: {e}"))),
        };
        // The size is only a hint (a corrupt header may lie); cap the preallocation.
        let mut bytes = Vec::with_capacity((member.size() as usize).min(1 << 28));
        member
            .read_to_end(&mut bytes)
            .map_err(|e| NpzError::Zip(format!("member {name}: {e}")))?;
        NpyArray::parse(&bytes).map_err(|source| NpzError::Npy {
            key: key.into(),
            source,
        })
    }
}

/// Writes an `.npz` (deflate-compressed, like `np.savez_compressed`) array by array.
pub struct NpzWriter<W: std::io::Write + std::io::Seek> {
    zip: zip::ZipWriter<W>,
}

impl NpzWriter<std::io::BufWriter<File>> {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(NpzWriter::new(std::io::BufWriter::new(File::create(path)?)))
    }
}

impl<W: std::io::Write + std::io::Seek> NpzWriter<W> {
    pub fn new(w: W) -> Self {
        NpzWriter {
            zip: zip::ZipWriter::new(w),
        }
    }

    /// Adds `key.npy`; `data.len()` must equal the product of `shape`.
    pub fn add<E: crate::npy::Element>(
        &mut self,
        key: &str,
        shape: &[usize],
        data: &[E],
    ) -> std::io::Result<()> {
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .large_file(std::mem::size_of_val(data) > u32::MAX as usize / 2);
        self.zip
            .start_file(format!("{key}.npy"), opts)
            .map_err(std::io::Error::other)?;
        let mut buf = Vec::new();
        crate::npy::write_array(&mut buf, shape, data)?;
        std::io::Write::write_all(&mut self.zip, &buf)
    }

    pub fn finish(self) -> std::io::Result<W> {
        self.zip.finish().map_err(std::io::Error::other)
    }
}
