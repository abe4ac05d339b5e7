//! The `avmfss` command line: argument parsing and wiring only.
#![forbid(unsafe_code)]

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};

use avmfss::bench::{bench_jobs, bench_sim, BenchConfig, EffectSelection};
use avmfss::campaign::Limits;
use avmfss::job::{run_job, JobSpec};
use avmfss::meshfile::MeshFile;
use avmfss::queue::QueueConfig;
use avmfss::server::{serve, signal, ServeConfig};
use avmfss::sim::forces::{elastic_forces, energy, ForceScratch};
use avmfss::sim::{initial_mesh, Dynamics, Integrator, JobStreams, Simulation, T1Rule};

#[derive(Parser)]
#[command(
    name = "avmfss",
    version,
    about = "Finite-size-scaling campaigns of the active vertex model"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build an initial mesh (periodic Voronoi of random points), optionally
    /// relax it with dynamics, and write it as JSON.
    #[command(allow_negative_numbers = true)]
    Mesh {
        /// Number of cells (even, at least 16).
        #[arg(long = "n")]
        n: usize,
        #[arg(long)]
        seed: u64,
        /// Shape parameter p0.
        #[arg(long, default_value_t = 3.78)]
        p0: f64,
        /// Self-propulsion speed used while relaxing.
        #[arg(long, default_value_t = 0.0)]
        v0: f64,
        /// Time units of dynamics before the mesh is written.
        #[arg(long, default_value_t = 0.0)]
        relax: f64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Run one job and print its result JSON on stdout.
    #[command(allow_negative_numbers = true)]
    Simulate(Box<SimulateArgs>),
    /// Print the energy and the elastic forces -dH/dr of a mesh file.
    Forces {
        #[arg(long)]
        mesh: PathBuf,
    },
    /// Run a campaign file to completion on this machine, with the dashboard.
    Run {
        /// The campaign (TOML), e.g. campaigns/demo.toml.
        campaign: PathBuf,
        #[arg(long, default_value = "avmfss.db")]
        db: PathBuf,
        /// Where tables and figures go [default: out/<campaign name>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Local workers [default: the number of cores].
        #[arg(long)]
        workers: Option<usize>,
        /// The dashboard's address (a free port if it is taken).
        #[arg(long, default_value = "127.0.0.1:8080")]
        addr: String,
    },
    /// A pilot worker: leases jobs from a server over HTTP and runs them.
    Worker {
        /// The server, e.g. http://head-node:8080.
        #[arg(long)]
        server: String,
        #[arg(long, env = "AVMFSS_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// Jobs run at once [default: the number of cores].
        #[arg(long)]
        threads: Option<usize>,
        /// Exit after this many seconds without work.
        #[arg(long, default_value_t = 60.0)]
        max_idle: f64,
        /// Take no job that might not finish within this many seconds.
        #[arg(long, default_value_t = 1e9)]
        max_time: f64,
        /// Where undeliverable results wait to be sent again.
        #[arg(long, default_value = "avmfss-spool")]
        spool: PathBuf,
        /// A unique name [default: host, process id and Slurm job].
        #[arg(long)]
        name: Option<String>,
        /// Seconds to retry delivering a result before spooling it.
        #[arg(long, default_value_t = 300.0)]
        retry_for: f64,
    },
    /// Pilot workers through Slurm.
    Slurm {
        #[command(subcommand)]
        what: SlurmCommand,
    },
    /// Studies of what accuracy costs.
    Study {
        #[command(subcommand)]
        what: StudyCommand,
    },
    /// Collapses and power-law fits of a CSV table.
    Analyze {
        #[command(subcommand)]
        what: AnalyzeCommand,
    },
    /// Run the HTTP service with a local worker pool.
    Serve(ServeArgs),
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Subcommand)]
enum StudyCommand {
    /// The collapse estimator on synthetic data of known answer: bias,
    /// spread and coverage of its error bars.
    Collapse(avmfss::collapse_study::CollapseStudyArgs),
    /// Euler and Heun over a ladder of dt, and error bars against seeds.
    Accuracy {
        #[arg(long = "n", default_value_t = 100)]
        n: usize,
        #[arg(long, default_value_t = 0.4)]
        v0: f64,
        #[arg(long, default_value_t = 3.85)]
        p0: f64,
        #[arg(long, default_value_t = 8)]
        seeds: u64,
        /// Measured time of each run.
        #[arg(long, default_value_t = 300.0)]
        t_run: f64,
        /// Comma-separated time steps.
        #[arg(long, default_value = "0.04,0.02,0.01,0.005,0.0025")]
        dts: String,
        #[arg(long, default_value = "out/accuracy")]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum SlurmCommand {
    /// Write an sbatch script (a job array of pilots) and submit it.
    Submit {
        #[arg(long)]
        server: String,
        /// Pilots (array tasks).
        #[arg(long)]
        workers: usize,
        #[arg(long)]
        partition: Option<String>,
        /// The time limit of each pilot.
        #[arg(long, default_value = "01:00:00")]
        time: String,
        #[arg(long, default_value_t = 1)]
        cpus_per_task: usize,
        /// Where the script, the pilots' logs and spools go.
        #[arg(long)]
        workdir: Option<PathBuf>,
        #[arg(long, env = "AVMFSS_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// Print the script instead of submitting it.
        #[arg(long)]
        dry_run: bool,
    },
    /// The pilots' Slurm states beside the workers the service knows.
    Status {
        #[arg(long)]
        server: String,
    },
}

#[derive(Subcommand)]
enum AnalyzeCommand {
    /// Finite-size-scaling collapse per p0 of rows p0,v0,N,value,error.
    Collapse {
        #[arg(long)]
        input: PathBuf,
        #[arg(long, value_parser = ["chi4_peak", "tau"], default_value = "chi4_peak")]
        quantity: String,
    },
    /// Power law A (v0^2 - vc^2)^p per p0 of rows p0,v0[,N],value,error.
    Fit {
        #[arg(long)]
        input: PathBuf,
        #[arg(long, value_parser = ["tau", "chi4_peak", "xi_d", "d_eff"], default_value = "tau")]
        quantity: String,
    },
}

#[derive(clap::Args)]
struct ServeArgs {
    /// The SQLite database file (created if missing).
    #[arg(long, default_value = "avmfss.db")]
    db: PathBuf,
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: String,
    /// Local workers [default: the number of cores]; 0 for remote workers only.
    #[arg(long)]
    workers: Option<usize>,
    /// Lease length in seconds; a worker silent this long loses its job.
    #[arg(long, default_value_t = 60.0)]
    lease_secs: f64,
    /// Attempts before a job is marked failed.
    #[arg(long, default_value_t = 3)]
    max_attempts: i64,
    /// Most jobs one campaign may expand to.
    #[arg(long, default_value_t = 100_000)]
    max_jobs: usize,
    /// Require 'Authorization: Bearer TOKEN' on every change.
    #[arg(long, env = "AVMFSS_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Most open event streams (GET /api/events); more are answered 503.
    #[arg(long, default_value_t = 64)]
    max_event_streams: usize,
}

/// A job from a file, or from flags named like the spec's fields.
#[derive(clap::Args)]
struct SimulateArgs {
    /// A job spec (JSON); the other flags are then not allowed.
    #[arg(long, conflicts_with_all = ["n", "v0", "p0", "seed"])]
    job: Option<PathBuf>,
    #[arg(long = "n", required_unless_present = "job")]
    n: Option<usize>,
    #[arg(long, required_unless_present = "job")]
    v0: Option<f64>,
    #[arg(long, required_unless_present = "job")]
    p0: Option<f64>,
    #[arg(long, required_unless_present = "job")]
    seed: Option<u64>,
    #[arg(long)]
    dt: Option<f64>,
    #[arg(long, value_enum)]
    integrator: Option<IntegratorArg>,
    #[arg(long)]
    t_equil: Option<f64>,
    #[arg(long)]
    t_run: Option<f64>,
    #[arg(long)]
    lambda_a: Option<f64>,
    #[arg(long)]
    lambda_p: Option<f64>,
    #[arg(long)]
    dr: Option<f64>,
    #[arg(long)]
    t1_threshold: Option<f64>,
    #[arg(long)]
    temperature: Option<f64>,
    #[arg(long)]
    line_tension: Option<f64>,
    #[arg(long)]
    k: Option<f64>,
    /// plain or cage_relative
    #[arg(long)]
    displacement: Option<String>,
    #[arg(long)]
    lags_per_decade: Option<u32>,
    #[arg(long)]
    dt_sample: Option<f64>,
    #[arg(long)]
    t_lag_max: Option<f64>,
    #[arg(long)]
    origin_interval: Option<f64>,
    /// Comma-separated: fs, msd, shape_index (empty: none)
    #[arg(long)]
    observables: Option<String>,
}

impl SimulateArgs {
    /// The spec as JSON, so that flags and files go through one parser.
    fn spec_json(&self) -> Result<serde_json::Value> {
        if let Some(path) = &self.job {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            return serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", path.display()));
        }
        let mut map = serde_json::Map::new();
        let mut put = |key: &str, value: Option<serde_json::Value>| {
            if let Some(v) = value {
                map.insert(key.to_string(), v);
            }
        };
        use serde_json::json;
        put("N", self.n.map(|x| json!(x)));
        put("v0", self.v0.map(|x| json!(x)));
        put("p0", self.p0.map(|x| json!(x)));
        put("seed", self.seed.map(|x| json!(x)));
        put("dt", self.dt.map(|x| json!(x)));
        put(
            "integrator",
            self.integrator.map(|i| json!(Integrator::from(i))),
        );
        put("t_equil", self.t_equil.map(|x| json!(x)));
        put("t_run", self.t_run.map(|x| json!(x)));
        put("lambda_a", self.lambda_a.map(|x| json!(x)));
        put("lambda_p", self.lambda_p.map(|x| json!(x)));
        put("dr", self.dr.map(|x| json!(x)));
        put("t1_threshold", self.t1_threshold.map(|x| json!(x)));
        put("temperature", self.temperature.map(|x| json!(x)));
        put("line_tension", self.line_tension.map(|x| json!(x)));
        put("k", self.k.map(|x| json!(x)));
        put("displacement", self.displacement.as_ref().map(|x| json!(x)));
        put("lags_per_decade", self.lags_per_decade.map(|x| json!(x)));
        put("dt_sample", self.dt_sample.map(|x| json!(x)));
        put("t_lag_max", self.t_lag_max.map(|x| json!(x)));
        put("origin_interval", self.origin_interval.map(|x| json!(x)));
        put(
            "observables",
            self.observables.as_ref().map(|list| {
                json!(list
                    .split(',')
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .collect::<Vec<_>>())
            }),
        );
        Ok(serde_json::Value::Object(map))
    }
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Read latency of the campaign and its tables while every core
    /// simulates and the campaign's analysis refreshes.
    Api(avmfss::bench_api::ApiBenchArgs),
    /// Independent jobs on one thread, then on all cores (rayon).
    Jobs {
        #[arg(long = "n", default_value_t = 256)]
        n: usize,
        #[arg(long, default_value_t = 4)]
        jobs: usize,
        #[arg(long, default_value_t = 0.2)]
        v0: f64,
        #[arg(long, default_value_t = 3.78)]
        p0: f64,
        /// Measured time of each job (after t_equil = 10).
        #[arg(long, default_value_t = 50.0)]
        t_run: f64,
    },
    /// Time the simulation step, with an ablation over the effects.
    #[command(allow_negative_numbers = true)]
    Sim {
        #[arg(long = "n")]
        n: usize,
        #[arg(long)]
        steps: u64,
        #[arg(long, default_value_t = 0.1)]
        v0: f64,
        #[arg(long, default_value_t = 3.78)]
        p0: f64,
        #[arg(long, default_value_t = 0.01)]
        dt: f64,
        #[arg(long, value_enum, default_value_t = IntegratorArg::Euler)]
        integrator: IntegratorArg,
        /// Effects to switch on: propulsion, rotation, thermal, tension, t1,
        /// all or none [default: propulsion,rotation,t1 when v0 > 0, else t1].
        #[arg(long)]
        effects: Option<String>,
        /// Temperature used when 'thermal' is on.
        #[arg(long, default_value_t = 0.01)]
        temperature: f64,
        /// Line tension used when 'tension' is on.
        #[arg(long, default_value_t = 0.1)]
        line_tension: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum IntegratorArg {
    Euler,
    Heun,
}

impl From<IntegratorArg> for Integrator {
    fn from(a: IntegratorArg) -> Self {
        match a {
            IntegratorArg::Euler => Integrator::Euler,
            IntegratorArg::Heun => Integrator::Heun,
        }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // One line that says what to change, not a page of usage.
            let text = e.render().to_string();
            let line = text
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("invalid arguments");
            eprintln!("{line} (see 'avmfss --help')");
            return ExitCode::from(2);
        }
        Err(e) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run {
            campaign,
            db,
            out,
            workers,
            addr,
        } => {
            init_logging("warn");
            let config = avmfss::runner::RunConfig {
                campaign,
                db,
                out,
                workers: workers.unwrap_or_else(cores),
                addr,
            };
            match tokio::runtime::Runtime::new()?.block_on(avmfss::runner::run(config))? {
                avmfss::runner::Outcome::Finished { out, files } => {
                    println!(
                        "wrote {} files to {}: {}",
                        files.len(),
                        out.display(),
                        files.join(", ")
                    );
                }
                avmfss::runner::Outcome::Interrupted => std::process::exit(130),
            }
        }
        Command::Worker {
            server,
            token,
            threads,
            max_idle,
            max_time,
            spool,
            name,
            retry_for,
        } => {
            anyhow::ensure!(
                max_idle.is_finite() && max_idle >= 0.0,
                "--max-idle: must be >= 0"
            );
            anyhow::ensure!(
                max_time.is_finite() && max_time > 0.0,
                "--max-time: must be > 0"
            );
            init_logging("info");
            let config = avmfss::remote::worker::WorkerConfig {
                server,
                token: token.filter(|t| !t.is_empty()),
                threads: threads.unwrap_or_else(cores),
                max_idle: std::time::Duration::from_secs_f64(max_idle),
                max_time: std::time::Duration::from_secs_f64(max_time),
                name: name.unwrap_or_else(avmfss::remote::worker::default_name),
                spool,
                retry_for: std::time::Duration::from_secs_f64(retry_for.max(0.0)),
            };
            let summary = avmfss::remote::worker::run_worker(config)?;
            println!(
                "worker done: {} jobs delivered, {} failed, {} results spooled, {} re-sent",
                summary.jobs_done,
                summary.jobs_failed,
                summary.results_spooled,
                summary.results_resent
            );
        }
        Command::Slurm {
            what:
                SlurmCommand::Submit {
                    server,
                    workers,
                    partition,
                    time,
                    cpus_per_task,
                    workdir,
                    token,
                    dry_run,
                },
        } => {
            use avmfss::remote::slurm;
            let workdir = workdir.unwrap_or_else(slurm::default_workdir);
            std::fs::create_dir_all(&workdir)?;
            let config = slurm::SubmitConfig {
                server,
                workers,
                partition,
                time,
                cpus_per_task,
                binary: std::env::current_exe()?.canonicalize()?,
                workdir: workdir.canonicalize()?,
            };
            if dry_run {
                print!("{}", slurm::script(&config)?);
            } else {
                let (id, path) = slurm::submit(&config, token.as_deref())?;
                println!(
                    "submitted Slurm job {id}: {workers} pilots ({})",
                    path.display()
                );
            }
        }
        Command::Slurm {
            what: SlurmCommand::Status { server },
        } => {
            use avmfss::remote::slurm;
            let pilots = slurm::squeue()?;
            let agent: ureq::Agent = ureq::Agent::config_builder()
                .timeout_global(Some(std::time::Duration::from_secs(30)))
                .build()
                .into();
            let workers: serde_json::Value = agent
                .get(format!("{}/api/workers", server.trim_end_matches('/')))
                .call()
                .context("asking the server for its workers")?
                .body_mut()
                .read_json()?;
            print!("{}", slurm::status_table(&pilots, &workers));
        }
        Command::Study {
            what: StudyCommand::Collapse(args),
        } => avmfss::collapse_study::run(&args)?,
        Command::Study {
            what:
                StudyCommand::Accuracy {
                    n,
                    v0,
                    p0,
                    seeds,
                    t_run,
                    dts,
                    out,
                },
        } => {
            let dts: Vec<f64> = dts
                .split(',')
                .map(|d| d.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .context("--dts: a comma-separated list of numbers")?;
            anyhow::ensure!(
                !dts.is_empty() && seeds >= 2,
                "--dts needs a value and --seeds at least 2"
            );
            let config = avmfss::study::StudyConfig {
                n,
                v0,
                p0,
                seeds,
                t_run,
                dts,
            };
            for dt in &config.dts {
                avmfss::study::spec(&config, 0, Integrator::Euler, *dt)
                    .validate()
                    .map_err(|e| anyhow::anyhow!("dt = {dt}: {e}"))?;
            }
            let study = avmfss::study::accuracy_study(&config);
            std::fs::create_dir_all(&out)?;
            std::fs::write(
                out.join("accuracy.csv"),
                avmfss::report::to_csv(&study.accuracy)?,
            )?;
            std::fs::write(out.join("seeds.csv"), avmfss::report::to_csv(&study.seeds)?)?;
            std::fs::write(
                out.join("accuracy.svg"),
                avmfss::study::cost_plot(&study.accuracy).render(),
            )?;
            println!(
                "reference: {}; N = {n}, v0 = {v0}, p0 = {p0}, {seeds} seeds, t_run = {t_run}",
                study.reference
            );
            println!(
                "{:<6} {:>7} {:>9} {:>22} {:>22} {:>18} {:>7} {:>7}",
                "",
                "dt",
                "s/time",
                "tau: diff (sigma)",
                "chi4: diff (sigma)",
                "Fs: max diff",
                "noise?",
                "stable"
            );
            for r in &study.accuracy {
                println!(
                    "{:<6} {:>7} {:>9.4} {:>22} {:>22} {:>18} {:>7} {:>7}",
                    r.integrator,
                    r.dt,
                    r.seconds_per_time_unit,
                    format!("{:.3} ({:.3})", r.tau_diff, r.tau_sigma),
                    format!("{:.4} ({:.4})", r.chi4_peak_diff, r.chi4_peak_sigma),
                    format!("{:.4} ({:.4})", r.fs_max_diff, r.fs_sigma),
                    if r.within_noise { "yes" } else { "no" },
                    if r.stable { "yes" } else { "no" }
                );
            }
            println!(
                "{:>6} {:>16} {:>18} {:>14} {:>14}",
                "seeds", "tau", "chi4_peak", "h for 1% tau", "h for 1% chi4"
            );
            for s in &study.seeds {
                println!(
                    "{:>6} {:>16} {:>18} {:>14.3} {:>14.3}",
                    s.seeds,
                    format!("{:.3} ± {:.3}", s.tau, s.tau_err),
                    format!("{:.4} ± {:.4}", s.chi4_peak, s.chi4_peak_err),
                    s.core_hours_tau_1pct,
                    s.core_hours_chi4_1pct
                );
            }
            println!(
                "wrote accuracy.csv, seeds.csv, accuracy.svg to {}",
                out.display()
            );
        }
        Command::Analyze { what } => {
            let quantity = |name: &str| {
                avmfss::analysis::p0::Quantity::parse(name).expect("clap checked the name")
            };
            let out = match what {
                AnalyzeCommand::Collapse { input, quantity: q } => {
                    avmfss::offline::collapses(&input, quantity(&q))?
                }
                AnalyzeCommand::Fit { input, quantity: q } => {
                    avmfss::offline::fits(&input, quantity(&q))?
                }
            };
            for w in &out.warnings {
                eprintln!("flag: {w}");
            }
            println!("{}", serde_json::to_string_pretty(&out.json)?);
        }
        Command::Serve(args) => {
            anyhow::ensure!(
                args.lease_secs.is_finite() && args.lease_secs >= 0.5,
                "--lease-secs: must be at least 0.5, got {}",
                args.lease_secs
            );
            anyhow::ensure!(args.max_attempts >= 1, "--max-attempts: must be at least 1");
            init_logging("info");
            let config = ServeConfig {
                db: args.db,
                addr: args.addr,
                workers: args.workers.unwrap_or_else(|| {
                    std::thread::available_parallelism()
                        .map(|n| n.get())
                        .unwrap_or(1)
                }),
                queue: QueueConfig {
                    lease_secs: args.lease_secs,
                    max_attempts: args.max_attempts,
                    ..QueueConfig::default()
                },
                token: args.token.filter(|t| !t.is_empty()),
                limits: Limits {
                    max_jobs: args.max_jobs,
                },
                max_event_streams: args.max_event_streams,
                analysis_hook: None,
            };
            tokio::runtime::Runtime::new()?.block_on(serve(config, signal()))?;
        }
        Command::Mesh {
            n,
            seed,
            p0,
            v0,
            relax,
            out,
        } => {
            anyhow::ensure!(
                relax.is_finite() && relax >= 0.0,
                "--relax: must be >= 0, got {relax}"
            );
            let mut streams = JobStreams::from_seed(seed);
            let mesh = initial_mesh(n, p0, &mut streams)?;
            let dynamics = Dynamics {
                v0,
                ..Dynamics::default()
            };
            let mut sim = Simulation::new(mesh, dynamics, streams.noise)?;
            sim.advance(relax)?;
            let file = MeshFile::from_mesh(&sim.mesh, &dynamics.elasticity);
            let json = serde_json::to_string(&file)?;
            std::fs::write(&out, json).with_context(|| format!("writing {}", out.display()))?;
        }
        Command::Simulate(args) => {
            let spec: JobSpec = serde_json::from_value(args.spec_json()?).context("job spec")?;
            let result = run_job(&spec)?;
            println!("{}", serde_json::to_string(&result)?);
        }
        Command::Forces { mesh } => {
            let text = std::fs::read_to_string(&mesh)
                .with_context(|| format!("reading {}", mesh.display()))?;
            let file: MeshFile = serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", mesh.display()))?;
            let (mesh, elasticity) = file.into_mesh()?;
            let mut forces = vec![[0.0; 2]; mesh.vertex_count()];
            elastic_forces(
                &mesh,
                &elasticity,
                &mesh.target_perimeter,
                &mut forces,
                &mut ForceScratch::default(),
            );
            let e = energy(&mesh, &elasticity, &mut Vec::new());
            println!("{}", serde_json::json!({"energy": e, "forces": forces}));
        }
        Command::Bench {
            what: BenchCommand::Api(args),
        } => {
            init_logging("warn");
            println!("{}", avmfss::bench_api::run(&args)?);
        }
        Command::Bench {
            what:
                BenchCommand::Jobs {
                    n,
                    jobs,
                    v0,
                    p0,
                    t_run,
                },
        } => {
            let specs: Vec<JobSpec> = (0..jobs as u64)
                .map(|seed| {
                    let mut spec = JobSpec::new(n, v0, p0, seed);
                    spec.t_equil = 10.0;
                    spec.t_run = t_run;
                    spec
                })
                .collect();
            println!("{}", bench_jobs(&specs)?);
        }
        Command::Bench {
            what:
                BenchCommand::Sim {
                    n,
                    steps,
                    v0,
                    p0,
                    dt,
                    integrator,
                    effects,
                    temperature,
                    line_tension,
                    seed,
                },
        } => {
            anyhow::ensure!(steps > 0, "--steps: must be at least 1");
            let default_effects = if v0 > 0.0 {
                "propulsion,rotation,t1"
            } else {
                "t1"
            };
            let effects = EffectSelection::parse(effects.as_deref().unwrap_or(default_effects))
                .map_err(|e| anyhow::anyhow!("--effects: {e}"))?;
            anyhow::ensure!(
                !effects.propulsion || v0 > 0.0,
                "--effects: 'propulsion' needs --v0 > 0"
            );
            let mut dynamics = Dynamics {
                v0: if effects.propulsion { v0 } else { 0.0 },
                rotational_diffusion: if effects.rotation { 1.0 } else { 0.0 },
                temperature: if effects.thermal { temperature } else { 0.0 },
                dt,
                integrator: integrator.into(),
                t1: T1Rule::with_threshold(if effects.t1 { 0.01 } else { 0.0 }),
                ..Dynamics::default()
            };
            dynamics.elasticity.line_tension = if effects.tension { line_tension } else { 0.0 };
            let report = bench_sim(&BenchConfig {
                n_cells: n,
                steps,
                p0,
                seed,
                dynamics,
                effects,
            })?;
            println!("{report}");
        }
    }
    Ok(())
}

fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Logs to stderr; `RUST_LOG` overrides the default level.
fn init_logging(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}
