//! `twin estimate`: the threshold Kalman filter and the RTS smoother on a
//! recording, streamed.
//!
//! Three passes, memory bounded by a chunk of [`CHUNK`] nodes whatever the
//! recording's length:
//! 1. *forward*: the analog and event files are read row by row and merged in
//!    time; each analog row closes an interval `(previous sample, this sample]`
//!    that the filter processes over its true tick count
//!    ([`ThresholdKalman::step_interval`]: irregular sample times are propagated,
//!    not assumed away). Every node goes to a binary node log on disk
//!    (fixed-size records, exact bits; the prior is recomputed from the previous
//!    posterior when read), not to memory.
//! 2. *backward*: the RTS smoother (eqs. 17–18 corrected) runs over the node
//!    log chunk by chunk from the end, with the same arithmetic as
//!    [`twin_estimation::smoother::rts_smooth`] (so the result is bit-identical
//!    to smoothing the whole run in memory), writing the smoothed estimates
//!    to a second log at their node's position.
//! 3. *output*: both logs are read forward and formatted, chunk by chunk on
//!    several threads (joined in order, so the bytes do not depend on the
//!    thread count), into `trace.csv` (the columns of `twin run`'s, truth
//!    columns empty; skipped with [`EstimateOptions::trace`] false) and
//!    `rates.csv` (the rate at every analog sample). Formatting runs on
//!    several threads while one writer thread writes the previous chunk.
//!
//! Memory: the CSV read buffers (1 MiB each, grown only for a longer line),
//! one chunk of node and smoothed records (`CHUNK` × 152 bytes ≈ 10 MiB) and
//! two sets of formatted chunks (≈ 2 × 33 MiB) and the two 8 MiB staging
//! blocks of the output files ([`super::sink`]): about 105 MB of RSS whatever
//! the recording's length (measured: 105 MB at 10 M rows). Disk: the node
//! logs take 152 bytes per node in a temporary folder inside `out/`.
//!
//! Nothing half-written: outputs are streamed to temporary names and renamed
//! only when every pass has succeeded (`summary.json`, small, through
//! [`crate::io::output::write_atomic`]); the node logs live in a temporary folder
//! removed on success and on failure. A bad row is found in pass 1, before
//! any output exists.

use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{SMatrix, SVector, Vector2};
use serde_json::json;
use twin_estimation::discretise::{Discrete, discretise};
use twin_estimation::kalman::{Gaussian, Innovation, check, predict, symmetrise};
use twin_estimation::smoother::smoother_gain;
use twin_estimation::{EstimationError, Node, NodeKind, ThresholdEvent, ThresholdKalman};

use super::formats::{AnalogReader, AnalogRow, EventReader, LabError, load_model};
use super::numfmt::{push_f64, push_i64, push_u64};
use super::sink::Sink;
use crate::scene::UpdateModel;
use crate::study::experiment::{Row, Summary};

/// Nodes per chunk of the backward and output passes.
pub const CHUNK: usize = 1 << 16;

/// What a run of `twin estimate` did.
#[derive(Debug, Clone)]
pub struct EstimateReport {
    /// Analog rows read (the first sets the start).
    pub analog_rows: u64,
    /// Event rows read.
    pub event_rows: u64,
    /// Filter nodes (samples after the first, and events used).
    pub nodes: u64,
    /// Seconds in the forward pass (reading, merging, filtering).
    pub forward_s: f64,
    /// Seconds in the backward (smoother) pass.
    pub backward_s: f64,
    /// Seconds writing the outputs (formatting, writing, syncing).
    pub output_s: f64,
    /// Of `output_s`, seconds waiting for `trace.csv` and `rates.csv` to
    /// reach the disk (`fsync`, before the atomic rename).
    pub sync_s: f64,
    /// Where the outputs are.
    pub out: PathBuf,
}

impl EstimateReport {
    /// Input rows per second over the whole command.
    pub fn rows_per_s(&self) -> f64 {
        (self.analog_rows + self.event_rows) as f64
            / (self.forward_s + self.backward_s + self.output_s)
    }
}

/// Removes a path when dropped (temporary files and folders).
struct Cleanup(Vec<PathBuf>);

impl Drop for Cleanup {
    fn drop(&mut self) {
        for p in &self.0 {
            if p.is_dir() {
                let _ = std::fs::remove_dir_all(p);
            } else {
                let _ = std::fs::remove_file(p);
            }
        }
    }
}

/// One node of the log: the filter node, its input and its analog line.
/// The log does not store the node's prior and interval: they are
/// recomputed from the previous node ([`with_prior`]) with the filter's own
/// arithmetic (`predict` over the exact discretisation), giving the same
/// bits, so a record is 13 words instead of 20.
#[derive(Debug, Clone, Copy)]
struct Rec {
    node: Node<2>,
    u_v: f64,
    line: u64,
}

const REC_WORDS: usize = 13;
const REC_BYTES: usize = 8 * REC_WORDS;
const SM_WORDS: usize = 6;
const SM_BYTES: usize = 8 * SM_WORDS;

fn kind_code(k: NodeKind) -> u64 {
    match k {
        NodeKind::Sample => 0,
        NodeKind::Event { sensor, direction } => {
            1 | (u64::from(direction > 0) << 1) | (u64::from(sensor) << 2)
        }
    }
}

fn kind_of(code: u64) -> NodeKind {
    if code & 1 == 0 {
        NodeKind::Sample
    } else {
        NodeKind::Event {
            sensor: (code >> 2) as u32,
            direction: if code & 2 != 0 { 1 } else { -1 },
        }
    }
}

fn put_gauss(out: &mut Vec<u8>, g: &Gaussian<2>) {
    for v in [
        g.x[0],
        g.x[1],
        g.p[(0, 0)],
        g.p[(0, 1)],
        g.p[(1, 0)],
        g.p[(1, 1)],
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn word(b: &[u8], i: usize) -> u64 {
    let mut w = [0u8; 8];
    w.copy_from_slice(&b[8 * i..8 * i + 8]);
    u64::from_le_bytes(w)
}

fn fword(b: &[u8], i: usize) -> f64 {
    f64::from_bits(word(b, i))
}

fn get_gauss(b: &[u8], i: usize) -> Gaussian<2> {
    Gaussian {
        x: Vector2::new(fword(b, i), fword(b, i + 1)),
        p: SMatrix::<f64, 2, 2>::new(
            fword(b, i + 2),
            fword(b, i + 3),
            fword(b, i + 4),
            fword(b, i + 5),
        ),
    }
}

fn encode(out: &mut Vec<u8>, r: &Rec) {
    let n = &r.node;
    for w in [n.tick, kind_code(n.kind), r.line] {
        out.extend_from_slice(&w.to_le_bytes());
    }
    for v in [n.y, r.u_v, n.innovation.residual, n.innovation.variance] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    put_gauss(out, &n.posterior);
}

/// A record without its prior and interval (zero until [`with_prior`]).
fn decode(b: &[u8]) -> Rec {
    let zero = Gaussian {
        x: Vector2::zeros(),
        p: SMatrix::<f64, 2, 2>::zeros(),
    };
    Rec {
        node: Node {
            tick: word(b, 0),
            kind: kind_of(word(b, 1)),
            interval_ticks: 0,
            y: fword(b, 3),
            innovation: Innovation {
                residual: fword(b, 5),
                variance: fword(b, 6),
            },
            prior: zero,
            posterior: get_gauss(b, 7),
        },
        line: word(b, 2),
        u_v: fword(b, 4),
    }
}

/// `A, B, Q` over `ticks` ticks as the filter computed them: its cache
/// (grown to every interval the forward pass met), else the same exact
/// discretisation [`ThresholdKalman::discrete_over`] uses beyond the cache.
fn discrete(f: &ThresholdKalman<2, 1>, ticks: u64) -> Result<Discrete<2, 1>, EstimationError> {
    match f.cache().get(ticks) {
        Ok(d) => Ok(*d),
        Err(_) => discretise(&f.config().model, ticks as f64 * f.config().tick_s),
    }
}

/// Fill in `r`'s interval and prior from the previous node's posterior and
/// tick (the filter's start for the first node): `predict` over the
/// interval, exactly as `step_interval` made it. Returns the discretisation.
fn with_prior(
    r: &mut Rec,
    previous: &Gaussian<2>,
    previous_tick: u64,
    f: &ThresholdKalman<2, 1>,
) -> Result<Discrete<2, 1>, EstimationError> {
    let interval = r.node.tick - previous_tick;
    let d = discrete(f, interval)?;
    r.node.interval_ticks = interval;
    r.node.prior = predict(previous, &d, &SVector::<f64, 1>::new(r.u_v));
    Ok(d)
}

/// Rows of the analog file parsed on their own thread, in batches, handed
/// over in file order; an error arrives after the rows before it, so the
/// forward pass sees exactly the sequence a direct reader gives.
#[derive(Debug)]
struct Prefetch {
    rx: std::sync::mpsc::Receiver<(Vec<AnalogRow>, Option<LabError>)>,
    batch: std::vec::IntoIter<AnalogRow>,
    error: Option<LabError>,
    handle: Option<std::thread::JoinHandle<()>>,
    file: PathBuf,
}

/// Analog rows per batch of [`Prefetch`].
const PREFETCH_ROWS: usize = 4096;

impl Prefetch {
    fn spawn(mut reader: AnalogReader) -> Self {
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

    fn next_row(&mut self) -> Result<Option<AnalogRow>, LabError> {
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

/// Options of [`estimate_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EstimateOptions {
    /// Write `trace.csv` (the default; about 80 % of the output bytes).
    /// Without it (`twin estimate --no-trace`) only `rates.csv` and
    /// `summary.json` are written, and a `trace.csv` left in `out/` by an
    /// earlier run is removed so that it cannot be mistaken for this one's.
    pub trace: bool,
}

impl Default for EstimateOptions {
    fn default() -> Self {
        Self { trace: true }
    }
}

/// Run the filter and the smoother on a recording and write `out/`
/// (`trace.csv`, `rates.csv`, `summary.json`).
pub fn estimate(
    analog_path: &Path,
    events_path: &Path,
    model_path: &Path,
    out: &Path,
) -> Result<EstimateReport, LabError> {
    estimate_with(
        analog_path,
        events_path,
        model_path,
        out,
        &EstimateOptions::default(),
    )
}

/// [`estimate`] with options.
pub fn estimate_with(
    analog_path: &Path,
    events_path: &Path,
    model_path: &Path,
    out: &Path,
    options: &EstimateOptions,
) -> Result<EstimateReport, LabError> {
    let t0 = Instant::now();
    let model = load_model(model_path)?;
    let io_out = |file: &Path| {
        let file = file.to_owned();
        move |source| LabError::Io { file, source }
    };
    std::fs::create_dir_all(out).map_err(io_out(out))?;
    let pid = std::process::id();
    let tmp_dir = out.join(format!(".estimate-tmp-{pid}"));
    std::fs::create_dir_all(&tmp_dir).map_err(io_out(&tmp_dir))?;
    let mut cleanup = Cleanup(vec![tmp_dir.clone()]);
    let nodes_path = tmp_dir.join("nodes.bin");
    let smooth_path = tmp_dir.join("smooth.bin");

    // Pass 1: forward.
    let analog = AnalogReader::open(analog_path, model.time)?;
    let mut events = EventReader::open(
        events_path,
        model.time,
        model.model.thresholds.levels_rad.clone(),
    )?;
    let mut analog = Prefetch::spawn(analog);
    let first = analog.next_row()?.ok_or_else(|| LabError::Empty {
        file: analog_path.to_owned(),
        message: "no analog rows: need at least two (the first sets the start)".to_owned(),
    })?;
    let est = |line: u64| {
        move |source| LabError::Estimation {
            file: analog_path.to_owned(),
            line,
            source,
        }
    };
    let mut filter = ThresholdKalman::new(model.config.clone(), model.initial, first.tick)
        .map_err(est(first.line))?;
    let mut pending = events.next_row()?;
    let mut event_rows = u64::from(pending.is_some());
    if let Some(e) = pending
        && e.tick <= first.tick
    {
        return Err(LabError::EventOutside {
            file: events_path.to_owned(),
            line: e.line,
            tick: e.tick,
            first: first.tick,
            last: first.tick,
        });
    }
    let mut log = std::io::BufWriter::with_capacity(
        1 << 20,
        std::fs::File::create(&nodes_path).map_err(io_out(&nodes_path))?,
    );
    let mut bytes = Vec::with_capacity(REC_BYTES * 8);
    let mut batch: Vec<ThresholdEvent> = Vec::new();
    let mut nodes: Vec<Node<2>> = Vec::new();
    let (mut u_prev, mut last_tick, mut analog_rows, mut node_count) =
        (first.u_v, first.tick, 1u64, 0u64);
    let n_nominal = u64::from(model.config.ticks_per_sample);
    let (mut min_iv, mut max_iv, mut off_nominal) = (u64::MAX, 0u64, 0u64);
    let (mut nis_sample, mut nis_event, mut n_event_nodes) = (0.0, 0.0, 0u64);
    while let Some(row) = analog.next_row()? {
        analog_rows += 1;
        batch.clear();
        while let Some(e) = pending
            && e.tick <= row.tick
        {
            batch.push(ThresholdEvent {
                tick: e.tick,
                sensor: e.sensor,
                level: e.level_rad,
                direction: e.direction,
            });
            pending = events.next_row()?;
            event_rows += u64::from(pending.is_some());
        }
        nodes.clear();
        filter
            .step_interval(
                &SVector::<f64, 1>::new(u_prev),
                &batch,
                row.y_rad,
                row.tick,
                &mut nodes,
            )
            .map_err(est(row.line))?;
        let iv = row.tick - last_tick;
        min_iv = min_iv.min(iv);
        max_iv = max_iv.max(iv);
        off_nominal += u64::from(iv != n_nominal);
        bytes.clear();
        for n in &nodes {
            match n.kind {
                NodeKind::Sample => nis_sample += n.innovation.nis(),
                NodeKind::Event { .. } => {
                    if n.innovation.variance > 0.0 {
                        nis_event += n.innovation.nis();
                        n_event_nodes += 1;
                    }
                }
            }
            encode(
                &mut bytes,
                &Rec {
                    node: *n,
                    u_v: u_prev,
                    line: row.line,
                },
            );
        }
        log.write_all(&bytes).map_err(io_out(&nodes_path))?;
        node_count += nodes.len() as u64;
        u_prev = row.u_v;
        last_tick = row.tick;
    }
    if let Some(e) = pending {
        return Err(LabError::EventOutside {
            file: events_path.to_owned(),
            line: e.line,
            tick: e.tick,
            first: first.tick,
            last: last_tick,
        });
    }
    if analog_rows < 2 {
        return Err(LabError::Empty {
            file: analog_path.to_owned(),
            message: "only one analog row: need at least two (the first sets the start)".to_owned(),
        });
    }
    log.flush().map_err(io_out(&nodes_path))?;
    drop(log);
    let forward_s = t0.elapsed().as_secs_f64();

    // Pass 2: backward (RTS), chunk by chunk from the end.
    let t1 = Instant::now();
    let mut node_file = std::fs::File::open(&nodes_path).map_err(io_out(&nodes_path))?;
    let mut sm_file = std::fs::File::create(&smooth_path).map_err(io_out(&smooth_path))?;
    sm_file
        .set_len(node_count * SM_BYTES as u64)
        .map_err(io_out(&smooth_path))?;
    let mut next: Option<(Rec, Gaussian<2>)> = None;
    let mut end = node_count;
    let mut buf = vec![0u8; CHUNK * REC_BYTES];
    let mut sm_bytes: Vec<u8> = Vec::with_capacity(CHUNK * SM_BYTES);
    let mut sm = vec![model.initial; CHUNK];
    while end > 0 {
        let start = end.saturating_sub(CHUNK as u64);
        let len = (end - start) as usize;
        node_file
            .seek(SeekFrom::Start(start * REC_BYTES as u64))
            .and_then(|_| node_file.read_exact(&mut buf[..len * REC_BYTES]))
            .map_err(io_out(&nodes_path))?;
        for i in (0..len).rev() {
            let rec = decode(&buf[i * REC_BYTES..(i + 1) * REC_BYTES]);
            let g = match &mut next {
                None => rec.node.posterior,
                Some((nx, later)) => {
                    // Exactly the arithmetic of `rts_smooth` (eqs. 17–18 corrected).
                    let a = with_prior(nx, &rec.node.posterior, rec.node.tick, &filter)
                        .map_err(est(nx.line))?
                        .a;
                    let z = rec.node.posterior.p;
                    let j = smoother_gain(&z, &a, &nx.node.prior.p).map_err(est(rec.line))?;
                    let x = rec.node.posterior.x + j * (later.x - nx.node.prior.x);
                    let p = z + j * (later.p - nx.node.prior.p) * j.transpose();
                    let g = Gaussian {
                        x,
                        p: symmetrise(&p),
                    };
                    check(&g, "RTS smoother (eqs. 17-18)").map_err(est(rec.line))?;
                    g
                }
            };
            sm[i] = g;
            next = Some((rec, g));
        }
        sm_bytes.clear();
        for g in &sm[..len] {
            put_gauss(&mut sm_bytes, g);
        }
        sm_file
            .seek(SeekFrom::Start(start * SM_BYTES as u64))
            .and_then(|_| sm_file.write_all(&sm_bytes))
            .map_err(io_out(&smooth_path))?;
        end = start;
    }
    drop(sm_file);
    let backward_s = t1.elapsed().as_secs_f64();

    // Pass 3: output.
    let t2 = Instant::now();
    let trace_path = out.join("trace.csv");
    let rates_path = out.join("rates.csv");
    let trace_tmp = out.join(format!(".trace.csv.tmp-{pid}"));
    let rates_tmp = out.join(format!(".rates.csv.tmp-{pid}"));
    cleanup.0.push(trace_tmp.clone());
    cleanup.0.push(rates_tmp.clone());
    let mut trace = if options.trace {
        Some(Sink::create(&trace_tmp).map_err(io_out(&trace_tmp))?)
    } else {
        None
    };
    let mut rates = Sink::create(&rates_tmp).map_err(io_out(&rates_tmp))?;
    if let Some(t) = trace.as_mut() {
        t.write_all(TRACE_HEADER.as_bytes())
            .map_err(io_out(&trace_tmp))?;
    }
    rates
        .write_all(RATES_HEADER.as_bytes())
        .map_err(io_out(&rates_tmp))?;
    let mut nodes_in = std::io::BufReader::with_capacity(
        1 << 20,
        std::fs::File::open(&nodes_path).map_err(io_out(&nodes_path))?,
    );
    let mut sm_in = std::io::BufReader::with_capacity(
        1 << 20,
        std::fs::File::open(&smooth_path).map_err(io_out(&smooth_path))?,
    );
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(8));
    let tick_s = model.config.tick_s;
    let mut sbuf = vec![0u8; CHUNK * SM_BYTES];
    let (mut max_rate_f, mut max_rate_s) = (0.0_f64, 0.0_f64);
    // Formatting (on `threads` threads) overlaps writing (one writer thread):
    // two sets of chunk buffers circulate, so memory stays bounded.
    type Bufs = Vec<(Vec<u8>, Vec<u8>)>;
    let (full_tx, full_rx) = std::sync::mpsc::sync_channel::<Bufs>(1);
    let (empty_tx, empty_rx) = std::sync::mpsc::channel::<Bufs>();
    for _ in 0..2 {
        let _ = empty_tx.send(vec![(Vec::new(), Vec::new()); threads]);
    }
    let (produced, written) = std::thread::scope(|scope| {
        let (trace_tmp, rates_tmp) = (&trace_tmp, &rates_tmp);
        let writer = scope.spawn(move || -> Result<_, LabError> {
            for bufs in full_rx {
                for (tr, ra) in &bufs {
                    if let Some(t) = trace.as_mut() {
                        t.write_all(tr).map_err(io_out(trace_tmp))?;
                    }
                    rates.write_all(ra).map_err(io_out(rates_tmp))?;
                }
                let _ = empty_tx.send(bufs);
            }
            Ok((trace, rates))
        });
        let produced = (|| -> Result<(), LabError> {
            let mut done = 0u64;
            // The node before the chunk: the filter's start for the first.
            let mut previous = (model.initial, first.tick);
            while done < node_count {
                let len = (node_count - done).min(CHUNK as u64) as usize;
                nodes_in
                    .read_exact(&mut buf[..len * REC_BYTES])
                    .map_err(io_out(&nodes_path))?;
                sm_in
                    .read_exact(&mut sbuf[..len * SM_BYTES])
                    .map_err(io_out(&smooth_path))?;
                // The writer has stopped (an error it reports) if no buffers come back.
                let Ok(mut bufs) = empty_rx.recv() else {
                    return Ok(());
                };
                let per = len.div_ceil(threads);
                let filter = &filter;
                let at = |i: usize| {
                    let r = decode(&buf[i * REC_BYTES..(i + 1) * REC_BYTES]);
                    (r.node.posterior, r.node.tick)
                };
                let maxima: Option<Vec<_>> = std::thread::scope(|inner| {
                    let handles: Vec<_> = bufs
                        .iter_mut()
                        .enumerate()
                        .map(|(t, (tr, ra))| {
                            let (a, b) = ((t * per).min(len), ((t + 1) * per).min(len));
                            let nb = &buf[a * REC_BYTES..b * REC_BYTES];
                            let sb = &sbuf[a * SM_BYTES..b * SM_BYTES];
                            let prev = if a == 0 { previous } else { at(a - 1) };
                            let with_trace = options.trace;
                            inner.spawn(move || {
                                format_rows(nb, sb, tick_s, with_trace, prev, filter, tr, ra)
                            })
                        })
                        .collect();
                    handles.into_iter().map(|h| h.join().ok()).collect()
                });
                let maxima = maxima.ok_or_else(|| LabError::Io {
                    file: trace_tmp.clone(),
                    source: std::io::Error::other("a formatting thread panicked"),
                })?;
                let maxima = maxima
                    .into_iter()
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|(line, e)| est(line)(e))?;
                previous = at(len - 1);
                for (mf, ms) in &maxima {
                    max_rate_f = max_rate_f.max(*mf);
                    max_rate_s = max_rate_s.max(*ms);
                }
                if full_tx.send(bufs).is_err() {
                    return Ok(());
                }
                done += len as u64;
            }
            Ok(())
        })();
        drop(full_tx);
        let written = writer.join().unwrap_or_else(|_| {
            Err(LabError::Io {
                file: trace_tmp.clone(),
                source: std::io::Error::other("the writer thread panicked"),
            })
        });
        (produced, written)
    });
    produced?;
    let (trace, rates) = written?;
    let t_sync = Instant::now();
    for (w, p) in trace
        .map(|t| (t, &trace_tmp))
        .into_iter()
        .chain([(rates, &rates_tmp)])
    {
        let f = w.finish().map_err(io_out(p))?;
        f.sync_all().map_err(io_out(p))?;
    }
    let sync_s = t_sync.elapsed().as_secs_f64();
    let samples = analog_rows - 1;
    let update = match model.config.update {
        twin_estimation::ThresholdUpdate::None => UpdateModel::None,
        twin_estimation::ThresholdUpdate::Perfect => UpdateModel::Perfect,
        twin_estimation::ThresholdUpdate::TimingAware => UpdateModel::TimingAware,
    };
    let recording = json!({
        "analog": analog_path.display().to_string(),
        "events": events_path.display().to_string(),
        "model": model_path.display().to_string(),
        "update": update.name(),
        "analog_rows": analog_rows,
        "event_rows": event_rows,
        "event_nodes": node_count - samples,
        "nodes": node_count,
        "first_tick": first.tick,
        "last_tick": last_tick,
        "tick_s": tick_s,
        "duration_s": (last_tick - first.tick) as f64 * tick_s,
        "interval_ticks": {"nominal": n_nominal, "min": min_iv, "max": max_iv, "off_nominal": off_nominal},
        "mean_nis": {
            "analog": nis_sample / samples as f64,
            "threshold": if n_event_nodes > 0 { json!(nis_event / n_event_nodes as f64) } else { json!(null) },
        },
        "max_abs_rate_rad_s": {"filter": max_rate_f, "smoother": max_rate_s},
        "trace_csv": options.trace,
        "notes": "No truth in a recording: the rows' error metrics, phase selection and tracking error are null \
                  (they need the true rate); trace.csv has the columns of `twin run` with x_true, v_true empty; \
                  rates.csv has the filtered and smoothed rate (and std) at every analog sample. NIS (nu^2/S) near 1 \
                  means the model's noise levels are consistent with the data.",
    });
    let summary = lab_summary(analog_path, update, recording).map_err(|e| LabError::Io {
        file: out.join("summary.json"),
        source: std::io::Error::other(e),
    })?;
    let text = serde_json::to_string_pretty(&summary).map_err(|e| LabError::Io {
        file: out.join("summary.json"),
        source: std::io::Error::other(e),
    })?;
    if options.trace {
        std::fs::rename(&trace_tmp, &trace_path).map_err(io_out(&trace_path))?;
    } else if trace_path.exists() {
        std::fs::remove_file(&trace_path).map_err(io_out(&trace_path))?;
    }
    std::fs::rename(&rates_tmp, &rates_path).map_err(io_out(&rates_path))?;
    crate::io::output::write_atomic(&out.join("summary.json"), text.as_bytes())
        .map_err(io_out(&out.join("summary.json")))?;
    let output_s = t2.elapsed().as_secs_f64();
    drop(cleanup);
    Ok(EstimateReport {
        analog_rows,
        event_rows,
        nodes: node_count,
        forward_s,
        backward_s,
        output_s,
        sync_s,
        out: out.to_owned(),
    })
}

/// `summary.json` of a recording in the schema of `twin run`'s
/// ([`crate::study::experiment::Summary`], built from the same types): one row per
/// estimator (filter, smoother) of the model's update; every quantity that
/// needs the truth (errors in ppm, phase selection, tracking error) or a
/// scene (selection rules, drive frequency, peak reference rate, capacitive
/// counts) is NaN, written as `null`; `seeds` is 1 (one recording), with
/// `seeds_without_selection` 1 (no phases are selected without truth).
/// The recording's own statistics go under the key `recording`, written
/// only by `twin estimate` (as `identified` and `coupling` are written only
/// by some scenes).
pub fn lab_summary(
    analog_path: &Path,
    update: UpdateModel,
    recording: serde_json::Value,
) -> serde_json::Result<serde_json::Value> {
    let row = |estimator: &'static str| Row {
        case: "recording".to_owned(),
        label: analog_path.display().to_string(),
        thresholds: update != UpdateModel::None,
        estimator,
        update,
        best_ppm: f64::NAN,
        second_ppm: f64::NAN,
        implied_scale_ppm: f64::NAN,
        quadrature_ppm: f64::NAN,
        heldout_best_ppm: f64::NAN,
        heldout_second_ppm: f64::NAN,
        heldout_implied_scale_ppm: f64::NAN,
        best_std_ppm: f64::NAN,
        seeds_without_selection: 1,
        selected_phases: Vec::new(),
        cross_axis_amplitude_rad: None,
        threshold_phase_ppm: Vec::new(),
        tracking_rms_rad: f64::NAN,
        capacitive_events_per_run: f64::NAN,
        capacitive_rejected_per_run: f64::NAN,
        analog_gain: None,
    };
    let summary = Summary {
        scene: analog_path.display().to_string(),
        seeds: 1,
        rows: vec![row("filter"), row("smoother")],
        ilc_search: Vec::new(),
        calibration: Vec::new(),
        min_speed_fraction: f64::NAN,
        min_separation_fraction: f64::NAN,
        drive_freq_hz: f64::NAN,
        peak_rate_rad_s: f64::NAN,
        identified: None,
        coupling: Vec::new(),
        six_axis: None,
    };
    let mut v = serde_json::to_value(&summary)?;
    if let Some(map) = v.as_object_mut() {
        map.insert("recording".to_owned(), recording);
    }
    Ok(v)
}

/// The header of `trace.csv`, as `twin run` writes it.
pub const TRACE_HEADER: &str = "tick,time_s,kind,sensor,direction,y,x_true,v_true,x_prior,v_prior,x_est,v_est,x_smooth,v_smooth,p11,p12,p22,s11,s12,s22,innovation,innovation_var,u\n";

/// The header of `rates.csv`.
pub const RATES_HEADER: &str =
    "tick,time_s,rate_filter_rad_s,rate_filter_std_rad_s,rate_smooth_rad_s,rate_smooth_std_rad_s\n";

/// Format the trace and rate rows of a run of records into `tr` and `ra`
/// (cleared first; bytes equal to [`crate::io::output::trace_csv`]'s `{}`
/// formatting, see [`super::numfmt`]); returns the largest |rate| of the
/// filter and the smoother.
#[allow(clippy::too_many_arguments)]
fn format_rows(
    nb: &[u8],
    sb: &[u8],
    tick_s: f64,
    with_trace: bool,
    mut previous: (Gaussian<2>, u64),
    f: &ThresholdKalman<2, 1>,
    tr: &mut Vec<u8>,
    ra: &mut Vec<u8>,
) -> Result<(f64, f64), (u64, EstimationError)> {
    let n = nb.len() / REC_BYTES;
    tr.clear();
    ra.clear();
    if with_trace {
        tr.reserve(n * 420);
    }
    ra.reserve(n * 100);
    let (mut mf, mut ms) = (0.0_f64, 0.0_f64);
    for i in 0..n {
        let mut r = decode(&nb[i * REC_BYTES..(i + 1) * REC_BYTES]);
        with_prior(&mut r, &previous.0, previous.1, f).map_err(|e| (r.line, e))?;
        previous = (r.node.posterior, r.node.tick);
        let s = get_gauss(&sb[i * SM_BYTES..(i + 1) * SM_BYTES], 0);
        let n = &r.node;
        let t = n.tick as f64 * tick_s;
        // Byte ranges in `tr` of tick, time, v_est, v_smooth: rates.csv
        // copies them instead of formatting the same numbers again.
        let mut spans = [(0usize, 0usize); 4];
        if with_trace {
            let a = tr.len();
            push_u64(tr, n.tick);
            spans[0] = (a, tr.len());
            tr.push(b',');
            let a = tr.len();
            push_f64(tr, t);
            spans[1] = (a, tr.len());
            match n.kind {
                NodeKind::Sample => tr.extend_from_slice(b",sample,,,"),
                NodeKind::Event { sensor, direction } => {
                    tr.extend_from_slice(b",event,");
                    push_u64(tr, u64::from(sensor));
                    tr.push(b',');
                    push_i64(tr, i64::from(direction));
                    tr.push(b',');
                }
            }
            push_f64(tr, n.y);
            tr.extend_from_slice(b",,");
            for (k, v) in [
                n.prior.x[0],
                n.prior.x[1],
                n.posterior.x[0],
                n.posterior.x[1],
                s.x[0],
                s.x[1],
                n.posterior.p[(0, 0)],
                n.posterior.p[(0, 1)],
                n.posterior.p[(1, 1)],
                s.p[(0, 0)],
                s.p[(0, 1)],
                s.p[(1, 1)],
                n.innovation.residual,
                n.innovation.variance,
                r.u_v,
            ]
            .into_iter()
            .enumerate()
            {
                tr.push(b',');
                let a = tr.len();
                push_f64(tr, v);
                match k {
                    3 => spans[2] = (a, tr.len()),
                    5 => spans[3] = (a, tr.len()),
                    _ => {}
                }
            }
            tr.push(b'\n');
        }
        if n.kind == NodeKind::Sample {
            let p_std = n.posterior.p[(1, 1)].max(0.0).sqrt();
            let s_std = s.p[(1, 1)].max(0.0).sqrt();
            if with_trace {
                let copy = |ra: &mut Vec<u8>, k: usize| {
                    ra.extend_from_slice(&tr[spans[k].0..spans[k].1]);
                };
                copy(ra, 0);
                ra.push(b',');
                copy(ra, 1);
                ra.push(b',');
                copy(ra, 2);
                ra.push(b',');
                push_f64(ra, p_std);
                ra.push(b',');
                copy(ra, 3);
                ra.push(b',');
                push_f64(ra, s_std);
            } else {
                push_u64(ra, n.tick);
                for v in [t, n.posterior.x[1], p_std, s.x[1], s_std] {
                    ra.push(b',');
                    push_f64(ra, v);
                }
            }
            ra.push(b'\n');
            mf = mf.max(n.posterior.x[1].abs());
            ms = ms.max(s.x[1].abs());
        }
    }
    Ok((mf, ms))
}
