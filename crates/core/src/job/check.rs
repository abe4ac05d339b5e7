//! The checks a result passes before the store accepts it, from the local
//! pool and from pilots alike. A result of an older or buggy worker that is
//! short of an entry, or carries a NaN, would otherwise poison every table
//! built from it; each check names the field that is wrong.

use super::identity::job_hash;
use super::run::{lag_time, sample_count, snapshot_candidates, snapshot_lag};
use crate::sim::SIM_VERSION;

use super::{FieldError, JobResult, Observable};

/// The smallest shape index of any polygon is the circle's, `2 sqrt(pi)`.
const MIN_SHAPE_INDEX: f64 = 3.544_907_701_811_032;

/// Rounding room for sums of many terms of order 1.
const SLACK: f64 = 1e-9;

/// The smallest value of the Bessel function `J0`, the lower bound of `Fs~`.
const J0_MIN: f64 = -0.402_759_395_702_553;

fn bad(field: &str, message: impl Into<String>) -> FieldError {
    FieldError::new(field, message)
}

fn finite_non_negative(field: &str, x: f64) -> Result<(), FieldError> {
    if x.is_finite() && x >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("must be finite and >= 0, got {x}")))
    }
}

impl JobResult {
    /// What the job cost a core: its CPU seconds, or its wall seconds in a
    /// result of a release that did not measure CPU time.
    pub fn core_seconds(&self) -> f64 {
        if self.cpu_seconds > 0.0 {
            self.cpu_seconds
        } else {
            self.wall_seconds
        }
    }

    /// The result with its timings zeroed: what two runs of one spec
    /// share, bit for bit.
    pub fn without_timings(mut self) -> JobResult {
        self.wall_seconds = 0.0;
        self.cpu_seconds = 0.0;
        self
    }

    /// Checks that this is a whole, finite, self-consistent result of the
    /// job with identity `hash`; the first problem found is returned.
    pub fn check(&self, hash: &str) -> Result<(), FieldError> {
        if self.sim_version != SIM_VERSION {
            return Err(bad(
                "sim_version",
                format!(
                    "made by simulator '{}', this server runs '{SIM_VERSION}'; update the worker",
                    self.sim_version
                ),
            ));
        }
        if job_hash(&self.spec) != hash {
            return Err(bad(
                "spec",
                "the result is not of this job (its spec hashes differently)",
            ));
        }
        self.check_contents()
    }

    /// The checks of [`JobResult::check`] but its identity: a whole, finite,
    /// self-consistent result of its own spec. Stored results (perhaps of
    /// an earlier simulator version) are read with this.
    pub fn check_contents(&self) -> Result<(), FieldError> {
        let spec = &self.spec;
        spec.validate()
            .map_err(|e| bad(&format!("spec.{}", e.field), e.message))?;
        if self.n_alpha != spec.n / 2 {
            return Err(bad(
                "n_alpha",
                format!("must be N / 2 = {}, got {}", spec.n / 2, self.n_alpha),
            ));
        }
        let steps = (spec.run.t_equil / spec.run.dt).round() as u64
            + (spec.run.t_run / spec.run.dt).round() as u64;
        if self.steps != steps {
            return Err(bad(
                "steps",
                format!(
                    "the spec makes {steps} steps, the result says {}",
                    self.steps
                ),
            ));
        }
        finite_non_negative("wall_seconds", self.wall_seconds)?;
        finite_non_negative("cpu_seconds", self.cpu_seconds)?;
        finite_non_negative("area_sum_rel_error_max", self.area_sum_rel_error_max)?;
        if self.rescued_steps > self.steps
            || (self.rescued_steps > 0) != (self.substeps_max > 0)
            || self.substeps_max > crate::sim::dynamics::MAX_SUBSTEPS
        {
            return Err(bad(
                "rescued_steps",
                format!(
                    "{} steps in substeps (at most {} each) do not fit a run of {steps} steps",
                    self.rescued_steps, self.substeps_max
                ),
            ));
        }
        let wants = |o: Observable| spec.observables.contains(&o);
        match (wants(Observable::ShapeIndex), self.mean_shape_index) {
            (true, Some(p)) if p.is_finite() && p >= MIN_SHAPE_INDEX * (1.0 - SLACK) => {}
            (true, Some(p)) => {
                return Err(bad(
                    "mean_shape_index",
                    format!("must be finite and at least 2 sqrt(pi), got {p}"),
                ))
            }
            (true, None) => return Err(bad("mean_shape_index", "asked for but missing")),
            (false, Some(_)) => return Err(bad("mean_shape_index", "present but not asked for")),
            (false, None) => {}
        }
        self.check_snapshot()?;
        self.check_structure()?;
        self.check_lags(wants(Observable::Fs), wants(Observable::Msd))?;
        self.check_snapshot_lag()
    }

    /// The snapshot's lag is the one its spec implies: the lag asked for,
    /// or the job's own tau from the result's own sums (checked above), or
    /// the longest lag.
    fn check_snapshot_lag(&self) -> Result<(), FieldError> {
        let Some(snapshot) = &self.snapshot else {
            return Ok(());
        };
        let spec = &self.spec;
        let candidates = snapshot_candidates(spec, sample_count(spec));
        let expected = snapshot_lag(spec, &candidates, &self.n, &self.sum_fs)
            .map(|k| lag_time(k, spec.observe.dt_sample));
        match expected {
            Some(lag) if (snapshot.lag - lag).abs() <= 1e-9 * lag.max(1.0) => Ok(()),
            Some(lag) => Err(bad(
                "snapshot.lag",
                format!(
                    "the spec and the result's Fs imply a lag of {lag}, the snapshot says {}",
                    snapshot.lag
                ),
            )),
            None => Err(bad("snapshot.lag", "the spec implies no snapshot lag")),
        }
    }

    /// S(k) iff asked for: shells of rising k within the measured range,
    /// one sum of each kind a shell, finite and non-negative, and at least
    /// one snapshot.
    fn check_structure(&self) -> Result<(), FieldError> {
        let s = match (&self.structure, self.spec.observe.structure_factor) {
            (None, false) => return Ok(()),
            (None, true) => return Err(bad("structure", "asked for but missing")),
            (Some(_), false) => return Err(bad("structure", "present but not asked for")),
            (Some(s), true) => s,
        };
        let rising = s.k.windows(2).all(|w| w[0] < w[1]);
        let in_range =
            s.k.iter()
                .all(|&k| k.is_finite() && k > 0.0 && k <= crate::sim::structure::K_MAX);
        if s.k.is_empty() || !rising || !in_range {
            return Err(bad(
                "structure.k",
                format!(
                    "must be shells of rising |k| in (0, {}]",
                    crate::sim::structure::K_MAX
                ),
            ));
        }
        for (name, sums) in [
            ("structure.sum_all", &s.sum_all),
            ("structure.sum_alpha", &s.sum_alpha),
        ] {
            if sums.len() != s.k.len() {
                return Err(bad(
                    name,
                    format!(
                        "must hold one value a shell ({}), holds {}",
                        s.k.len(),
                        sums.len()
                    ),
                ));
            }
            if let Some(x) = sums.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
                return Err(bad(name, format!("must be finite and >= 0, got {x}")));
            }
        }
        if s.samples == 0 {
            return Err(bad("structure.samples", "must be at least 1"));
        }
        Ok(())
    }

    /// A snapshot iff asked for: one cell per cell, finite polygons of three
    /// vertices or more, shape indices at least that of a circle,
    /// displacements finite and non-negative.
    fn check_snapshot(&self) -> Result<(), FieldError> {
        let spec = &self.spec;
        let snapshot = match (&self.snapshot, spec.observe.snapshot) {
            (None, false) => return Ok(()),
            (None, true) => return Err(bad("snapshot", "asked for but missing")),
            (Some(_), false) => return Err(bad("snapshot", "present but not asked for")),
            (Some(s), true) => s,
        };
        if snapshot.cells.len() != spec.n {
            return Err(bad(
                "snapshot.cells",
                format!(
                    "must hold N = {} cells, holds {}",
                    spec.n,
                    snapshot.cells.len()
                ),
            ));
        }
        let side = (spec.n as f64).sqrt();
        if (snapshot.box_length - side).abs() > 1e-9 * side {
            return Err(bad(
                "snapshot.box_length",
                format!("must be sqrt(N) = {side}"),
            ));
        }
        if !(snapshot.lag > 0.0 && snapshot.lag <= spec.run.t_run * (1.0 + SLACK)) {
            return Err(bad("snapshot.lag", "must lie in (0, t_run]"));
        }
        for (c, cell) in snapshot.cells.iter().enumerate() {
            let ok = cell.polygon.len() >= 3
                && cell.polygon.iter().flatten().all(|x| x.is_finite())
                && cell.shape_index.is_finite()
                && cell.shape_index >= MIN_SHAPE_INDEX * (1.0 - SLACK)
                && cell.displacement.is_some_and(|d| d.is_finite() && d >= 0.0);
            if !ok {
                return Err(bad(
                    &format!("snapshot.cells[{c}]"),
                    "needs a finite polygon of 3 vertices or more, a shape index of at least 2 sqrt(pi) and a finite displacement",
                ));
            }
        }
        Ok(())
    }

    fn check_lags(&self, fs: bool, msd: bool) -> Result<(), FieldError> {
        let spec = &self.spec;
        let expected: Vec<f64> = if fs || msd {
            spec.sampling_plan()
                .lags
                .iter()
                .map(|&l| l as f64 * spec.observe.dt_sample)
                .collect()
        } else {
            Vec::new()
        };
        if self.lags.len() != expected.len() {
            return Err(bad(
                "lags",
                format!(
                    "the spec has {} lags, the result {}",
                    expected.len(),
                    self.lags.len()
                ),
            ));
        }
        for (i, (&got, &want)) in self.lags.iter().zip(&expected).enumerate() {
            if (got - want).abs() > SLACK * want.max(1.0) {
                return Err(bad(
                    &format!("lags[{i}]"),
                    format!("the spec's lag {i} is {want}, the result has {got}"),
                ));
            }
        }
        // The origins compared at each lag follow from the spec alone: an
        // origin opens every `samples_per_origin` samples of the `S` taken
        // after the first, and lag `l` compares those at most `S - l` in.
        let plan = spec.sampling_plan();
        let samples = (spec.run.t_run / spec.run.dt).round() as u64 / plan.steps_per_sample;
        let counts: Vec<u64> = plan
            .lags
            .iter()
            .map(|&l| {
                samples
                    .checked_sub(l)
                    .map_or(0, |room| room / plan.samples_per_origin + 1)
            })
            .collect();
        let len = self.lags.len();
        let arrays: [(&str, usize, bool); 4] = [
            ("n", self.n.len(), fs || msd),
            ("sum_fs", self.sum_fs.len(), fs),
            ("sum_fs2", self.sum_fs2.len(), fs),
            ("sum_msd", self.sum_msd.len(), msd),
        ];
        for (field, got, wanted) in arrays {
            let want = if wanted { len } else { 0 };
            if got != want {
                return Err(bad(
                    field,
                    format!("must have {want} entries (one per lag), has {got}"),
                ));
            }
        }
        for (i, (&n, &want)) in self.n.iter().zip(&counts).enumerate() {
            if n != want {
                return Err(bad(
                    &format!("n[{i}]"),
                    format!("the spec compares {want} origins at lag {i}, the result says {n}"),
                ));
            }
            let count = n as f64;
            let room = SLACK * count.max(1.0);
            if fs {
                let (s, s2) = (self.sum_fs[i], self.sum_fs2[i]);
                if !(s.is_finite() && s >= J0_MIN * count - room && s <= count + room) {
                    return Err(bad(
                        &format!("sum_fs[{i}]"),
                        format!("must lie in [{J0_MIN} n, n] for n = {n} origins, got {s}"),
                    ));
                }
                if !(s2.is_finite() && s2 >= -room && s2 <= count + room) {
                    return Err(bad(
                        &format!("sum_fs2[{i}]"),
                        format!("must lie in [0, n] for n = {n} origins, got {s2}"),
                    ));
                }
                // Cauchy–Schwarz: (sum Fs)^2 <= n sum Fs^2.
                if s * s > count * s2 * (1.0 + 1e-9) + room {
                    return Err(bad(
                        &format!("sum_fs2[{i}]"),
                        format!("{s2} is below sum_fs^2 / n = {}", s * s / count),
                    ));
                }
            }
            if msd {
                finite_non_negative(&format!("sum_msd[{i}]"), self.sum_msd[i])?;
            }
        }
        if fs {
            // At lag 0 nothing has moved: every Fs~ is 1.
            let (n0, s0) = (self.n[0] as f64, self.sum_fs[0]);
            if (s0 - n0).abs() > SLACK * n0 {
                return Err(bad(
                    "sum_fs[0]",
                    format!("Fs is 1 at lag 0, so the sum must be n = {n0}, got {s0}"),
                ));
            }
        }
        Ok(())
    }
}
