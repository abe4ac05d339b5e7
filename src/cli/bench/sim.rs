//! `avmfss bench sim`: the cost of a time step, with an ablation over the
//! effects so that the price of each one (and the absence of a price for an
//! absent one) is measured, not asserted.

use std::fmt;
use std::time::Instant;

use crate::job::JobSpec;
use crate::sim::forces::{elastic_forces, ForceScratch, Topology};
use crate::sim::observe::Sampler;
use crate::sim::{initial_mesh, Dynamics, JobStreams, SimError, Simulation};

/// Repeats per measurement; the median is reported (the machines are shared).
const REPEATS: usize = 5;
/// Steps of dynamics before timing starts, so T1s and shapes are typical.
const WARMUP_STEPS: u64 = 500;

/// An effect of the dynamics that a benchmark can switch on or off.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Effect {
    Propulsion,
    Rotation,
    Thermal,
    Tension,
    T1,
}

impl Effect {
    pub const ALL: [Effect; 5] = [
        Effect::Propulsion,
        Effect::Rotation,
        Effect::Thermal,
        Effect::Tension,
        Effect::T1,
    ];

    /// Its name in `--effects`.
    pub fn name(self) -> &'static str {
        match self {
            Effect::Propulsion => "propulsion",
            Effect::Rotation => "rotation",
            Effect::Thermal => "thermal",
            Effect::Tension => "tension",
            Effect::T1 => "t1",
        }
    }
}

/// The effects a benchmark switches on, by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EffectSelection {
    pub propulsion: bool,
    pub rotation: bool,
    pub thermal: bool,
    pub tension: bool,
    pub t1: bool,
}

impl EffectSelection {
    pub const NAMES: &'static str = "propulsion, rotation, thermal, tension, t1 (or all, none)";

    /// Whether `effect` is on.
    pub fn has(&self, effect: Effect) -> bool {
        match effect {
            Effect::Propulsion => self.propulsion,
            Effect::Rotation => self.rotation,
            Effect::Thermal => self.thermal,
            Effect::Tension => self.tension,
            Effect::T1 => self.t1,
        }
    }

    fn switch_on(&mut self, effect: Effect) {
        match effect {
            Effect::Propulsion => self.propulsion = true,
            Effect::Rotation => self.rotation = true,
            Effect::Thermal => self.thermal = true,
            Effect::Tension => self.tension = true,
            Effect::T1 => self.t1 = true,
        }
    }

    /// Parses a comma-separated list such as `propulsion,rotation,t1`.
    pub fn parse(list: &str) -> Result<Self, String> {
        let mut e = EffectSelection {
            propulsion: false,
            rotation: false,
            thermal: false,
            tension: false,
            t1: false,
        };
        for name in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            match name {
                "all" => Effect::ALL.into_iter().for_each(|x| e.switch_on(x)),
                "none" => {}
                _ => match Effect::ALL.into_iter().find(|x| x.name() == name) {
                    Some(x) => e.switch_on(x),
                    None => return Err(format!("unknown effect '{name}'; use {}", Self::NAMES)),
                },
            }
        }
        if e.rotation && !e.propulsion {
            return Err("effect 'rotation' turns polarities, so it needs 'propulsion' too".into());
        }
        Ok(e)
    }
}

/// What to benchmark.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    pub n_cells: usize,
    pub steps: u64,
    pub p0: f64,
    pub seed: u64,
    /// The dynamics with every selected effect at its strength.
    pub dynamics: Dynamics,
    pub effects: EffectSelection,
}

/// One line of the report: a configuration and its median cost.
#[derive(Clone, Debug)]
pub struct Timing {
    pub label: String,
    pub ns_per_vertex_step: f64,
    /// T1s in the timed steps (changing an effect changes the dynamics, and
    /// a step with a T1 computes the forces twice), when steps were run.
    pub t1_count: Option<u64>,
}

#[derive(Clone, Debug)]
pub struct BenchReport {
    pub config: BenchConfig,
    pub full: Timing,
    /// With several threads: the full step on one, timed in turn with it.
    pub one_thread: Option<Timing>,
    /// The full step with one effect removed, per selected effect, and
    /// with a job's default sampling added.
    pub ablation: Vec<Timing>,
    /// Parts of the step timed alone on the same state.
    pub parts: Vec<Timing>,
}

impl BenchConfig {
    /// The dynamics with `effect` switched off.
    fn without(&self, effect: Effect) -> Dynamics {
        let mut d = self.dynamics;
        match effect {
            Effect::Propulsion => {
                d.v0 = 0.0;
                d.rotational_diffusion = 0.0
            }
            Effect::Rotation => d.rotational_diffusion = 0.0,
            Effect::Thermal => d.temperature = 0.0,
            Effect::Tension => d.elasticity.line_tension = 0.0,
            Effect::T1 => d.t1.threshold = 0.0,
        }
        d
    }
}

pub fn bench_sim(config: &BenchConfig) -> Result<BenchReport, SimError> {
    let bench = Bench::warmed_up(config)?;
    let (full, one_thread) = bench.full_step()?;
    let mut ablation = bench.without_each_effect()?;
    ablation.extend(bench.with_sampling()?);
    let parts = bench.parts()?;
    Ok(BenchReport {
        config: config.clone(),
        full,
        one_thread,
        ablation,
        parts,
    })
}

/// The warmed-up state every timing starts from, and the steps of each
/// repeat.
struct Bench<'a> {
    config: &'a BenchConfig,
    warm: Simulation,
    /// Each repeat runs its share of the steps; costs are per vertex and
    /// step.
    per_repeat: u64,
    vertex_steps_per_repeat: f64,
}

impl<'a> Bench<'a> {
    fn warmed_up(config: &'a BenchConfig) -> Result<Bench<'a>, SimError> {
        let mut streams = JobStreams::from_seed(config.seed);
        let mesh = initial_mesh(config.n_cells, config.p0, &mut streams)?;
        let mut warm = Simulation::new(mesh, config.dynamics, streams.noise)?;
        warm.run_steps(WARMUP_STEPS)?;
        let per_repeat = config.steps.div_ceil(REPEATS as u64).max(1);
        let vertex_steps_per_repeat = (warm.mesh().vertex_count() as u64 * per_repeat) as f64;
        Ok(Bench {
            config,
            warm,
            per_repeat,
            vertex_steps_per_repeat,
        })
    }

    fn per_vertex_step(&self, seconds: f64) -> f64 {
        seconds * 1e9 / self.vertex_steps_per_repeat
    }

    /// The median seconds of a repeat's steps with `dynamics`, and the T1s
    /// of the last repeat.
    fn time_steps(&self, dynamics: Dynamics) -> Result<(f64, u64), SimError> {
        let mut sim = self.warm.clone();
        sim.set_dynamics(dynamics)?;
        let t1_before = sim.t1_count;
        let seconds = median_seconds(|| sim.run_steps(self.per_repeat))?;
        Ok((seconds, sim.t1_count - t1_before))
    }

    /// The full step, and with several threads the full step on one.
    fn full_step(&self) -> Result<(Timing, Option<Timing>), SimError> {
        let (config, per_repeat) = (self.config, self.per_repeat);
        let threads = config.dynamics.threads;
        if threads > 1 {
            // The same steps on one thread and on the team, repeats taken in
            // turn, so that a slow spell of the machine hits both alike.
            let (mut team, mut solo) = (self.warm.clone(), self.warm.clone());
            let mut one = config.dynamics;
            one.threads = 1;
            solo.set_dynamics(one)?;
            let t1_before = team.t1_count;
            let (team_seconds, solo_seconds) = median_seconds_in_turn(
                || team.run_steps(per_repeat),
                || solo.run_steps(per_repeat),
            )?;
            let full = Timing {
                label: format!("full step, {threads} threads"),
                ns_per_vertex_step: self.per_vertex_step(team_seconds),
                t1_count: Some(team.t1_count - t1_before),
            };
            let one = Timing {
                label: "full step, one thread (in turn with the above)".into(),
                ns_per_vertex_step: self.per_vertex_step(solo_seconds),
                t1_count: Some(solo.t1_count - t1_before),
            };
            Ok((full, Some(one)))
        } else {
            let (seconds, t1_count) = self.time_steps(config.dynamics)?;
            let full = Timing {
                label: "full step".into(),
                ns_per_vertex_step: self.per_vertex_step(seconds),
                t1_count: Some(t1_count),
            };
            Ok((full, None))
        }
    }

    /// The full step without each selected effect in turn.
    fn without_each_effect(&self) -> Result<Vec<Timing>, SimError> {
        let config = self.config;
        let mut ablation = Vec::new();
        for effect in Effect::ALL.into_iter().filter(|&x| config.effects.has(x)) {
            let (seconds, t1s) = self.time_steps(config.without(effect))?;
            ablation.push(Timing {
                label: format!("without {}", effect.name()),
                ns_per_vertex_step: self.per_vertex_step(seconds),
                t1_count: Some(t1s),
            });
        }
        Ok(ablation)
    }

    /// The full step with a job's default sampling (every dt_sample): all
    /// observables, then each alone, so what each costs is measured.
    fn with_sampling(&self) -> Result<Vec<Timing>, SimError> {
        let (config, warm) = (self.config, &self.warm);
        let all = JobSpec::new(config.n_cells, config.dynamics.v0, config.p0, config.seed)
            .sampling_plan();
        let only = |fs: bool, msd: bool, shape: bool| crate::sim::observe::SamplingPlan {
            fs,
            msd,
            shape,
            ..all.clone()
        };
        let mut timings = Vec::new();
        for (label, plan) in [
            ("Fs, MSD, shape index", all.clone()),
            ("Fs only", only(true, false, false)),
            ("MSD only", only(false, true, false)),
            ("shape index only", only(false, false, true)),
        ] {
            let mut sim = warm.clone();
            let mut sampler = Sampler::new(plan.clone(), &mut sim)?;
            let samples_per_repeat = self.per_repeat.div_ceil(plan.steps_per_sample).max(1);
            let seconds = median_seconds(|| {
                for _ in 0..samples_per_repeat {
                    sim.run_steps(plan.steps_per_sample)?;
                    sampler.sample(&mut sim)?;
                }
                Ok::<_, SimError>(())
            })?;
            timings.push(Timing {
                label: format!(
                    "with sampling ({label}) every {} steps",
                    plan.steps_per_sample
                ),
                ns_per_vertex_step: seconds * 1e9
                    / (warm.mesh().vertex_count() as f64
                        * (samples_per_repeat * plan.steps_per_sample) as f64),
                t1_count: None,
            });
        }
        Ok(timings)
    }

    /// Parts alone, each called once per step on the warmed-up state.
    fn parts(&self) -> Result<Vec<Timing>, SimError> {
        let (config, warm) = (self.config, &self.warm);
        let mut parts = Vec::new();
        let mut forces = vec![[0.0; 2]; warm.mesh().vertex_count()];
        let mut scratch = ForceScratch::default();
        let targets = config
            .dynamics
            .elasticity
            .effective_target_perimeters(warm.mesh());
        let kernel = median_seconds(|| {
            for _ in 0..self.per_repeat {
                elastic_forces(
                    warm.mesh(),
                    &config.dynamics.elasticity,
                    &targets,
                    &mut forces,
                    &mut scratch,
                )?;
            }
            Ok::<_, SimError>(())
        })?;
        parts.push(Timing {
            label: "elastic force kernel".into(),
            ns_per_vertex_step: self.per_vertex_step(kernel),
            t1_count: None,
        });
        let rebuild = median_seconds(|| Topology::of(warm.mesh()).map(|_| ()))?;
        parts.push(Timing {
            label: "topology built (once a run)".into(),
            ns_per_vertex_step: rebuild * 1e9 / warm.mesh().vertex_count() as f64,
            t1_count: None,
        });
        let invariants = median_seconds(|| warm.mesh().check_invariants(0.0, 0).map(|_| ()))?;
        parts.push(Timing {
            label: format!(
                "invariant check (every {} steps)",
                crate::sim::dynamics::CHECK_INTERVAL
            ),
            ns_per_vertex_step: invariants * 1e9
                / (warm.mesh().vertex_count() as f64 * crate::sim::dynamics::CHECK_INTERVAL as f64),
            t1_count: None,
        });
        Ok(parts)
    }
}

/// The medians over [`REPEATS`] runs each of `a` and `b`, run in turn.
fn median_seconds_in_turn<E>(
    mut a: impl FnMut() -> Result<(), E>,
    mut b: impl FnMut() -> Result<(), E>,
) -> Result<(f64, f64), E> {
    let (mut ta, mut tb) = (Vec::with_capacity(REPEATS), Vec::with_capacity(REPEATS));
    for _ in 0..REPEATS {
        for (f, times) in [
            (&mut a as &mut dyn FnMut() -> Result<(), E>, &mut ta),
            (&mut b, &mut tb),
        ] {
            let start = Instant::now();
            f()?;
            times.push(start.elapsed().as_secs_f64());
        }
    }
    ta.sort_by(f64::total_cmp);
    tb.sort_by(f64::total_cmp);
    Ok((ta[REPEATS / 2], tb[REPEATS / 2]))
}

/// The median over [`REPEATS`] runs of `f`, in seconds.
fn median_seconds<E>(mut f: impl FnMut() -> Result<(), E>) -> Result<f64, E> {
    let mut times = Vec::with_capacity(REPEATS);
    for _ in 0..REPEATS {
        let start = Instant::now();
        f()?;
        times.push(start.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok(times[REPEATS / 2])
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.config;
        let d = &c.dynamics;
        writeln!(
            f,
            "bench sim: N = {} cells, {} vertices, p0 = {}, v0 = {}, D_r = {}, T = {}, line tension = {}, {:?}, dt = {}",
            c.n_cells,
            2 * c.n_cells,
            c.p0,
            d.v0,
            d.rotational_diffusion,
            d.temperature,
            d.elasticity.line_tension,
            d.integrator,
            d.dt
        )?;
        writeln!(
            f,
            "{} steps after {} warm-up steps, median of {} repeats, {}",
            c.steps,
            WARMUP_STEPS,
            REPEATS,
            match d.threads {
                1 => "one thread".to_string(),
                t => format!("{t} threads (the parts alone on one)"),
            }
        )?;
        writeln!(
            f,
            "{:<52} {:>14} {:>8} {:>8}",
            "", "ns/vertex/step", "share", "T1s"
        )?;
        let full = self.full.ns_per_vertex_step;
        let t1s = |t: &Timing| t.t1_count.map(|k| k.to_string()).unwrap_or_default();
        writeln!(
            f,
            "{:<52} {:>14.2} {:>8} {:>8}",
            self.full.label,
            full,
            "",
            t1s(&self.full)
        )?;
        if let Some(one) = &self.one_thread {
            writeln!(
                f,
                "{:<52} {:>14.2} {:>8} {:>8}",
                one.label,
                one.ns_per_vertex_step,
                format!("{:.2}x", one.ns_per_vertex_step / full),
                t1s(one)
            )?;
        }
        for t in &self.ablation {
            writeln!(
                f,
                "{:<52} {:>14.2} {:>7.1}% {:>8}",
                t.label,
                t.ns_per_vertex_step,
                100.0 * (full - t.ns_per_vertex_step) / full,
                t1s(t)
            )?;
        }
        // The parts run on one thread: their shares are of the full step
        // on one thread.
        let one = self
            .one_thread
            .as_ref()
            .map_or(full, |t| t.ns_per_vertex_step);
        writeln!(f, "parts alone (one thread):")?;
        for t in &self.parts {
            writeln!(
                f,
                "  {:<50} {:>14.2} {:>7.1}%",
                t.label,
                t.ns_per_vertex_step,
                100.0 * t.ns_per_vertex_step / one
            )?;
        }
        write!(f, "ns_per_vertex_step: {full:.3}")
    }
}

/// `avmfss bench jobs`: independent jobs one after another on one thread,
/// then on a rayon pool with one thread per core; the speed-up, and whether
/// the results agree bit for bit (they must: a job is single-threaded).
#[derive(Clone, Debug)]
pub struct ParallelReport {
    pub jobs: usize,
    pub threads: usize,
    pub sequential_seconds: f64,
    pub parallel_seconds: f64,
    pub identical: bool,
}

pub fn bench_jobs(specs: &[JobSpec]) -> Result<ParallelReport, crate::job::JobError> {
    use rayon::prelude::*;
    let strip = |r: crate::job::JobResult| r.without_timings();
    let start = Instant::now();
    let sequential: Vec<_> = specs
        .iter()
        .map(|s| crate::job::run_job(s).map(strip))
        .collect::<Result<_, _>>()?;
    let sequential_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let parallel: Vec<_> = specs
        .par_iter()
        .map(|s| crate::job::run_job(s).map(strip))
        .collect::<Result<_, _>>()?;
    let parallel_seconds = start.elapsed().as_secs_f64();
    Ok(ParallelReport {
        jobs: specs.len(),
        threads: rayon::current_num_threads(),
        sequential_seconds,
        parallel_seconds,
        identical: sequential == parallel,
    })
}

impl fmt::Display for ParallelReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} jobs: {:.2} s on 1 thread, {:.2} s on {} threads",
            self.jobs, self.sequential_seconds, self.parallel_seconds, self.threads
        )?;
        writeln!(f, "results identical: {}", self.identical)?;
        write!(
            f,
            "speedup: {:.2}",
            self.sequential_seconds / self.parallel_seconds
        )
    }
}
