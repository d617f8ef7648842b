//! One seed's batched run (docs/design.md, "Batched engine"): the modal
//! plant stepped one slow period at a time on its exact solution, the ideal
//! thresholds found by an exact per-tick search only in periods whose path
//! can reach a level, the 2-state filter with its threshold steps, the RTS
//! smoother over the kept cycles and the per-phase metrics.
//!
//! # The period step
//! `x(k+N) = Φ_N x(k) + Γ_N u + Σ_tones a Im(z_k G) + L ν_k`: the input
//! held over the period, each tone's per-tick ZOH response through its
//! phasor `z_k = e^{i(ω k T_t + φ)}` (`plan::BatchTone`), the white input noise
//! of the period drawn at once from its exact covariance `Q_d(N T_t)`.
//!
//! # The crossing search
//! The angle's path over a period deviates from its chord by at most
//! `|θ̈|max T_s²/8`; a period is searched tick by tick (the detector's test
//! of `twin run`, eq. 6: rising `θ(j−1) ≤ y < θ(j)`, falling `θ(j−1) > y ≥
//! θ(j)`) when a level lies within twice that bound of the chord's range.
//! Inside a searched period the path is the exact per-tick ZOH solution plus
//! the noise's conditional mean given its end value (`B_j n`).

use twin_estimation::ThresholdUpdate;

use crate::sim::batch::error::BatchError;
use crate::sim::batch::kalman::{Est, gated, predict, smoother_gain, update};
use crate::sim::batch::plan::{BatchControl, MAX_OCCURRENCES, Plan, SeedPlan, mat_vec};

/// Where a seed's noise comes from.
pub trait Noise {
    /// Two standard normals for the plant's input noise over period `m`.
    fn plant(&mut self, m: u64) -> [f64; 2];
    /// One standard normal for the analog sample at the end of period `m`.
    fn analog(&mut self, m: u64) -> f64;
}

/// The engine's own noise: Philox streams of the seed's key.
#[derive(Debug, Clone, Copy)]
pub struct PhiloxNoise {
    /// [`super::philox::seed_key`].
    pub key: [u32; 2],
}

impl Noise for PhiloxNoise {
    #[inline]
    fn plant(&mut self, m: u64) -> [f64; 2] {
        crate::sim::batch::philox::normal_pair(self.key, crate::sim::batch::philox::STREAM_PLANT, m)
    }
    #[inline]
    fn analog(&mut self, m: u64) -> f64 {
        crate::sim::batch::philox::normal_pair(
            self.key,
            crate::sim::batch::philox::STREAM_ANALOG,
            m,
        )[0]
    }
}

/// Per-phase sums of one run, in metric slots ([`Plan::slots`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SlotSums {
    /// `Σ (θ̂̇_filter − θ̇)` per slot.
    pub filter_error: Vec<f64>,
    /// `Σ (θ̂̇_smoother − θ̇)` per slot.
    pub smoother_error: Vec<f64>,
    /// `Σ θ̇` per slot.
    pub rate: Vec<f64>,
    /// Nodes per slot.
    pub count: Vec<u32>,
    /// `Σ (θ − r)²` over the kept periods' ends, and their number.
    pub tracking_sum_sq: f64,
    /// See `tracking_sum_sq`.
    pub tracking_n: u64,
}

/// A stored node of the kept cycles.
#[derive(Debug, Clone, Copy)]
struct BNode {
    tick: u64,
    /// Ticks since the previous node.
    interval: u32,
    /// −1 a sample, else `2 · sensor + (direction > 0)`.
    kind: i32,
    prior: Est,
    posterior: Est,
    true_rate: f64,
}

/// A detected crossing.
#[derive(Debug, Clone, Copy)]
struct Event {
    tick: u64,
    sensor: u32,
    rising: bool,
    true_rate: f64,
}

/// A seed's run in progress.
struct Lane<'p, N> {
    plan: &'p Plan,
    seed: &'p SeedPlan,
    noise: N,
    x: [f64; 2],
    tick: u64,
    hyst_prev: Option<f64>,
    hyst_sign: f64,
    phasors: Vec<[f64; 2]>,
    /// Scratch for [`Lane::search`]'s per-tick angles.
    scratch_angles: Vec<f64>,
    g: Est,
    nodes: Vec<BNode>,
    events: Vec<Event>,
    first_kept_tick: u64,
    tracking_sum_sq: f64,
    tracking_n: u64,
}

/// Runs one seed: every slow period, then the smoother and the metrics.
///
/// # Errors
/// [`BatchError::Diverged`], [`BatchError::Numerical`] or
/// [`BatchError::TooManyCrossings`] for this seed.
pub fn run_seed<N: Noise>(plan: &Plan, seed: &SeedPlan, noise: N) -> Result<SlotSums, BatchError> {
    let per_cycle = u64::from(plan.ticks_per_sample) * u64::from(plan.samples_per_cycle);
    let mut lane = Lane {
        plan,
        seed,
        noise,
        x: plan.plant_x0,
        tick: 0,
        hyst_prev: None,
        hyst_sign: 0.0,
        phasors: seed.tones.iter().map(|t| t.start).collect(),
        scratch_angles: Vec::with_capacity(plan.ticks_per_sample as usize + 1),
        g: Est {
            x: plan.x0,
            p: [plan.p0[0][0], plan.p0[1][0], plan.p0[1][1]],
        },
        nodes: Vec::with_capacity(
            (plan.cycles - plan.first_kept_cycle) as usize
                * plan.samples_per_cycle as usize
                * (1 + 2 * plan.levels_rad.len()),
        ),
        events: Vec::new(),
        first_kept_tick: u64::from(plan.first_kept_cycle) * per_cycle,
        tracking_sum_sq: 0.0,
        tracking_n: 0,
    };
    for m in 0..u64::from(plan.total_samples) {
        lane.period(m)?;
    }
    lane.finish()
}

impl<N: Noise> Lane<'_, N> {
    fn numerical(&self, tick: u64, what: &'static str) -> BatchError {
        BatchError::Numerical {
            seed: self.seed.seed_index,
            tick,
            what,
        }
    }

    /// The nominal input of period `m` (feedforward or PD on the posterior).
    #[inline]
    fn input_v(&self, k: usize) -> Result<f64, BatchError> {
        let p = self.plan;
        match p.control {
            BatchControl::None => Ok(p.feedforward_v[k]),
            BatchControl::Pd {
                kp_v_per_rad,
                kd_v_s_per_rad,
                feedforward_weight,
            } => {
                let u = feedforward_weight * p.feedforward_v[k]
                    + kp_v_per_rad * (p.reference_rad[k] - self.g.x[0])
                    + kd_v_s_per_rad * (p.reference_rate_rad_s[k] - self.g.x[1]);
                if u.is_finite() {
                    Ok(u)
                } else {
                    Err(self.numerical(self.tick, "PD input"))
                }
            }
        }
    }

    /// Eq. 2: the nominal input plus the offset in the direction of its change.
    #[inline]
    fn hysteresis(&mut self, u: f64) -> f64 {
        if let Some(prev) = self.hyst_prev {
            if u > prev {
                self.hyst_sign = 1.0;
            } else if u < prev {
                self.hyst_sign = -1.0;
            }
        }
        self.hyst_prev = Some(u);
        u + self.hyst_sign * self.plan.hysteresis_v
    }

    /// Slow period `m`.
    fn period(&mut self, m: u64) -> Result<(), BatchError> {
        let p = self.plan;
        let k = (m % u64::from(p.samples_per_cycle)) as usize;
        let u_nom = self.input_v(k)?;
        let u_act = self.hysteresis(u_nom);
        let noise = if p.plant_noise {
            mat_vec(&p.noise_chol, &self.noise.plant(m))
        } else {
            [0.0; 2]
        };
        // Drawn here, next to the plant's, though used at the period's end:
        // the two normals are independent long dependency chains (Philox,
        // then ln and sin/cos polynomials), and adjacent they overlap in the
        // CPU (the same numbers in the same stream order).
        let analog_z = self.noise.analog(m);
        let free = mat_vec(&p.phi_period, &self.x);
        let mut end = [
            free[0] + p.gamma_period[0] * u_act,
            free[1] + p.gamma_period[1] * u_act,
        ];
        for (t, z) in self.seed.tones.iter().zip(&self.phasors) {
            let r = &t.response;
            end[0] += t.amplitude_v * (z[1] * r[0] + z[0] * r[1]);
            end[1] += t.amplitude_v * (z[1] * r[2] + z[0] * r[3]);
        }
        end = [end[0] + noise[0], end[1] + noise[1]];
        self.events.clear();
        if !p.levels_rad.is_empty() && self.may_cross(&end, u_act) {
            self.search(&end, u_act, &noise);
        }
        for (t, z) in self.seed.tones.iter().zip(self.phasors.iter_mut()) {
            *z = rotate(*z, t.per_period);
        }
        self.x = end;
        self.tick += u64::from(p.ticks_per_sample);
        let angle = end[0];
        if !angle.is_finite() || angle.abs() > p.limit_rad {
            return Err(BatchError::Diverged {
                seed: self.seed.seed_index,
                tick: self.tick,
                limit_rad: p.limit_rad,
            });
        }
        let y = p.analog_gain * angle + p.analog_noise_std_rad * analog_z;
        self.filter_period(u_nom, y)?;
        let cycle = self.tick / (u64::from(p.ticks_per_sample) * u64::from(p.samples_per_cycle));
        if cycle >= u64::from(p.first_kept_cycle) && cycle < u64::from(p.cycles) {
            let r = p.reference_rad[((m + 1) % u64::from(p.samples_per_cycle)) as usize];
            self.tracking_sum_sq += (angle - r) * (angle - r);
            self.tracking_n += 1;
        }
        Ok(())
    }

    /// Whether a level lies within twice the chord bound of the period's
    /// angle range.
    #[inline]
    fn may_cross(&self, end: &[f64; 2], u: f64) -> bool {
        let p = self.plan;
        let [w2, zw, gw2] = p.accel;
        let acc = |x: &[f64; 2]| (-w2 * x[0] - zw * x[1] + gw2 * u).abs();
        let amax = acc(&self.x).max(acc(end)) + 2.0 * gw2 * self.seed.tone_bound_v;
        let ts = f64::from(p.ticks_per_sample) * p.tick_s;
        let margin = 0.25 * amax * ts * ts;
        let (lo, hi) = (
            self.x[0].min(end[0]) - margin,
            self.x[0].max(end[0]) + margin,
        );
        p.levels_rad.iter().any(|&l| lo <= l && l <= hi)
    }

    /// The per-tick search of one period from `self.x` to `end`: the angle at
    /// every tick `j < N` in closed form (`Φ₁ʲ x + S_j u + Σ_t a_t Im(z_t
    /// H_j)` plus the bridge noise, [`Plan::tick_phi`],
    /// [`SeedPlan::tick_response`]), independent across ticks, then the
    /// detector's test between consecutive ticks; the rate only at a crossing.
    /// The same path as stepping tick by tick, to rounding.
    fn search(&mut self, end: &[f64; 2], u: f64, noise: &[f64; 2]) {
        let p = self.plan;
        let n = p.ticks_per_sample as usize;
        let tones = &self.seed.tones;
        let stride = n + 1;
        let x = self.x;
        let state = |j: usize, row: usize| -> f64 {
            let f = &p.tick_phi[j][row];
            let b = &p.bridge[j][row];
            let mut v = f[0] * x[0] + f[1] * x[1] + p.tick_gamma[j][row] * u;
            for (t, (tone, z)) in tones.iter().zip(&self.phasors).enumerate() {
                let h = &self.seed.tick_response[t * stride + j];
                let (re, im) = (h[2 * row], h[2 * row + 1]);
                v += tone.amplitude_v * (z[1] * re + z[0] * im);
            }
            v + b[0] * noise[0] + b[1] * noise[1]
        };
        // Tick by tick these are independent: column operations over j.
        let mut angles = std::mem::take(&mut self.scratch_angles);
        let [f0, f1, g, b0, b1] = &p.tick_angle_rows;
        angles.clear();
        angles.extend(f0.iter().zip(f1).zip(g).zip(b0.iter().zip(b1)).map(
            |(((f0, f1), g), (b0, b1))| {
                f0 * x[0] + f1 * x[1] + g * u + b0 * noise[0] + b1 * noise[1]
            },
        ));
        for (t, (tone, z)) in tones.iter().zip(&self.phasors).enumerate() {
            let (re, im) = self.seed.tick_angle_response[2 * t * stride..(2 * t + 2) * stride]
                .split_at(stride);
            let (cs, sn) = (tone.amplitude_v * z[1], tone.amplitude_v * z[0]);
            for ((a, re), im) in angles.iter_mut().zip(re).zip(im) {
                *a += cs * re + sn * im;
            }
        }
        angles[0] = x[0];
        angles[n] = end[0];
        for j in 1..=n {
            let (prev, cur) = (angles[j - 1], angles[j]);
            for (sensor, &level) in p.levels_rad.iter().enumerate() {
                let rising = prev <= level && level < cur;
                let falling = prev > level && level >= cur;
                if rising || falling {
                    let true_rate = if j == n { end[1] } else { state(j, 1) };
                    self.events.push(Event {
                        tick: self.tick + j as u64,
                        sensor: sensor as u32,
                        rising,
                        true_rate,
                    });
                }
            }
        }
        self.scratch_angles = angles;
    }

    /// The filter over the period: its events in time order, then the
    /// analog sample (`ThresholdKalman::step`).
    fn filter_period(&mut self, u: f64, y: f64) -> Result<(), BatchError> {
        let p = self.plan;
        let start = self.tick - u64::from(p.ticks_per_sample);
        let mut cur = start;
        let mut g = self.g;
        if p.update != ThresholdUpdate::None {
            for i in 0..self.events.len() {
                let e = self.events[i];
                let tau = (e.tick - cur) as usize;
                let prior = predict(&g, &p.fa[tau], &p.fb[tau], &p.fq[tau], u);
                let level = p.levels_rad[e.sensor as usize];
                let (c, y, r) = match p.update {
                    ThresholdUpdate::TimingAware => {
                        let speed = p.rate_row[0] * prior.x[0]
                            + p.rate_row[1] * prior.x[1]
                            + p.rate_input * u;
                        let r = speed * speed * p.tick_s * p.tick_s / 12.0;
                        (p.half_row, level + p.half_input * u, r)
                    }
                    _ => ([1.0, 0.0], level, 0.0),
                };
                // The event gate skips the event: no node, no update.
                if gated(&prior, c, y, r, p.event_gate_nis) {
                    continue;
                }
                let post = update(&prior, c, y, r)
                    .ok_or_else(|| self.numerical(e.tick, "threshold update"))?;
                self.store(BNode {
                    tick: e.tick,
                    interval: tau as u32,
                    kind: 2 * e.sensor as i32 + i32::from(e.rising),
                    prior,
                    posterior: post,
                    true_rate: e.true_rate,
                });
                g = post;
                cur = e.tick;
            }
        }
        let tau = (self.tick - cur) as usize;
        let prior = predict(&g, &p.fa[tau], &p.fb[tau], &p.fq[tau], u);
        let post = update(&prior, [1.0, 0.0], y, p.r_analog)
            .ok_or_else(|| self.numerical(self.tick, "analog update (eq. 9)"))?;
        self.store(BNode {
            tick: self.tick,
            interval: tau as u32,
            kind: -1,
            prior,
            posterior: post,
            true_rate: self.x[1],
        });
        self.g = post;
        Ok(())
    }

    #[inline]
    fn store(&mut self, n: BNode) {
        if n.tick >= self.first_kept_tick {
            self.nodes.push(n);
        }
    }

    /// RTS over the stored nodes (eqs. 17–18 corrected; the kept cycles'
    /// smoothed means depend only on later nodes), then the per-phase sums
    /// in node order.
    fn finish(self) -> Result<SlotSums, BatchError> {
        let p = self.plan;
        let nodes = &self.nodes;
        let mut smoothed = vec![0.0; nodes.len()];
        if let Some(last) = nodes.last() {
            let mut xs = last.posterior.x;
            smoothed[nodes.len() - 1] = xs[1];
            for k in (0..nodes.len() - 1).rev() {
                let next = &nodes[k + 1];
                let a = &p.fa[next.interval as usize];
                let j = smoother_gain(&nodes[k].posterior.p, a, &next.prior.p)
                    .ok_or_else(|| self.numerical(nodes[k].tick, "RTS smoother gain"))?;
                let dx = [xs[0] - next.prior.x[0], xs[1] - next.prior.x[1]];
                let post = nodes[k].posterior.x;
                xs = [
                    post[0] + (j[0][0] * dx[0] + j[0][1] * dx[1]),
                    post[1] + (j[1][0] * dx[0] + j[1][1] * dx[1]),
                ];
                smoothed[k] = xs[1];
            }
        }
        let slots = p.slots();
        let mut out = SlotSums {
            filter_error: vec![0.0; slots],
            smoother_error: vec![0.0; slots],
            rate: vec![0.0; slots],
            count: vec![0; slots],
            tracking_sum_sq: self.tracking_sum_sq,
            tracking_n: self.tracking_n,
        };
        let ns = u64::from(p.samples_per_cycle);
        let per_cycle = u64::from(p.ticks_per_sample) * ns;
        let mut seen = vec![(u64::MAX, 0_usize); 2 * p.levels_rad.len()];
        for (node, sm) in nodes.iter().zip(&smoothed) {
            let cycle = node.tick / per_cycle;
            if cycle >= u64::from(p.cycles) {
                continue;
            }
            let slot = if node.kind < 0 {
                ((node.tick / u64::from(p.ticks_per_sample)) % ns) as usize
            } else {
                let o = &mut seen[node.kind as usize];
                *o = if o.0 == cycle {
                    (cycle, o.1 + 1)
                } else {
                    (cycle, 0)
                };
                if o.1 >= MAX_OCCURRENCES {
                    return Err(BatchError::TooManyCrossings {
                        seed: self.seed.seed_index,
                        max: MAX_OCCURRENCES,
                    });
                }
                ns as usize + node.kind as usize * MAX_OCCURRENCES + o.1
            };
            out.filter_error[slot] += node.posterior.x[1] - node.true_rate;
            out.smoother_error[slot] += sm - node.true_rate;
            out.rate[slot] += node.true_rate;
            out.count[slot] += 1;
        }
        Ok(out)
    }
}

/// `z · r` for phasors `(cos, sin)`.
#[inline]
fn rotate(z: [f64; 2], r: [f64; 2]) -> [f64; 2] {
    [z[0] * r[0] - z[1] * r[1], z[1] * r[0] + z[0] * r[1]]
}
