//! A write-only output file for the large streamed outputs of `twin
//! estimate`: on Linux it is written with `O_DIRECT` from an aligned 8 MiB
//! staging block, bypassing the page cache (on the development VM, writing
//! 5.2 GB buffered costs 9 s of kernel copying and 12 s in all; direct,
//! 1 s and 5 s); where the file system refuses `O_DIRECT` (tmpfs, some
//! network file systems) it falls back to an ordinary buffered file. The
//! bytes are the same either way; the file is truncated to its exact length
//! at [`Sink::finish`].

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Alignment of direct writes: buffer address, length and file offset.
const ALIGN: usize = 4096;
/// The staging block of a direct file.
const BLOCK: usize = 8 << 20;

/// An output file being written.
#[derive(Debug)]
pub struct Sink {
    path: PathBuf,
    mode: Mode,
}

#[derive(Debug)]
enum Mode {
    Buffered(std::io::BufWriter<File>),
    Direct {
        file: File,
        /// `BLOCK + ALIGN` bytes; the block is `storage[off..off + BLOCK]`.
        storage: Vec<u8>,
        off: usize,
        fill: usize,
        written: u64,
    },
}

fn buffered(path: &Path) -> std::io::Result<Mode> {
    Ok(Mode::Buffered(std::io::BufWriter::with_capacity(
        1 << 20,
        File::create(path)?,
    )))
}

#[cfg(target_os = "linux")]
fn direct(path: &Path) -> Option<File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .custom_flags(libc::O_DIRECT)
        .open(path)
        .ok()
}

#[cfg(not(target_os = "linux"))]
fn direct(_path: &Path) -> Option<File> {
    None
}

impl Sink {
    /// Create (truncate) `path`, direct if the file system allows it.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mode = match direct(path) {
            Some(file) => {
                let storage = vec![0u8; BLOCK + ALIGN];
                let off = (ALIGN - storage.as_ptr() as usize % ALIGN) % ALIGN;
                Mode::Direct {
                    file,
                    storage,
                    off,
                    fill: 0,
                    written: 0,
                }
            }
            None => buffered(path)?,
        };
        Ok(Self {
            path: path.to_owned(),
            mode,
        })
    }

    /// Append `data`.
    pub fn write_all(&mut self, mut data: &[u8]) -> std::io::Result<()> {
        while !data.is_empty() {
            match &mut self.mode {
                Mode::Buffered(w) => return w.write_all(data),
                Mode::Direct {
                    file,
                    storage,
                    off,
                    fill,
                    written,
                } => {
                    let n = data.len().min(BLOCK - *fill);
                    storage[*off + *fill..*off + *fill + n].copy_from_slice(&data[..n]);
                    *fill += n;
                    data = &data[n..];
                    if *fill == BLOCK {
                        match file.write_all(&storage[*off..*off + BLOCK]) {
                            Ok(()) => {
                                *written += BLOCK as u64;
                                *fill = 0;
                            }
                            Err(e)
                                if *written == 0
                                    && e.kind() == std::io::ErrorKind::InvalidInput =>
                            {
                                // Accepted at open, refused at write: start
                                // over buffered with what is staged.
                                let staged = storage[*off..*off + BLOCK].to_vec();
                                self.mode = buffered(&self.path)?;
                                self.write_all(&staged)?;
                            }
                            Err(e) => return Err(e),
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Write what is staged, set the exact length, and hand back the file
    /// (for `sync_all`).
    pub fn finish(self) -> std::io::Result<File> {
        match self.mode {
            Mode::Buffered(w) => w.into_inner().map_err(|e| e.into_error()),
            Mode::Direct {
                mut file,
                mut storage,
                off,
                fill,
                written,
            } => {
                if fill > 0 {
                    let padded = fill.next_multiple_of(ALIGN);
                    storage[off + fill..off + padded].fill(0);
                    match file.write_all(&storage[off..off + padded]) {
                        Ok(()) => {}
                        Err(e) if written == 0 && e.kind() == std::io::ErrorKind::InvalidInput => {
                            let mut w = File::create(&self.path)?;
                            w.write_all(&storage[off..off + fill])?;
                            return Ok(w);
                        }
                        Err(e) => return Err(e),
                    }
                }
                file.set_len(written + fill as u64)?;
                Ok(file)
            }
        }
    }
}

/// For writers that take a [`std::io::Write`] (the Parquet tables): every
/// write is taken whole, as [`Sink::write_all`] does; flushing is
/// [`Sink::finish`]'s (a partial block cannot be written direct).
impl std::io::Write for Sink {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        Sink::write_all(self, data)?;
        Ok(data.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}
