//! One slow period of a one-axis run (docs/design.md, "One slow period, as data
//! flows"): the controller computes the input from the last posterior; the
//! plant advances `N` ticks with it held while the threshold detector (and
//! the capacitive readout, and the gyro) watch every tick; the analog sensor
//! samples at the period's end; the filter takes the period's events in time
//! order, then the analog sample, then the late (capacitive) events.

use crate::model::filter::threshold_event;
use crate::scene::ControlKind;
use crate::sim::run::filter::RunFilter;
use crate::sim::run::output::RunError;
use crate::sim::run::plant::AxisPlant;
use crate::sim::run::setup::OneAxisRun;

impl<P: AxisPlant, F: RunFilter> OneAxisRun<'_, P, F> {
    /// Slow period `m` (`0 ≤ m < total_samples`).
    pub(super) fn step_period(&mut self, m: u64) -> Result<(), RunError> {
        let (d, ns) = (self.ask.d, self.ask.d.samples_per_cycle);
        let k = (m % ns as u64) as usize;
        let (x_hat, v_hat, start_tick) = self.filter.estimate();
        let u_nom = match self.ask.case.control {
            ControlKind::None => d.feedforward_v[k],
            ControlKind::Pd => self
                .pd
                .input_v(
                    d.feedforward_v[k],
                    d.reference_rad[k],
                    d.reference_rate_rad_s[k],
                    x_hat,
                    v_hat,
                )
                .map_err(|e| self.ask.estimation(e))?,
            ControlKind::Ilc => self.ilc.as_ref().map_or(0.0, |c| c.input_v(k)),
        };
        let u_act = self.plant.apply_hysteresis(u_nom);
        self.events.clear();
        self.late.clear();
        for _ in 0..d.ticks_per_sample {
            self.step_tick(u_act, x_hat, v_hat, start_tick)?;
        }
        if self.ask.spec.keep_trace
            && let Some(pose) = self.plant.stage_pose()
        {
            let tick = self.plant.tick();
            self.pose_log.push((tick, pose));
            if m >= self.body_from
                && let Some(b) = self.plant.body_poses()
            {
                self.body_log.push((tick, b));
            }
        }
        let angle = self.plant.angle_rad();
        if self.limit.exceeded(angle) {
            return Err(RunError::Diverged {
                case: self.ask.case.id.clone(),
                seed: self.ask.spec.seed_index,
                tick: self.plant.tick(),
                limit_rad: self.limit.limit_rad,
            });
        }
        let y = self.analog.sample(angle, &mut self.rng.analog);
        let ask = self.ask;
        let est = |e| ask.estimation(e);
        self.filter.step(u_nom, &self.events, y).map_err(est)?;
        for e in &self.late {
            self.filter.late_event(*e).map_err(est)?;
        }
        self.inputs.push(u_nom);
        if let Some(c) = self.ilc.as_mut() {
            let next = (k + 1) % ns;
            if let Some(last) = self.filter.last_prior_angle() {
                c.record(k, d.reference_rad[next], last).map_err(est)?;
            }
            if next == 0 {
                c.end_iteration();
            }
        }
        if self.kept.has_tick(self.plant.tick()) {
            let r = d.reference_rad[((m + 1) % ns as u64) as usize];
            self.tracking.add(angle - r);
        }
        Ok(())
    }

    /// One tick with the actual input `u_act` held; `(x̂, v̂)` is the
    /// estimate at `start_tick`, the period's start (the capacitive peak
    /// detectors' auxiliary angle).
    #[inline]
    fn step_tick(
        &mut self,
        u_act: f64,
        x_hat: f64,
        v_hat: f64,
        start_tick: u64,
    ) -> Result<(), RunError> {
        let tick_s = self.ask.d.tick_s;
        self.plant.advance_tick_with(u_act, &mut self.rng.plant);
        let tick = self.plant.tick();
        self.truth
            .push([self.plant.angle_rad(), self.plant.rate_rad_s()]);
        if P::HAS_POSE
            && self.kept.has_tick(tick)
            && let Some(q) = self.plant.stage_pose()
        {
            let sp = self
                .span
                .get_or_insert([(f64::INFINITY, f64::NEG_INFINITY); 6]);
            for (j, (lo, hi)) in sp.iter_mut().enumerate() {
                let v = if j < 3 { q[j] / self.edge_m } else { q[j] };
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
        }
        self.crossings.clear();
        self.detector
            .observe(tick, self.plant.angle_rad(), &mut self.crossings);
        let keep = self.ask.s.fault.ignored_direction;
        self.events.extend(
            self.crossings
                .iter()
                .map(threshold_event)
                .filter(|e| keep.keeps(e.direction)),
        );
        if let Some(c) = self.cap.as_mut() {
            // The estimator's angle, extrapolated from the period's start.
            let aux = x_hat + v_hat * (tick - start_tick) as f64 * tick_s;
            c.observe(
                tick,
                self.plant.angle_rad(),
                aux,
                &mut self.rng.readout,
                &mut self.rng.faults,
                &mut self.late,
            );
            self.late.retain(|e| keep.keeps(e.direction));
        }
        if let Some(g) = self.gyro.as_mut() {
            g.observe_tick(
                tick,
                tick as f64 * tick_s,
                self.plant.gyro_rates(),
                &mut self.rng.gyro,
                &mut self.gyro_samples,
            )
            .map_err(|e| self.ask.sensor("gyro", e))?;
        }
        Ok(())
    }
}
