//! The MCAP writer: a thread of its own that takes [`Record`]s over a bounded channel and never
//! drops one (a full channel blocks the sender, as a full disk buffer would).

use crate::{fox, Publisher, Record, RunShape, TelemetryError};
use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender};
use foxglove::{Context, McapCompression, McapWriteOptions};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// File name in the run folder.
pub const MCAP_FILE: &str = "trace.mcap";

/// Records the channel holds before the sender blocks: about 16 s at 1 kHz, 0.8 s at 20 kHz.
const CAPACITY: usize = 1 << 14;

/// The chunk bound in bytes; the time bounds (a second of plant or wall time) close a chunk
/// sooner at every rate this runtime runs (a 1 kHz trace message is about 500 B).
const CHUNK_BYTES: u64 = 4 << 20;

/// The longest a chunk stays open, in plant time and in wall time alike.
const CHUNK_SPAN: Duration = Duration::from_secs(1);

enum Msg {
    Record(Record),
    Attach {
        name: String,
        media_type: String,
        data: Vec<u8>,
    },
    Metadata {
        name: String,
        map: BTreeMap<String, String>,
    },
    Finish,
}

/// What the writer wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct McapStats {
    /// Records written (rows, updates, events).
    pub records: u64,
    /// Chunks closed by the time bound (the last one, closed by `finish`, not counted).
    pub chunks_flushed: u64,
}

/// An MCAP file being written by its own thread.
pub struct McapFile {
    tx: Sender<Msg>,
    join: Option<JoinHandle<Result<McapStats, TelemetryError>>>,
    path: PathBuf,
}

impl McapFile {
    /// Create `path` (replacing it) and start the writer; `rate_hz` places parameter updates
    /// in plant time.
    pub fn create(path: &Path, shape: RunShape, rate_hz: f64) -> Result<Self, TelemetryError> {
        let io = |source| TelemetryError::Io {
            path: path.display().to_string(),
            source,
        };
        let file = File::create(path).map_err(io)?;
        let ctx = Context::new();
        let options = McapWriteOptions::new()
            .compression(None::<McapCompression>)
            .chunk_size(Some(CHUNK_BYTES))
            .library(format!("hysteron {}", env!("CARGO_PKG_VERSION")));
        let handle = ctx
            .mcap_writer_with_options(options)
            .create(Committing::new(file))
            .map_err(fox("mcap writer"))?;
        let publisher = Publisher::new(&ctx, shape)?;
        let (tx, rx) = bounded(CAPACITY);
        let shown = path.display().to_string();
        let join = std::thread::Builder::new()
            .name("mcap".into())
            .spawn(move || run(ctx, handle, publisher, rx, rate_hz, shown))
            .map_err(io)?;
        Ok(McapFile {
            tx,
            join: Some(join),
            path: path.to_path_buf(),
        })
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Queue one record; blocks while the channel is full. An error means the writer has
    /// stopped, and is the writer's own error (a full disk names the file) when it had one.
    pub fn send(&mut self, r: Record) -> Result<(), TelemetryError> {
        if self.tx.send(Msg::Record(r)).is_ok() {
            return Ok(());
        }
        match self.join.take().map(|j| j.join()) {
            Some(Ok(Err(e))) => Err(e),
            _ => Err(TelemetryError::Stopped("MCAP")),
        }
    }

    /// Attach a file (the resolved config, a node report) to the recording.
    pub fn attach(
        &self,
        name: &str,
        media_type: &str,
        data: Vec<u8>,
    ) -> Result<(), TelemetryError> {
        self.tx
            .send(Msg::Attach {
                name: name.into(),
                media_type: media_type.into(),
                data,
            })
            .map_err(|_| TelemetryError::Stopped("MCAP"))
    }

    /// Write a metadata record.
    pub fn metadata(
        &self,
        name: &str,
        map: BTreeMap<String, String>,
    ) -> Result<(), TelemetryError> {
        self.tx
            .send(Msg::Metadata {
                name: name.into(),
                map,
            })
            .map_err(|_| TelemetryError::Stopped("MCAP"))
    }

    /// Write what is queued, the summary section and the footer; the file is complete.
    pub fn finish(mut self) -> Result<McapStats, TelemetryError> {
        let _ = self.tx.send(Msg::Finish);
        match self.join.take() {
            Some(j) => j.join().unwrap_or(Err(TelemetryError::Stopped("MCAP"))),
            // `send` already returned the writer's error.
            None => Err(TelemetryError::Stopped("MCAP")),
        }
    }
}

impl Drop for McapFile {
    fn drop(&mut self) {
        if let Some(j) = self.join.take() {
            let _ = self.tx.send(Msg::Finish);
            let _ = j.join();
        }
    }
}

fn run(
    ctx: std::sync::Arc<Context>,
    handle: foxglove::McapWriterHandle<Committing>,
    mut publisher: Publisher,
    rx: Receiver<Msg>,
    rate_hz: f64,
    path: String,
) -> Result<McapStats, TelemetryError> {
    let mut stats = McapStats::default();
    let mut last_flush = Instant::now();
    let mut flushed_plant_s = 0u64;
    let mut dirty = false;
    let span_ns = CHUNK_SPAN.as_nanos() as u64;
    loop {
        let msg = match rx.recv_timeout(CHUNK_SPAN) {
            Ok(m) => Some(m),
            Err(RecvTimeoutError::Timeout) => None,
            // Every sender is gone without a Finish: close the file all the same.
            Err(RecvTimeoutError::Disconnected) => Some(Msg::Finish),
        };
        let mut plant_boundary = false;
        match msg {
            Some(Msg::Record(r)) => {
                if let Record::Row(row) = &r {
                    let slot = crate::channels::log_time(row.t) / span_ns;
                    plant_boundary = slot > flushed_plant_s;
                    if plant_boundary {
                        flushed_plant_s = slot;
                    }
                }
                publisher.log(&r, rate_hz);
                stats.records += 1;
                dirty = true;
            }
            Some(Msg::Attach {
                name,
                media_type,
                data,
            }) => {
                let a = foxglove::McapAttachment {
                    log_time: 0,
                    create_time: 0,
                    name,
                    media_type,
                    data: std::borrow::Cow::Owned(data),
                };
                handle.attach(&a).map_err(fox(&path))?;
            }
            Some(Msg::Metadata { name, map }) => {
                handle.write_metadata(&name, map).map_err(fox(&path))?;
            }
            Some(Msg::Finish) => break,
            None => {}
        }
        if dirty && (plant_boundary || last_flush.elapsed() >= CHUNK_SPAN) {
            handle.flush().map_err(fox(&path))?;
            stats.chunks_flushed += 1;
            last_flush = Instant::now();
            dirty = false;
        }
    }
    let mut w = handle.close().map_err(fox(&path))?;
    w.flush().map_err(|source| TelemetryError::Io {
        path: path.clone(),
        source,
    })?;
    drop(ctx);
    Ok(stats)
}

/// The file as the MCAP writer sees it: bytes reach the disk only at a flush, which the
/// writer issues after a complete chunk (and at the end). The writer seeks back to patch the
/// length of the chunk it is writing; kept in memory until the flush, so a killed launcher's
/// file ends after its last complete chunk (with its message indexes), never inside a chunk
/// whose length field is still the writer's placeholder.
pub(crate) struct Committing {
    file: File,
    /// Bytes on disk.
    committed: u64,
    /// Bytes after `committed`, not yet written.
    tail: Vec<u8>,
    /// The writer's position, absolute.
    pos: u64,
}

impl Committing {
    fn new(file: File) -> Self {
        Committing {
            file,
            committed: 0,
            tail: Vec::with_capacity(1 << 20),
            pos: 0,
        }
    }

    fn end(&self) -> u64 {
        self.committed + self.tail.len() as u64
    }
}

impl Write for Committing {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.pos < self.committed {
            return Err(io::Error::other(
                "the MCAP writer went back into bytes already on disk",
            ));
        }
        let at = (self.pos - self.committed) as usize;
        let overlap = buf.len().min(self.tail.len().saturating_sub(at));
        self.tail[at..at + overlap].copy_from_slice(&buf[..overlap]);
        self.tail.extend_from_slice(&buf[overlap..]);
        self.pos += buf.len() as u64;
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.write_all(&self.tail)?;
        self.committed += self.tail.len() as u64;
        self.tail.clear();
        Ok(())
    }
}

impl Seek for Committing {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        let target = match to {
            SeekFrom::Start(p) => p as i128,
            SeekFrom::End(d) => self.end() as i128 + d as i128,
            SeekFrom::Current(d) => self.pos as i128 + d as i128,
        };
        if target < self.committed as i128 || target > self.end() as i128 {
            return Err(io::Error::other(format!(
                "the MCAP writer seeks to {target}, outside the unwritten bytes {}..{}",
                self.committed,
                self.end()
            )));
        }
        self.pos = target as u64;
        Ok(self.pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_flush_reaches_the_file_and_patches_stay_in_memory() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.bin");
        let mut c = Committing::new(File::create(&p).unwrap());
        c.write_all(b"head....tail").unwrap();
        assert_eq!(std::fs::read(&p).unwrap().len(), 0);
        c.seek(SeekFrom::Start(4)).unwrap();
        c.write_all(b"LEN!").unwrap();
        c.seek(SeekFrom::End(0)).unwrap();
        c.flush().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"headLEN!tail");
        assert!(c.seek(SeekFrom::Start(0)).is_err(), "on disk: fixed");
        c.write_all(b"+").unwrap();
        c.flush().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"headLEN!tail+");
    }

    /// A full disk stops the writer, and the sender learns the writer's own error.
    #[test]
    fn a_full_disk_is_the_senders_error() {
        let full = Path::new("/dev/full");
        if !full.exists() {
            eprintln!("skipping: no /dev/full");
            return;
        }
        let mut m = McapFile::create(full, RunShape { lockstep: true }, 1000.0).unwrap();
        let mut err = None;
        for seq in 0..20_000u64 {
            let mut row = hysteron_base::samples::TraceRow::new();
            row.seq = seq;
            row.t = seq as f64 * 1e-3;
            if let Err(e) = m.send(Record::Row(row)) {
                err = Some(e);
                break;
            }
        }
        let e = err.unwrap_or_else(|| m.finish().unwrap_err()).to_string();
        assert!(e.contains("/dev/full"), "{e}");
    }
}
