//! The batched engine's GPU back end (feature `gpu`): the lanes of
//! [`super::lane`] as a WGSL compute kernel (`shader.wgsl`), one invocation
//! per seed, in `f64` through wgpu's `SHADER_F64` on Vulkan. An adapter
//! without `f64` is an error naming it ([`BatchError::GpuWithoutF64`]),
//! never a silent `f32` run.
//!
//! The kernel's constants are written into a prelude from the same Rust
//! values the CPU lanes use ([`super::math`], [`super::philox`],
//! [`Plan`]), so both back ends compute the same operations on the same
//! numbers.

use std::fmt::Write as _;

use wgpu::util::DeviceExt;

use crate::sim::batch::error::BatchError;
use crate::sim::batch::lane::SlotSums;
use crate::sim::batch::math::{COS_COEFFS, LN_2, LN_COEFFS, SIN_COEFFS};
use crate::sim::batch::philox::{M0, M1, STREAM_ANALOG, STREAM_PLANT, W0, W1, seed_key};
use crate::sim::batch::plan::{MAX_OCCURRENCES, Plan, SeedPlan};

/// Node fields in the kernel's scratch buffer (14 of `lane::BNode` plus the
/// smoothed rate).
const NODE_STRIDE: usize = 15;
/// Threshold events one period may hold in the kernel.
const MAX_EVENTS: usize = 16;
/// `f64` values a tone takes in the seed buffer.
const TONE_STRIDE: usize = 11;
/// Invocations per workgroup.
const WORKGROUP: u32 = 64;

/// Kernel status codes (0: ok).
const ERRORS: [(&str, &str); 7] = [
    ("ERR_DIVERGED", "diverged"),
    ("ERR_PD", "PD input"),
    ("ERR_THRESHOLD_UPDATE", "threshold update"),
    ("ERR_ANALOG_UPDATE", "analog update (eq. 9)"),
    ("ERR_SMOOTHER", "RTS smoother gain"),
    ("ERR_OCCURRENCES", "too many crossings in a cycle"),
    ("ERR_CAPACITY", "the kernel's node or event capacity"),
];

/// `v` as a WGSL `f64` literal with the same bits (shortest round trip).
fn lit(v: f64) -> String {
    format!("{v:e}lf")
}

/// A Horner chain `p = p x + c` from `p = 0`, as the CPU's loops run it.
fn horner(name: &str, coeffs: &[f64]) -> String {
    let mut s = format!("fn {name}(x: f64) -> f64 {{\n    var p = 0.0lf;\n");
    for c in coeffs {
        let _ = writeln!(s, "    p = p * x + {};", lit(*c));
    }
    s.push_str("    return p;\n}\n");
    s
}

/// The plan as one `f64` buffer and the prelude naming its offsets.
struct Layout {
    data: Vec<f64>,
    prelude: String,
    node_cap: usize,
    out_stride: usize,
    seed_stride: usize,
    max_tones: usize,
}

fn layout(plan: &Plan, seeds: &[SeedPlan]) -> Layout {
    let mut data = Vec::new();
    let mut pre = String::new();
    let mut put = |name: &str, vals: &[f64], pre: &mut String| {
        let _ = writeln!(pre, "const {name}: u32 = {}u;", data.len());
        data.extend_from_slice(vals);
    };
    let flat = |m: &[[f64; 2]; 2]| [m[0][0], m[0][1], m[1][0], m[1][1]];
    let (kp, kd, ffw, control) = match plan.control {
        crate::sim::batch::plan::BatchControl::None => (0.0, 0.0, 0.0, 0.0),
        crate::sim::batch::plan::BatchControl::Pd {
            kp_v_per_rad,
            kd_v_s_per_rad,
            feedforward_weight,
        } => (kp_v_per_rad, kd_v_s_per_rad, feedforward_weight, 1.0),
    };
    let update = match plan.update {
        twin_estimation::ThresholdUpdate::None => 0.0,
        twin_estimation::ThresholdUpdate::Perfect => 1.0,
        twin_estimation::ThresholdUpdate::TimingAware => 2.0,
    };
    put("P_TICK_S", &[plan.tick_s], &mut pre);
    put("P_PHI_TICK", &flat(&plan.phi_tick), &mut pre);
    put("P_GAMMA_TICK", &plan.gamma_tick, &mut pre);
    put("P_PHI_PERIOD", &flat(&plan.phi_period), &mut pre);
    put("P_GAMMA_PERIOD", &plan.gamma_period, &mut pre);
    put("P_NOISE_CHOL", &flat(&plan.noise_chol), &mut pre);
    put("P_ACCEL", &plan.accel, &mut pre);
    put("P_HYSTERESIS", &[plan.hysteresis_v], &mut pre);
    put("P_ANALOG_GAIN", &[plan.analog_gain], &mut pre);
    put("P_ANALOG_STD", &[plan.analog_noise_std_rad], &mut pre);
    put("P_R_ANALOG", &[plan.r_analog], &mut pre);
    put("P_HALF_ROW", &plan.half_row, &mut pre);
    put("P_HALF_INPUT", &[plan.half_input], &mut pre);
    put("P_RATE_ROW", &plan.rate_row, &mut pre);
    put("P_RATE_INPUT", &[plan.rate_input], &mut pre);
    put("P_X0", &plan.x0, &mut pre);
    put(
        "P_P0",
        &[plan.p0[0][0], plan.p0[1][0], plan.p0[1][1]],
        &mut pre,
    );
    put("P_PLANT_X0", &plan.plant_x0, &mut pre);
    put("P_PD", &[kp, kd, ffw], &mut pre);
    put("P_CONTROL", &[control], &mut pre);
    put("P_UPDATE", &[update], &mut pre);
    put("P_LIMIT", &[plan.limit_rad], &mut pre);
    put(
        "P_PLANT_NOISE",
        &[if plan.plant_noise { 1.0 } else { 0.0 }],
        &mut pre,
    );
    put("P_GATE", &[plan.event_gate_nis], &mut pre);
    put("O_LEVELS", &plan.levels_rad, &mut pre);
    put("O_FF", &plan.feedforward_v, &mut pre);
    put("O_REF", &plan.reference_rad, &mut pre);
    put("O_REFRATE", &plan.reference_rate_rad_s, &mut pre);
    put(
        "O_FA",
        &plan.fa.iter().flat_map(flat).collect::<Vec<_>>(),
        &mut pre,
    );
    put("O_FB", &plan.fb.concat(), &mut pre);
    put(
        "O_FQ",
        &plan.fq.iter().flat_map(flat).collect::<Vec<_>>(),
        &mut pre,
    );
    put(
        "O_BRIDGE",
        &plan.bridge.iter().flat_map(flat).collect::<Vec<_>>(),
        &mut pre,
    );
    let ns = plan.samples_per_cycle as usize;
    let levels = plan.levels_rad.len();
    let kept = (plan.cycles - plan.first_kept_cycle) as usize + 1;
    let node_cap = kept * ns + kept * levels * 2 * MAX_OCCURRENCES + 8;
    let out_stride = 4 * plan.slots() + 4;
    let max_tones = seeds
        .iter()
        .map(|s| s.tones.len())
        .max()
        .unwrap_or(0)
        .max(1);
    let seed_stride = 1 + TONE_STRIDE * max_tones;
    let per_cycle = plan.ticks_per_sample * plan.samples_per_cycle;
    let u32s = [
        ("N", plan.ticks_per_sample as usize),
        ("NS", ns),
        ("TOTAL", plan.total_samples as usize),
        ("FIRST_KEPT_CYCLE", plan.first_kept_cycle as usize),
        (
            "FIRST_KEPT_TICK",
            (plan.first_kept_cycle * per_cycle) as usize,
        ),
        ("CYCLES", plan.cycles as usize),
        ("N_LEVELS", levels),
        ("SEEN_LEN", (2 * levels).max(1)),
        ("SLOTS", plan.slots()),
        ("MAX_OCC", MAX_OCCURRENCES),
        ("NODE_CAP", node_cap),
        ("NODE_STRIDE", NODE_STRIDE),
        ("MAX_EVENTS", MAX_EVENTS),
        ("MAX_TONES", max_tones),
        ("SEED_STRIDE", seed_stride),
        ("OUT_STRIDE", out_stride),
        ("STREAM_PLANT", STREAM_PLANT as usize),
        ("STREAM_ANALOG", STREAM_ANALOG as usize),
    ];
    for (name, v) in u32s {
        let _ = writeln!(pre, "const {name}: u32 = {v}u;");
    }
    for (i, (name, _)) in ERRORS.iter().enumerate() {
        let _ = writeln!(pre, "const {name}: u32 = {}u;", i + 1);
    }
    for (name, v) in [
        ("PHILOX_M0", M0),
        ("PHILOX_M1", M1),
        ("PHILOX_W0", W0),
        ("PHILOX_W1", W1),
    ] {
        let _ = writeln!(pre, "const {name}: u32 = {v}u;");
    }
    let f64s = [
        ("MAX_F64", f64::MAX),
        ("MIN_POSITIVE", f64::MIN_POSITIVE),
        ("FRAC_1_SQRT_2", std::f64::consts::FRAC_1_SQRT_2),
        ("LN_2", LN_2),
        ("TAU", std::f64::consts::TAU),
        ("TWO_32", 4_294_967_296.0),
        ("TWO_M52", 1.0 / 4_503_599_627_370_496.0),
    ];
    for (name, v) in f64s {
        let _ = writeln!(pre, "const {name}: f64 = {};", lit(v));
    }
    pre.push_str(&horner("ln_poly", &LN_COEFFS));
    pre.push_str(&horner("sin_poly", &SIN_COEFFS));
    pre.push_str(&horner("cos_poly", &COS_COEFFS));
    Layout {
        data,
        prelude: pre,
        node_cap,
        out_stride,
        seed_stride,
        max_tones,
    }
}

/// A device with `SHADER_F64`.
struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    max_binding_bytes: u64,
    adapter: String,
}

/// The device [`open`] found, kept for the process: a sweep runs many
/// batches, and enumerating adapters and opening a device each time costs
/// more than a small batch. A failure is not kept (the next call tries
/// again).
static DEVICE: std::sync::Mutex<Option<std::sync::Arc<Gpu>>> = std::sync::Mutex::new(None);

/// The process's device ([`DEVICE`]), opened on first use.
fn device() -> Result<std::sync::Arc<Gpu>, BatchError> {
    let mut slot = DEVICE
        .lock()
        .map_err(|_| BatchError::Gpu("the device cache was poisoned by a panic".to_owned()))?;
    if let Some(g) = slot.as_ref() {
        return Ok(g.clone());
    }
    let g = std::sync::Arc::new(open()?);
    *slot = Some(g.clone());
    Ok(g)
}

/// The first Vulkan adapter with `SHADER_F64` (a discrete or integrated
/// GPU before a CPU one).
fn open() -> Result<Gpu, BatchError> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::VULKAN,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
    if adapters.is_empty() {
        return Err(BatchError::NoGpuAdapter);
    }
    adapters.sort_by_key(|a| a.get_info().device_type == wgpu::DeviceType::Cpu);
    let names = adapters
        .iter()
        .map(|a| {
            let i = a.get_info();
            format!("{} ({:?}, {})", i.name, i.device_type, i.driver)
        })
        .collect::<Vec<_>>()
        .join(", ");
    let adapter = adapters
        .into_iter()
        .find(|a| a.features().contains(wgpu::Features::SHADER_F64))
        .ok_or(BatchError::GpuWithoutF64 { adapters: names })?;
    let info = adapter.get_info();
    let limits = adapter.limits();
    let required_limits = wgpu::Limits {
        max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
        max_buffer_size: limits.max_buffer_size,
        ..wgpu::Limits::default()
    };
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("twin batch"),
        required_features: wgpu::Features::SHADER_F64,
        required_limits,
        ..wgpu::DeviceDescriptor::default()
    }))
    .map_err(|e| BatchError::Gpu(format!("request_device: {e}")))?;
    Ok(Gpu {
        device,
        queue,
        max_binding_bytes: limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size),
        adapter: format!("{} ({:?}, {})", info.name, info.device_type, info.driver),
    })
}

/// Error scopes for every kind of wgpu error (validation, out of memory,
/// internal: a driver that cannot compile the kernel), innermost last.
fn error_scopes(dev: &wgpu::Device) -> [wgpu::ErrorScopeGuard; 3] {
    [
        dev.push_error_scope(wgpu::ErrorFilter::Internal),
        dev.push_error_scope(wgpu::ErrorFilter::OutOfMemory),
        dev.push_error_scope(wgpu::ErrorFilter::Validation),
    ]
}

/// Pops [`error_scopes`] (innermost first): the first error caught, if any.
fn pop_scopes(scopes: [wgpu::ErrorScopeGuard; 3], what: &str) -> Result<(), BatchError> {
    let mut first = None;
    for s in scopes.into_iter().rev() {
        if let Some(e) = pollster::block_on(s.pop()) {
            first.get_or_insert(e);
        }
    }
    first.map_or(Ok(()), |e| Err(BatchError::Gpu(format!("{what}: {e}"))))
}

fn bytes_f64(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The name of the GPU adapter [`run`] uses.
///
/// # Errors
/// No Vulkan adapter, or none with `SHADER_F64`.
pub fn adapter_name() -> Result<String, BatchError> {
    device().map(|g| g.adapter.clone())
}

/// Runs every seed's lane on the GPU, in chunks that fit its buffers (each
/// lane keyed by its own [`SeedPlan::base_seed`]).
///
/// # Errors
/// No adapter with `f64`, a wgpu failure, or the first failing seed's error.
pub fn run(plan: &Plan, seeds: &[SeedPlan]) -> Result<Vec<SlotSums>, BatchError> {
    if plan.event_gate_nis > 0.0 && !plan.levels_rad.is_empty() {
        // The kernel has the gate (shader.wgsl), but on lavapipe (Mesa 22.3)
        // every thresholded lane came back empty with it on: not verified,
        // so not run.
        return Err(BatchError::Unsupported {
            key: "thresholds.capacitive.event_gate_nis".to_owned(),
            why: "the GPU back end's event gate is not verified (set it to 0, or use the CPU engine, which applies it)".to_owned(),
        });
    }
    if !plan.levels_rad.is_empty() {
        return Err(BatchError::Unsupported {
            key: "thresholds.levels_rad".to_owned(),
            why: "the GPU kernel's threshold path disagrees with the CPU engine on lavapipe \
                  (a lane in 24 seeds at 20 ticks per sample, up to 7e-2 relative at 30 and 40, \
                  no results at 50; cause not found, docs/sweep.md): on the GPU only scenes \
                  without thresholds (thresholds.levels_rad = [], updates = []) run; use the \
                  CPU engine"
                .to_owned(),
        });
    }
    let gpu = device()?;
    let lay = layout(plan, seeds);
    let source = format!("{}\n{}", lay.prelude, include_str!("shader.wgsl"));
    // wgpu reports validation errors to an error scope (otherwise to a
    // handler, and the dispatch is dropped): every one is a BatchError.
    let scopes = error_scopes(&gpu.device);
    let module = gpu
        .device
        .create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("twin batch kernel"),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
    let pipeline = gpu
        .device
        .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("twin batch"),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            cache: None,
        });
    pop_scopes(scopes, "building the kernel")?;
    let node_bytes = (lay.node_cap * NODE_STRIDE * 8) as u64;
    let chunk = (gpu.max_binding_bytes / node_bytes).clamp(1, 4096) as usize;
    let mut out = Vec::with_capacity(seeds.len());
    for block in seeds.chunks(chunk) {
        out.extend(run_chunk(&gpu, &pipeline, &lay, plan, block)?);
    }
    Ok(out)
}

fn run_chunk(
    gpu: &Gpu,
    pipeline: &wgpu::ComputePipeline,
    lay: &Layout,
    plan: &Plan,
    seeds: &[SeedPlan],
) -> Result<Vec<SlotSums>, BatchError> {
    let dev = &gpu.device;
    let scopes = error_scopes(dev);
    let mut sf = vec![0.0; seeds.len() * lay.seed_stride];
    let mut su = vec![0_u32; seeds.len() * 4];
    for (i, sp) in seeds.iter().enumerate() {
        let base = i * lay.seed_stride;
        sf[base] = sp.tone_bound_v;
        for (t, tone) in sp.tones.iter().take(lay.max_tones).enumerate() {
            let o = base + 1 + t * TONE_STRIDE;
            sf[o] = tone.amplitude_v;
            sf[o + 1..o + 3].copy_from_slice(&tone.start);
            sf[o + 3..o + 5].copy_from_slice(&tone.per_tick);
            sf[o + 5..o + 7].copy_from_slice(&tone.per_period);
            sf[o + 7..o + 11].copy_from_slice(&tone.response);
        }
        let key = seed_key(sp.base_seed, sp.seed_index);
        su[4 * i..4 * i + 4].copy_from_slice(&[key[0], key[1], sp.tones.len() as u32, 0]);
    }
    let storage = |label: &str, contents: &[u8]| {
        dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage: wgpu::BufferUsages::STORAGE,
        })
    };
    let plan_buf = storage("plan", &bytes_f64(&lay.data));
    let seed_buf = storage("seeds", &bytes_f64(&sf));
    let key_buf = storage(
        "keys",
        &su.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<_>>(),
    );
    let node_buf = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("nodes"),
        size: (seeds.len() * lay.node_cap * NODE_STRIDE * 8) as u64,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let out_bytes = (seeds.len() * lay.out_stride * 8) as u64;
    let out_buf = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("outs"),
        size: out_bytes,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let read_buf = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: out_bytes,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let count: Vec<u8> = [seeds.len() as u32, 0, 0, 0]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let count_buf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("batch"),
        contents: &count,
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let bufs = [
        &plan_buf, &seed_buf, &key_buf, &node_buf, &out_buf, &count_buf,
    ];
    let entries: Vec<wgpu::BindGroupEntry<'_>> = bufs
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("twin batch"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    });
    let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups((seeds.len() as u32).div_ceil(WORKGROUP), 1, 1);
    }
    enc.copy_buffer_to_buffer(&out_buf, 0, &read_buf, 0, out_bytes);
    gpu.queue.submit([enc.finish()]);
    pop_scopes(scopes, "running the kernel")?;
    let slice = read_buf.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    dev.poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| BatchError::Gpu(format!("poll: {e}")))?;
    rx.recv()
        .map_err(|e| BatchError::Gpu(format!("readback: {e}")))?
        .map_err(|e| BatchError::Gpu(format!("readback: {e}")))?;
    let view = slice
        .get_mapped_range()
        .map_err(|e| BatchError::Gpu(format!("readback: {e}")))?;
    let vals: Vec<f64> = view
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect();
    drop(view);
    read_buf.unmap();
    seeds
        .iter()
        .enumerate()
        .map(|(i, sp)| {
            sums(
                plan,
                sp,
                &vals[i * lay.out_stride..(i + 1) * lay.out_stride],
            )
        })
        .collect()
}

/// One seed's slot sums from its output row, or its error.
fn sums(plan: &Plan, sp: &SeedPlan, row: &[f64]) -> Result<SlotSums, BatchError> {
    let slots = plan.slots();
    let (status, tick) = (row[4 * slots + 2] as usize, row[4 * slots + 3] as u64);
    let seed = sp.seed_index;
    match status {
        0 => {}
        1 => {
            return Err(BatchError::Diverged {
                seed,
                tick,
                limit_rad: plan.limit_rad,
            });
        }
        6 => {
            return Err(BatchError::TooManyCrossings {
                seed,
                max: MAX_OCCURRENCES,
            });
        }
        s => {
            return Err(BatchError::Numerical {
                seed,
                tick,
                what: ERRORS.get(s - 1).map_or("unknown kernel status", |e| e.1),
            });
        }
    }
    if row[4 * slots + 1] == 0.0 {
        // Every lane tracks at least one kept period: an empty row is a
        // kernel that did not run, never a result.
        return Err(BatchError::Gpu(format!(
            "seed {seed}: the kernel wrote no results (a driver problem?)"
        )));
    }
    let col = |f: usize| (0..slots).map(|i| row[4 * i + f]).collect::<Vec<f64>>();
    Ok(SlotSums {
        filter_error: col(0),
        smoother_error: col(1),
        rate: col(2),
        count: col(3).into_iter().map(|c| c as u32).collect(),
        tracking_sum_sq: row[4 * slots],
        tracking_n: row[4 * slots + 1] as u64,
    })
}
