//! `twin estimate`: the threshold Kalman filter and the RTS smoother on a
//! recording, streamed.
//!
//! The filter is the model's ([`LabStates`]): the paper's 2-state
//! `ThresholdKalman<2, 1>`, the input-bias `ThresholdKalman<3, 1>` or the
//! hysteresis filter [`HysteresisKalman`] (`[θ, θ̇, b, z]`, whose state is
//! mapped by `J` where the input changes direction); the passes are generic
//! over it ([`LabFilter`]), so the 2-state path is the one it always was.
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
//!    log chunk by chunk from the end, one
//!    [`rts_step`](twin_estimation::smoother::rts_step) per node, the step
//!    [`twin_estimation::smoother::rts_smooth`] takes (so the result is
//!    bit-identical to smoothing the whole run in memory), writing the
//!    smoothed estimates to a second log at their node's position.
//! 3. *output*: both logs are read forward and formatted, chunk by chunk on
//!    several threads (joined in order, so the bytes do not depend on the
//!    thread count), into `trace.csv` (`twin run`'s format, one formatter:
//!    [`crate::io::trace`], truth columns empty; skipped with
//!    [`EstimateOptions::trace`] false) and
//!    `rates.csv` (the rate at every analog sample). Formatting runs on
//!    several threads while one writer thread writes the previous chunk.
//!
//! Memory: the CSV read buffers (1 MiB each, grown only for a longer line),
//! one chunk of node and smoothed records (`CHUNK` × 152 bytes ≈ 10 MiB for
//! the 2-state filter, × 376 bytes ≈ 24 MiB for the 4-state one) and
//! two sets of formatted chunks (≈ 2 × 33 MiB) and the two 8 MiB staging
//! blocks of the output files ([`super::sink`]): about 105 MB of RSS whatever
//! the recording's length (measured: 105 MB at 10 M rows). Disk: the node
//! logs ([`super::nodelog`]) take 152 bytes per node (2 states; 376 with 4)
//! in a temporary folder inside `out/`.
//!
//! Nothing half-written: outputs are streamed to temporary names and renamed
//! only when every pass has succeeded (`summary.json`, small, through
//! [`crate::io::output::write_atomic`]); the node logs live in a temporary folder
//! removed on success and on failure. A bad row is found in pass 1, before
//! any output exists.

use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender};
use std::time::Instant;

use twin_estimation::hysteresis::HysteresisKalman;
use twin_estimation::kalman::Gaussian;
use twin_estimation::smoother::rts_step;
use twin_estimation::{EstimationError, Node, NodeKind, ThresholdEvent, ThresholdKalman};

use super::formats::{
    AnalogReader, AnalogRow, EventReader, EventRow, LabError, LabStates, LoadedModel, load_model,
};
use super::nodelog::{
    LabFilter, Rec, decode, encode, get_gauss, put_gauss, rec_bytes, sm_bytes, with_prior,
};
use super::prefetch::Prefetch;
use super::sink::Sink;
use super::summary::{FilterStates, IntervalTicks, LabSummary, MaxRate, MeanNis, NOTES, Recording};
use crate::io::parquet::{RatesColumns, TableFormat, TableWriter, TraceColumns};
use crate::io::trace::{TRACE_HEADER, TraceLine, TraceSpans, push_f64, push_trace_row, push_u64};
use crate::sim::run::{head, head_node};
use crate::study::estimator::Estimator;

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

/// `LabError::Io` on `file`, for `map_err` (the path is copied only on error).
fn io_at(file: &Path) -> impl FnOnce(std::io::Error) -> LabError + '_ {
    move |source| LabError::Io {
        file: file.to_owned(),
        source,
    }
}

/// `LabError::Estimation` at `line` of `file`, for `map_err`.
fn est_at(file: &Path, line: u64) -> impl FnOnce(EstimationError) -> LabError + '_ {
    move |source| LabError::Estimation {
        file: file.to_owned(),
        line,
        source: Box::new(source),
    }
}

/// `LabError::ModelRejected` on `table` of the model `file`, for `map_err`
/// (a filter the library refuses to build; `load_model` has already checked
/// the values it reads).
fn rejected(file: &Path, table: &str) -> impl FnOnce(EstimationError) -> LabError {
    let (file, key) = (file.to_owned(), table.to_owned());
    move |source| LabError::ModelRejected {
        file,
        key,
        line: None,
        rule: "",
        source: Box::new(source),
    }
}

/// The three input files of a run.
#[derive(Debug, Clone, Copy)]
struct Inputs<'a> {
    analog: &'a Path,
    events: &'a Path,
    model: &'a Path,
}

/// The output folder of a run, its temporary files (removed when dropped,
/// on success and on failure) and the final names.
struct Workspace {
    out: PathBuf,
    /// The forward pass's node log.
    nodes: PathBuf,
    /// The backward pass's smoothed estimates.
    smooth: PathBuf,
    trace_tmp: PathBuf,
    rates_tmp: PathBuf,
    _cleanup: Cleanup,
}

impl Workspace {
    /// `ext`: the outputs' extension (`csv`, `parquet`).
    fn create(out: &Path, ext: &str) -> Result<Self, LabError> {
        std::fs::create_dir_all(out).map_err(io_at(out))?;
        let pid = std::process::id();
        let tmp_dir = out.join(format!(".estimate-tmp-{pid}"));
        std::fs::create_dir_all(&tmp_dir).map_err(io_at(&tmp_dir))?;
        let trace_tmp = out.join(format!(".trace.{ext}.tmp-{pid}"));
        let rates_tmp = out.join(format!(".rates.{ext}.tmp-{pid}"));
        Ok(Self {
            out: out.to_owned(),
            nodes: tmp_dir.join("nodes.bin"),
            smooth: tmp_dir.join("smooth.bin"),
            _cleanup: Cleanup(vec![tmp_dir, trace_tmp.clone(), rates_tmp.clone()]),
            trace_tmp,
            rates_tmp,
        })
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
    /// The outputs' format (`twin estimate --format`, `--compression`):
    /// `trace.csv` and `rates.csv`, or `trace.parquet` and `rates.parquet`
    /// ([`crate::io::parquet`]: the same columns, the same values bit for
    /// bit). The outputs of the other format left in `out/` by an earlier
    /// run are removed.
    pub format: TableFormat,
}

impl Default for EstimateOptions {
    fn default() -> Self {
        Self {
            trace: true,
            format: TableFormat::Csv,
        }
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
    let inputs = Inputs {
        analog: analog_path,
        events: events_path,
        model: model_path,
    };
    let t0 = Instant::now();
    let model = load_model(model_path)?;
    let ws = Workspace::create(out, options.format.extension())?;
    let run = Run {
        inputs,
        model: &model,
        ws: &ws,
        options,
        t0,
    };
    let done = match model.states {
        LabStates::Axis => run.passes(
            |tick| ThresholdKalman::new(model.config.clone(), model.initial, tick),
            model.initial,
            |_| FilterStates::axis(),
            [Estimator::Filter, Estimator::Smoother],
        )?,
        LabStates::InputBias(bias) => {
            let (cfg, initial) = model
                .input_bias(&bias)
                .map_err(rejected(model_path, "input_bias"))?;
            run.passes(
                |tick| ThresholdKalman::new(cfg.clone(), initial, tick),
                initial,
                |f: &ThresholdKalman<3, 1>| FilterStates::input_bias(f.posterior().0),
                [Estimator::BiasFilter, Estimator::BiasSmoother],
            )?
        }
        LabStates::Hysteresis { bias, hysteresis } => {
            let (cfg, initial) = model
                .hysteresis(&bias, &hysteresis)
                .map_err(rejected(model_path, "hysteresis"))?;
            run.passes(
                |tick| HysteresisKalman::new(cfg.clone(), initial, tick),
                initial,
                |f: &HysteresisKalman| FilterStates::hysteresis(f.posterior().0, f.model_sign()),
                [Estimator::HystFilter, Estimator::HystSmoother],
            )?
        }
    };
    let Done {
        stats,
        written,
        forward_s,
        backward_s,
        t2,
        states,
        estimators,
    } = done;
    let stats = &stats;
    let summary = LabSummary::new(
        recording(inputs, &model, stats, written.max_rate, options, states),
        estimators,
    );
    let summary_path = out.join("summary.json");
    let text = summary.to_json().map_err(|source| LabError::Json {
        file: summary_path.clone(),
        source,
    })?;
    publish(&ws, text.as_bytes(), options)?;
    let output_s = t2.elapsed().as_secs_f64();
    Ok(EstimateReport {
        analog_rows: stats.analog_rows,
        event_rows: stats.event_rows,
        nodes: stats.nodes,
        forward_s,
        backward_s,
        output_s,
        sync_s: written.sync_s,
        out: out.to_owned(),
    })
}

/// One run of `twin estimate`: what every pass needs.
#[derive(Clone, Copy)]
struct Run<'a> {
    inputs: Inputs<'a>,
    model: &'a LoadedModel,
    ws: &'a Workspace,
    options: &'a EstimateOptions,
    /// The command's start (the forward pass's time counts from it).
    t0: Instant,
}

/// What the three passes leave for the summary.
struct Done {
    stats: ForwardStats,
    written: Written,
    forward_s: f64,
    backward_s: f64,
    /// The output pass's start.
    t2: Instant,
    states: FilterStates,
    estimators: [Estimator; 2],
}

impl Run<'_> {
    /// The forward, backward and output passes with the filter `make`
    /// starts at the first analog row's tick (its posterior there is
    /// `initial`); `states` reads its final offsets, `estimators` name its
    /// filter and smoother rows.
    fn passes<const NX: usize, F: LabFilter<NX>>(
        self,
        make: impl FnOnce(u64) -> Result<F, EstimationError>,
        initial: Gaussian<NX>,
        states: impl FnOnce(&F) -> FilterStates,
        estimators: [Estimator; 2],
    ) -> Result<Done, LabError> {
        let forward = forward_pass(self.inputs, self.model, &self.ws.nodes, make)?;
        let forward_s = self.t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        backward_pass(&forward, &initial, self.ws, self.inputs.analog)?;
        let backward_s = t1.elapsed().as_secs_f64();

        let t2 = Instant::now();
        let written = output_pass(
            &forward,
            &initial,
            self.model,
            self.ws,
            self.options,
            self.inputs.analog,
        )?;
        Ok(Done {
            stats: forward.stats,
            written,
            forward_s,
            backward_s,
            t2,
            states: states(&forward.filter),
            estimators,
        })
    }
}

/// Counts and statistics of the forward pass.
#[derive(Debug, Clone, Copy)]
struct ForwardStats {
    first_tick: u64,
    last_tick: u64,
    analog_rows: u64,
    event_rows: u64,
    nodes: u64,
    intervals: IntervalTicks,
    nis: NisSums,
}

/// Sums of the normalised innovations squared, by node kind.
#[derive(Debug, Clone, Copy, Default)]
struct NisSums {
    sample: f64,
    event: f64,
    /// Event nodes with a noisy update (`S > 0`; the perfect update has none).
    event_nodes: u64,
}

impl NisSums {
    fn add<const NX: usize>(&mut self, n: &Node<NX>) {
        match n.kind {
            NodeKind::Sample => self.sample += n.innovation.nis(),
            NodeKind::Event { .. } => {
                if n.innovation.variance > 0.0 {
                    self.event += n.innovation.nis();
                    self.event_nodes += 1;
                }
            }
        }
    }
}

/// What the forward pass leaves: the filter (its cache holds the
/// discretisation of every interval met, for the priors recomputed later)
/// and the statistics; the nodes are in the log.
struct Forward<F> {
    filter: F,
    stats: ForwardStats,
}

/// The inputs opened, the first analog row read and the filter started at it.
struct Opened<F> {
    analog: Prefetch,
    events: EventReader,
    first: AnalogRow,
    pending: Option<EventRow>,
    filter: F,
}

fn open_inputs<F>(
    inputs: Inputs<'_>,
    model: &LoadedModel,
    make: impl FnOnce(u64) -> Result<F, EstimationError>,
) -> Result<Opened<F>, LabError> {
    let analog = AnalogReader::open(inputs.analog, model.time)?;
    let mut events = EventReader::open(
        inputs.events,
        model.time,
        model.model.thresholds.levels_rad.clone(),
    )?;
    let mut analog = Prefetch::spawn(analog);
    let first = analog.next_row()?.ok_or_else(|| LabError::Empty {
        file: inputs.analog.to_owned(),
        message: "no analog rows: need at least two (the first sets the start)".to_owned(),
    })?;
    let filter = make(first.tick).map_err(est_at(inputs.analog, first.line))?;
    let pending = events.next_row()?;
    if let Some(e) = pending
        && e.tick <= first.tick
    {
        return Err(LabError::EventOutside {
            file: inputs.events.to_owned(),
            line: e.line,
            tick: e.tick,
            first: first.tick,
            last: first.tick,
        });
    }
    Ok(Opened {
        analog,
        events,
        first,
        pending,
        filter,
    })
}

/// Pass 1: read and merge the inputs, run the filter over each sample's
/// true interval, and append every node to the log at `log_path`.
fn forward_pass<const NX: usize, F: LabFilter<NX>>(
    inputs: Inputs<'_>,
    model: &LoadedModel,
    log_path: &Path,
    make: impl FnOnce(u64) -> Result<F, EstimationError>,
) -> Result<Forward<F>, LabError> {
    let Opened {
        mut analog,
        mut events,
        first,
        mut pending,
        mut filter,
    } = open_inputs(inputs, model, make)?;
    let mut log = std::io::BufWriter::with_capacity(
        1 << 20,
        std::fs::File::create(log_path).map_err(io_at(log_path))?,
    );
    let mut stats = ForwardStats {
        first_tick: first.tick,
        last_tick: first.tick,
        analog_rows: 1,
        event_rows: u64::from(pending.is_some()),
        nodes: 0,
        intervals: IntervalTicks::new(u64::from(model.config.ticks_per_sample)),
        nis: NisSums::default(),
    };
    let mut bytes = Vec::with_capacity(rec_bytes(NX) * 8);
    let mut batch: Vec<ThresholdEvent> = Vec::new();
    let mut nodes: Vec<Node<NX>> = Vec::new();
    let mut u_prev = first.u_v;
    while let Some(row) = analog.next_row()? {
        stats.analog_rows += 1;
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
            stats.event_rows += u64::from(pending.is_some());
        }
        nodes.clear();
        filter
            .step_interval(u_prev, &batch, row.y_rad, row.tick, &mut nodes)
            .map_err(est_at(inputs.analog, row.line))?;
        stats.intervals.add(row.tick - stats.last_tick);
        bytes.clear();
        for n in &nodes {
            stats.nis.add(n);
            let rec = Rec {
                node: *n,
                u_v: u_prev,
                line: row.line,
            };
            encode(&mut bytes, &rec);
        }
        log.write_all(&bytes).map_err(io_at(log_path))?;
        stats.nodes += nodes.len() as u64;
        u_prev = row.u_v;
        stats.last_tick = row.tick;
    }
    if let Some(e) = pending {
        return Err(LabError::EventOutside {
            file: inputs.events.to_owned(),
            line: e.line,
            tick: e.tick,
            first: stats.first_tick,
            last: stats.last_tick,
        });
    }
    if stats.analog_rows < 2 {
        return Err(LabError::Empty {
            file: inputs.analog.to_owned(),
            message: "only one analog row: need at least two (the first sets the start)".to_owned(),
        });
    }
    log.flush().map_err(io_at(log_path))?;
    Ok(Forward { filter, stats })
}

/// Pass 2: the RTS smoother over the node log, chunk by chunk from the end,
/// one [`rts_step`] per node; the smoothed estimates go to `ws.smooth` at
/// their node's position. `initial` only fills the chunk buffer.
fn backward_pass<const NX: usize, F: LabFilter<NX>>(
    forward: &Forward<F>,
    initial: &Gaussian<NX>,
    ws: &Workspace,
    analog: &Path,
) -> Result<(), LabError> {
    let (rec_len, sm_len) = (rec_bytes(NX), sm_bytes(NX));
    let mut node_file = std::fs::File::open(&ws.nodes).map_err(io_at(&ws.nodes))?;
    let mut sm_file = std::fs::File::create(&ws.smooth).map_err(io_at(&ws.smooth))?;
    sm_file
        .set_len(forward.stats.nodes * sm_len as u64)
        .map_err(io_at(&ws.smooth))?;
    // The node after the current one, with its prior filled in, and its
    // smoothed estimate.
    let mut next: Option<(Rec<NX>, Gaussian<NX>)> = None;
    let mut end = forward.stats.nodes;
    let mut buf = vec![0u8; CHUNK * rec_len];
    let mut sm_out: Vec<u8> = Vec::with_capacity(CHUNK * sm_len);
    // On the heap: `CHUNK` estimates are megabytes.
    let mut sm: Vec<Gaussian<NX>> = std::iter::repeat_n(*initial, CHUNK).collect();
    while end > 0 {
        let start = end.saturating_sub(CHUNK as u64);
        let len = (end - start) as usize;
        node_file
            .seek(SeekFrom::Start(start * rec_len as u64))
            .and_then(|_| node_file.read_exact(&mut buf[..len * rec_len]))
            .map_err(io_at(&ws.nodes))?;
        for i in (0..len).rev() {
            let rec: Rec<NX> = decode(&buf[i * rec_len..(i + 1) * rec_len]);
            let g = match &mut next {
                None => rec.node.posterior,
                Some((nx, later)) => {
                    let a = with_prior(nx, &rec.node.posterior, rec.node.tick, &forward.filter)
                        .map_err(est_at(analog, nx.line))?;
                    rts_step(&rec.node.posterior, &a, &nx.node.prior, later)
                        .map_err(est_at(analog, rec.line))?
                }
            };
            sm[i] = g;
            next = Some((rec, g));
        }
        sm_out.clear();
        for g in &sm[..len] {
            put_gauss(&mut sm_out, g);
        }
        sm_file
            .seek(SeekFrom::Start(start * sm_len as u64))
            .and_then(|_| sm_file.write_all(&sm_out))
            .map_err(io_at(&ws.smooth))?;
        end = start;
    }
    Ok(())
}

/// The header of `rates.csv`.
pub const RATES_HEADER: &str =
    "tick,time_s,rate_filter_rad_s,rate_filter_std_rad_s,rate_smooth_rad_s,rate_smooth_std_rad_s\n";

/// The formatted rows of one slice of a chunk: CSV text, or Parquet
/// columns (only those of the run's format are filled).
#[derive(Debug, Clone, Default)]
struct ChunkText {
    trace: Vec<u8>,
    rates: Vec<u8>,
    trace_cols: TraceColumns,
    rates_cols: RatesColumns,
}

/// One output file being written.
enum Out {
    Csv(Sink),
    /// Boxed: the writer is large, the CSV sink small.
    Parquet(Box<TableWriter<Sink>>),
}

/// `LabError::Parquet` on `file`, for `map_err`.
fn pq_at(file: &Path) -> impl FnOnce(parquet::errors::ParquetError) -> LabError + '_ {
    move |source| LabError::Parquet {
        file: file.to_owned(),
        row: String::new(),
        source: Box::new(source),
    }
}

impl Out {
    /// Create `path` with the CSV `header`, or a Parquet table of `schema`.
    fn create(
        path: &Path,
        format: TableFormat,
        header: &str,
        schema: fn() -> arrow_schema::SchemaRef,
    ) -> Result<Self, LabError> {
        let mut sink = Sink::create(path).map_err(io_at(path))?;
        Ok(match format {
            TableFormat::Csv => {
                sink.write_all(header.as_bytes()).map_err(io_at(path))?;
                Self::Csv(sink)
            }
            TableFormat::Parquet(c) => Self::Parquet(Box::new(
                TableWriter::new(sink, schema(), c).map_err(pq_at(path))?,
            )),
        })
    }

    /// Append the CSV `text` or the Parquet batch of `cols` (which is left empty).
    fn write(
        &mut self,
        path: &Path,
        text: &[u8],
        cols: impl FnOnce() -> Result<arrow_array::RecordBatch, parquet::errors::ParquetError>,
    ) -> Result<(), LabError> {
        match self {
            Self::Csv(s) => s.write_all(text).map_err(io_at(path)),
            Self::Parquet(w) => {
                let batch = cols().map_err(pq_at(path))?;
                w.write(&batch).map_err(pq_at(path))
            }
        }
    }

    /// Finish the file and wait until it is on disk.
    fn finish(self, path: &Path) -> Result<(), LabError> {
        let sink = match self {
            Self::Csv(s) => s,
            Self::Parquet(w) => w.finish().map_err(pq_at(path))?,
        };
        let f = sink.finish().map_err(io_at(path))?;
        f.sync_all().map_err(io_at(path))
    }
}

/// The two output files being written (`trace` absent with `--no-trace`).
struct Sinks {
    trace: Option<Out>,
    rates: Out,
}

impl Sinks {
    /// Create the temporary outputs (CSV: and write their headers).
    fn create(ws: &Workspace, options: &EstimateOptions) -> Result<Self, LabError> {
        let f = options.format;
        let trace = if options.trace {
            let schema = crate::io::parquet::trace_schema;
            Some(Out::create(&ws.trace_tmp, f, TRACE_HEADER, schema)?)
        } else {
            None
        };
        let schema = crate::io::parquet::rates_schema;
        let rates = Out::create(&ws.rates_tmp, f, RATES_HEADER, schema)?;
        Ok(Self { trace, rates })
    }

    /// Write every set of chunk texts that arrives, in order, and send the
    /// buffers back for reuse.
    fn write_chunks(
        mut self,
        full: Receiver<Vec<ChunkText>>,
        empty: Sender<Vec<ChunkText>>,
        ws: &Workspace,
    ) -> Result<Self, LabError> {
        for mut bufs in full {
            for text in &mut bufs {
                if let Some(t) = self.trace.as_mut() {
                    let cols = &mut text.trace_cols;
                    t.write(&ws.trace_tmp, &text.trace, || cols.take_batch())?;
                }
                let cols = &mut text.rates_cols;
                self.rates
                    .write(&ws.rates_tmp, &text.rates, || cols.take_batch())?;
            }
            let _ = empty.send(bufs);
        }
        Ok(self)
    }

    /// Write what is staged and wait until both files are on disk.
    fn finish(self, ws: &Workspace) -> Result<(), LabError> {
        if let Some(t) = self.trace {
            t.finish(&ws.trace_tmp)?;
        }
        self.rates.finish(&ws.rates_tmp)
    }
}

/// Reads the node log and the smoothed log forward, chunk by chunk.
struct ChunkReader {
    nodes: std::io::BufReader<std::fs::File>,
    smooth: std::io::BufReader<std::fs::File>,
    node_bytes: Vec<u8>,
    smooth_bytes: Vec<u8>,
    /// Bytes of a node record and of a smoothed record.
    rec_len: usize,
    sm_len: usize,
}

impl ChunkReader {
    /// The logs of an `nx`-state filter.
    fn open(ws: &Workspace, nx: usize) -> Result<Self, LabError> {
        let open = |p: &Path| -> Result<_, LabError> {
            let f = std::fs::File::open(p).map_err(io_at(p))?;
            Ok(std::io::BufReader::with_capacity(1 << 20, f))
        };
        Ok(Self {
            nodes: open(&ws.nodes)?,
            smooth: open(&ws.smooth)?,
            node_bytes: vec![0u8; CHUNK * rec_bytes(nx)],
            smooth_bytes: vec![0u8; CHUNK * sm_bytes(nx)],
            rec_len: rec_bytes(nx),
            sm_len: sm_bytes(nx),
        })
    }

    /// The next `len` node records and their smoothed records.
    fn read(&mut self, len: usize, ws: &Workspace) -> Result<(&[u8], &[u8]), LabError> {
        let (nb, sb) = (
            &mut self.node_bytes[..len * self.rec_len],
            &mut self.smooth_bytes[..len * self.sm_len],
        );
        self.nodes.read_exact(nb).map_err(io_at(&ws.nodes))?;
        self.smooth.read_exact(sb).map_err(io_at(&ws.smooth))?;
        Ok((nb, sb))
    }
}

/// What the output pass found.
struct Written {
    max_rate: MaxRate,
    /// Seconds waiting for the outputs to reach the disk.
    sync_s: f64,
}

/// Pass 3: read both logs forward and format them, chunk by chunk on
/// several threads, while one writer thread writes the previous chunk (two
/// sets of chunk buffers circulate, so memory stays bounded); then sync.
fn output_pass<const NX: usize, F: LabFilter<NX>>(
    forward: &Forward<F>,
    initial: &Gaussian<NX>,
    model: &LoadedModel,
    ws: &Workspace,
    options: &EstimateOptions,
    analog: &Path,
) -> Result<Written, LabError> {
    let sinks = Sinks::create(ws, options)?;
    let mut chunks = ChunkReader::open(ws, NX)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(8));
    let fmt = RowFormat {
        filter: &forward.filter,
        tick_s: model.config.tick_s,
        with_trace: options.trace,
        parquet: matches!(options.format, TableFormat::Parquet(_)),
    };
    let total = forward.stats.nodes;
    let (full_tx, full_rx) = std::sync::mpsc::sync_channel::<Vec<ChunkText>>(1);
    let (empty_tx, empty_rx) = std::sync::mpsc::channel::<Vec<ChunkText>>();
    for _ in 0..2 {
        let _ = empty_tx.send(vec![ChunkText::default(); threads]);
    }
    let (produced, written) = std::thread::scope(|scope| {
        let writer = scope.spawn(move || sinks.write_chunks(full_rx, empty_tx, ws));
        let produced = (|| -> Result<MaxRate, LabError> {
            let mut max_rate = MaxRate::default();
            let mut done = 0u64;
            // The node before the chunk: the filter's start for the first.
            let mut previous = Previous {
                posterior: *initial,
                tick: forward.stats.first_tick,
            };
            while done < total {
                let len = (total - done).min(CHUNK as u64) as usize;
                let (nodes, smoothed) = chunks.read(len, ws)?;
                // The writer has stopped (an error it reports) if no buffers come back.
                let Ok(mut bufs) = empty_rx.recv() else {
                    return Ok(max_rate);
                };
                let chunk = Records {
                    nodes,
                    smoothed,
                    previous,
                };
                let m = format_chunk(chunk, fmt, &mut bufs).map_err(|e| match e {
                    ChunkError::Panicked => LabError::Io {
                        file: ws.trace_tmp.clone(),
                        source: std::io::Error::other("a formatting thread panicked"),
                    },
                    ChunkError::Estimation(line, e) => est_at(analog, line)(e),
                })?;
                max_rate = max_rate.max(m);
                previous = Previous::of(&nodes[(len - 1) * rec_bytes(NX)..]);
                if full_tx.send(bufs).is_err() {
                    return Ok(max_rate);
                }
                done += len as u64;
            }
            Ok(max_rate)
        })();
        drop(full_tx);
        let written = writer.join().unwrap_or_else(|_| {
            Err(LabError::Io {
                file: ws.trace_tmp.clone(),
                source: std::io::Error::other("the writer thread panicked"),
            })
        });
        (produced, written)
    });
    let max_rate = produced?;
    let sinks = written?;
    let t_sync = Instant::now();
    sinks.finish(ws)?;
    Ok(Written {
        max_rate,
        sync_s: t_sync.elapsed().as_secs_f64(),
    })
}

/// What formatting needs besides the records.
struct RowFormat<'a, F> {
    /// For the priors, recomputed from the previous posterior.
    filter: &'a F,
    /// `T_t` [s].
    tick_s: f64,
    /// Write `trace.csv` rows (else `rates.csv` rows only).
    with_trace: bool,
    /// Gather Parquet columns instead of CSV text.
    parquet: bool,
}

// Copy for any `F` (a derive would ask `F: Copy`).
impl<F> Clone for RowFormat<'_, F> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<F> Copy for RowFormat<'_, F> {}

/// The node before a run of records: the prior of the run's first node is
/// predicted from it.
#[derive(Clone, Copy)]
struct Previous<const NX: usize> {
    posterior: Gaussian<NX>,
    tick: u64,
}

impl<const NX: usize> Previous<NX> {
    /// The node of the record at the start of `b`.
    fn of(b: &[u8]) -> Self {
        let r: Rec<NX> = decode(b);
        Self {
            posterior: r.node.posterior,
            tick: r.node.tick,
        }
    }
}

/// A run of consecutive records: node records, the smoothed records of the
/// same nodes, and the node before the first.
#[derive(Clone, Copy)]
struct Records<'a, const NX: usize> {
    nodes: &'a [u8],
    smoothed: &'a [u8],
    previous: Previous<NX>,
}

/// Why a chunk could not be formatted.
enum ChunkError {
    Panicked,
    /// The prior of the node of this analog line could not be recomputed.
    Estimation(u64, EstimationError),
}

/// Format one chunk on `bufs.len()` threads, the `t`-th slice into
/// `bufs[t]` (written in order, so the bytes do not depend on the thread
/// count); returns the largest |rate| of the filter and the smoother.
fn format_chunk<const NX: usize, F: LabFilter<NX>>(
    chunk: Records<'_, NX>,
    fmt: RowFormat<'_, F>,
    bufs: &mut [ChunkText],
) -> Result<MaxRate, ChunkError> {
    let (rec_len, sm_len) = (rec_bytes(NX), sm_bytes(NX));
    let len = chunk.nodes.len() / rec_len;
    let per = len.div_ceil(bufs.len());
    let results: Option<Vec<_>> = std::thread::scope(|inner| {
        let handles: Vec<_> = bufs
            .iter_mut()
            .enumerate()
            .map(|(t, text)| {
                let (a, b) = ((t * per).min(len), ((t + 1) * per).min(len));
                let part = Records {
                    nodes: &chunk.nodes[a * rec_len..b * rec_len],
                    smoothed: &chunk.smoothed[a * sm_len..b * sm_len],
                    previous: if a == 0 {
                        chunk.previous
                    } else {
                        Previous::of(&chunk.nodes[(a - 1) * rec_len..])
                    },
                };
                inner.spawn(move || format_rows(part, fmt, text))
            })
            .collect();
        handles.into_iter().map(|h| h.join().ok()).collect()
    });
    let mut max_rate = MaxRate::default();
    for r in results.ok_or(ChunkError::Panicked)? {
        max_rate = max_rate.max(r.map_err(|(line, e)| ChunkError::Estimation(line, e))?);
    }
    Ok(max_rate)
}

/// Format the trace and rate rows of a run of records into `text` (cleared
/// first; the trace rows by [`push_trace_row`], `twin run`'s formatter);
/// returns the largest |rate| of the filter and the smoother.
fn format_rows<const NX: usize, F: LabFilter<NX>>(
    run: Records<'_, NX>,
    fmt: RowFormat<'_, F>,
    text: &mut ChunkText,
) -> Result<MaxRate, (u64, EstimationError)> {
    let (rec_len, sm_len) = (rec_bytes(NX), sm_bytes(NX));
    let n = run.nodes.len() / rec_len;
    text.trace.clear();
    text.rates.clear();
    if fmt.parquet {
        if fmt.with_trace {
            text.trace_cols.reserve(n);
        }
        text.rates_cols.reserve(n);
    } else {
        if fmt.with_trace {
            text.trace.reserve(n * 420);
        }
        text.rates.reserve(n * 100);
    }
    let mut max_rate = MaxRate::default();
    let mut previous = run.previous;
    for i in 0..n {
        let mut r: Rec<NX> = decode(&run.nodes[i * rec_len..(i + 1) * rec_len]);
        with_prior(&mut r, &previous.posterior, previous.tick, fmt.filter)
            .map_err(|e| (r.line, e))?;
        previous = Previous {
            posterior: r.node.posterior,
            tick: r.node.tick,
        };
        let s: Gaussian<NX> = get_gauss(&run.smoothed[i * sm_len..(i + 1) * sm_len], 0);
        // The trace and the rates are of `[θ, θ̇]` (the offsets' final
        // estimates are in summary.json).
        let (node, s) = (head_node(&r.node), head(&s));
        let node = &node;
        let line = TraceLine {
            node,
            truth: None,
            smoothed: &s,
            input_v: r.u_v,
        };
        if fmt.parquet {
            if fmt.with_trace {
                text.trace_cols.push(&line, fmt.tick_s);
            }
            if node.kind == NodeKind::Sample {
                text.rates_cols
                    .push(node.tick, rate_values(node, &s, fmt.tick_s));
                max_rate.filter = max_rate.filter.max(node.posterior.x[1].abs());
                max_rate.smoother = max_rate.smoother.max(s.x[1].abs());
            }
            continue;
        }
        let spans = fmt
            .with_trace
            .then(|| push_trace_row(&mut text.trace, &line, fmt.tick_s));
        if node.kind == NodeKind::Sample {
            let trace = spans.as_ref().map(|sp| (&text.trace[..], sp));
            push_rate_row(&mut text.rates, node, &s, fmt.tick_s, trace);
            max_rate.filter = max_rate.filter.max(node.posterior.x[1].abs());
            max_rate.smoother = max_rate.smoother.max(s.x[1].abs());
        }
    }
    Ok(max_rate)
}

/// The values of a sample node's `rates` row after its tick: `time_s`, the
/// filter's rate and its standard deviation, the smoother's (the values
/// [`push_rate_row`] prints).
fn rate_values(node: &Node<2>, smoothed: &Gaussian<2>, tick_s: f64) -> [f64; 5] {
    let p_std = node.posterior.p[(1, 1)].max(0.0).sqrt();
    let s_std = smoothed.p[(1, 1)].max(0.0).sqrt();
    [
        node.tick as f64 * tick_s,
        node.posterior.x[1],
        p_std,
        smoothed.x[1],
        s_std,
    ]
}

/// Append the `rates.csv` row of a sample node. With the node's trace row
/// (`trace`: the buffer and where its fields are), tick, time and both
/// rates are copied from it instead of being formatted again.
fn push_rate_row(
    out: &mut Vec<u8>,
    node: &Node<2>,
    smoothed: &Gaussian<2>,
    tick_s: f64,
    trace: Option<(&[u8], &TraceSpans)>,
) {
    let p_std = node.posterior.p[(1, 1)].max(0.0).sqrt();
    let s_std = smoothed.p[(1, 1)].max(0.0).sqrt();
    if let Some((tr, spans)) = trace {
        let copy = |out: &mut Vec<u8>, field: &std::ops::Range<usize>| {
            out.extend_from_slice(&tr[field.clone()]);
        };
        copy(out, &spans.tick);
        out.push(b',');
        copy(out, &spans.time_s);
        out.push(b',');
        copy(out, &spans.v_est);
        out.push(b',');
        push_f64(out, p_std);
        out.push(b',');
        copy(out, &spans.v_smooth);
        out.push(b',');
        push_f64(out, s_std);
    } else {
        push_u64(out, node.tick);
        let t = node.tick as f64 * tick_s;
        for v in [t, node.posterior.x[1], p_std, smoothed.x[1], s_std] {
            out.push(b',');
            push_f64(out, v);
        }
    }
    out.push(b'\n');
}

/// The recording's statistics for `summary.json`.
fn recording(
    inputs: Inputs<'_>,
    model: &LoadedModel,
    stats: &ForwardStats,
    max_rate: MaxRate,
    options: &EstimateOptions,
    states: FilterStates,
) -> Recording {
    let samples = stats.analog_rows - 1;
    let tick_s = model.config.tick_s;
    let nis = &stats.nis;
    Recording {
        analog: inputs.analog.display().to_string(),
        events: inputs.events.display().to_string(),
        model: inputs.model.display().to_string(),
        update: model.config.update,
        analog_rows: stats.analog_rows,
        event_rows: stats.event_rows,
        event_nodes: stats.nodes - samples,
        nodes: stats.nodes,
        first_tick: stats.first_tick,
        last_tick: stats.last_tick,
        tick_s,
        duration_s: (stats.last_tick - stats.first_tick) as f64 * tick_s,
        interval_ticks: stats.intervals,
        mean_nis: MeanNis {
            analog: nis.sample / samples as f64,
            threshold: (nis.event_nodes > 0).then(|| nis.event / nis.event_nodes as f64),
        },
        max_abs_rate_rad_s: max_rate,
        trace_csv: options.trace && options.format == TableFormat::Csv,
        outputs: outputs(options),
        states,
        notes: NOTES,
    }
}

/// The file names a run writes besides `summary.json`.
fn outputs(options: &EstimateOptions) -> Vec<String> {
    let ext = options.format.extension();
    let trace = options.trace.then(|| format!("trace.{ext}"));
    trace.into_iter().chain([format!("rates.{ext}")]).collect()
}

/// Move the outputs to their names (removing a stale trace when none was
/// written, and the outputs of the other format) and write
/// `summary.json`, atomically.
fn publish(ws: &Workspace, summary_json: &[u8], options: &EstimateOptions) -> Result<(), LabError> {
    let ext = options.format.extension();
    let trace_path = ws.out.join(format!("trace.{ext}"));
    let rates_path = ws.out.join(format!("rates.{ext}"));
    let summary_path = ws.out.join("summary.json");
    let other = if ext == "csv" { "parquet" } else { "csv" };
    let mut stale = vec![
        ws.out.join(format!("trace.{other}")),
        ws.out.join(format!("rates.{other}")),
    ];
    if options.trace {
        std::fs::rename(&ws.trace_tmp, &trace_path).map_err(io_at(&trace_path))?;
    } else {
        stale.push(trace_path);
    }
    for p in stale.iter().filter(|p| p.exists()) {
        std::fs::remove_file(p).map_err(io_at(p))?;
    }
    std::fs::rename(&ws.rates_tmp, &rates_path).map_err(io_at(&rates_path))?;
    crate::io::output::write_atomic(&summary_path, summary_json).map_err(io_at(&summary_path))
}
