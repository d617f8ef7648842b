//! The analog file read ahead on its own thread.

use std::path::PathBuf;

use super::formats::{AnalogReader, AnalogRow, LabError};

/// Rows of the analog file parsed on their own thread, in batches, handed
/// over in file order; an error arrives after the rows before it, so the
/// forward pass sees exactly the sequence a direct reader gives.
#[derive(Debug)]
pub(super) struct Prefetch {
    rx: std::sync::mpsc::Receiver<(Vec<AnalogRow>, Option<LabError>)>,
    batch: std::vec::IntoIter<AnalogRow>,
    error: Option<LabError>,
    handle: Option<std::thread::JoinHandle<()>>,
    file: PathBuf,
}

/// Analog rows per batch of [`Prefetch`].
const PREFETCH_ROWS: usize = 4096;

impl Prefetch {
    pub(super) fn spawn(mut reader: AnalogReader) -> Self {
        let file = reader.file().to_owned();
        let (tx, rx) = std::sync::mpsc::sync_channel(4);
        let handle = std::thread::spawn(move || {
            loop {
                let mut batch = Vec::with_capacity(PREFETCH_ROWS);
                let mut end = None;
                while batch.len() < PREFETCH_ROWS {
                    match reader.next_row() {
                        Ok(Some(r)) => batch.push(r),
                        Ok(None) => {
                            end = Some(None);
                            break;
                        }
                        Err(e) => {
                            end = Some(Some(e));
                            break;
                        }
                    }
                }
                let last = end.is_some();
                // A closed channel: the forward pass stopped (its own error).
                if tx.send((batch, end.flatten())).is_err() || last {
                    return;
                }
            }
        });
        Self {
            rx,
            batch: Vec::new().into_iter(),
            error: None,
            handle: Some(handle),
            file,
        }
    }

    pub(super) fn next_row(&mut self) -> Result<Option<AnalogRow>, LabError> {
        loop {
            if let Some(r) = self.batch.next() {
                return Ok(Some(r));
            }
            if let Some(e) = self.error.take() {
                return Err(e);
            }
            match self.rx.recv() {
                Ok((b, e)) => {
                    self.batch = b.into_iter();
                    self.error = e;
                }
                Err(_) => {
                    if let Some(h) = self.handle.take()
                        && h.join().is_err()
                    {
                        return Err(LabError::Io {
                            file: self.file.clone(),
                            source: std::io::Error::other("the reading thread panicked"),
                        });
                    }
                    return Ok(None);
                }
            }
        }
    }
}
