//! The commands that talk to an evolve server over gRPC: `fetch-best`, `status`, `watch`,
//! `runs create`, `runs list` and `plot fitness`.
//!
//! Connection flags (address, token, TLS) are the worker crate's `ClientArgs`, shared by every
//! client. Each command opens one connection (5 s connect timeout), makes its calls and turns a
//! gRPC status into a one-line message that names the server; nothing here computes anything.

use std::{collections::BTreeMap, io::IsTerminal, path::PathBuf, time::Duration};

use anyhow::{Context, anyhow, bail};
use clap::{Args, Subcommand};
use evo::{Behaviour, GenomeFile};
use evolve_worker::connect::{ClientArgs, ClientConfig, ConnectError, UserClient};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use proto::v1 as pb;
use tonic::Code;

use crate::plot::{self, GenerationPoint};

/// Flags of `fetch-best`.
#[derive(Debug, Args)]
pub struct FetchBestArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// Which behaviour's best genome (the newest run of it, unless --run is given).
    #[arg(long)]
    pub behaviour: Behaviour,
    /// Take the best genome of this run instead of the newest run of the behaviour.
    #[arg(long)]
    pub run: Option<i64>,
    /// Write the genome file here (default: print it to standard output).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replay the run's best genomes (see --candidates) on this many held-out seeds here and take
    /// the one with the best mean fitness there, not the best stored (and so partly lucky)
    /// fitness. Wall-seek and corner-seek.
    #[arg(long, value_name = "SEEDS", value_parser = clap::value_parser!(u32).range(1..))]
    pub reevaluate: Option<u32>,
    /// How many distinct genomes of highest stored fitness --reevaluate compares.
    #[arg(long, default_value_t = 10, requires = "reevaluate", value_parser = clap::value_parser!(u32).range(1..))]
    pub candidates: u32,
    /// The first held-out seed of --reevaluate (the seeds are consecutive from here).
    #[arg(long, default_value_t = 1_000_000, requires = "reevaluate")]
    pub first_seed: u64,
}

/// Flags of `status`, `watch` and `runs list`.
#[derive(Debug, Args)]
pub struct ConnectionArgs {
    #[command(flatten)]
    pub client: ClientArgs,
}

/// `runs` sub-actions.
#[derive(Debug, Subcommand)]
pub enum RunsAction {
    /// Create a run; unset parameters take the paper's defaults for the behaviour.
    Create(CreateRunArgs),
    /// List every run.
    List(ConnectionArgs),
}

/// Flags of `runs create`.
#[derive(Debug, Args)]
pub struct CreateRunArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// What the run evolves.
    #[arg(long)]
    pub behaviour: Behaviour,
    /// A name for the run (default: chosen by the server).
    #[arg(long)]
    pub name: Option<String>,
    /// Genomes per generation.
    #[arg(long)]
    pub population: Option<u32>,
    /// Generation budget.
    #[arg(long)]
    pub generations: Option<u32>,
    /// Trials per genome (its fitness is their mean).
    #[arg(long)]
    pub trials: Option<u32>,
    /// The run's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Probability that a new individual is mutated (one random gene gets a new value).
    #[arg(long)]
    pub mutation_rate: Option<f64>,
    /// Probability that each gene of a new individual gets a new value.
    #[arg(long)]
    pub per_gene_rate: Option<f64>,
    /// Crossover probability per pair of parents.
    #[arg(long)]
    pub crossover_rate: Option<f64>,
    /// Control steps per fitness trial (3000 = 20 s).
    #[arg(long)]
    pub steps: Option<u32>,
    /// Seconds per foraging trial (salience runs).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Stop early once the best fitness reaches this value.
    #[arg(long)]
    pub target_fitness: Option<f64>,
}

/// `plot` sub-actions.
#[derive(Debug, Subcommand)]
pub enum PlotAction {
    /// Best and mean fitness per generation of a run (the paper's Figures 3 and 4).
    Fitness(PlotFitnessArgs),
    /// Train cylinder-seek by backpropagation here and draw the error curve (Figure 5).
    Training(PlotTrainingArgs),
}

/// Flags of `plot training`.
#[derive(Debug, Args)]
pub struct PlotTrainingArgs {
    /// The PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the trained network as a cylinder-seek genome file.
    #[arg(long, value_name = "FILE")]
    pub genome_out: Option<PathBuf>,
}

/// Flags of `plot fitness`.
#[derive(Debug, Args)]
pub struct PlotFitnessArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// Plot the newest run of this behaviour (unless --run is given).
    #[arg(long, required_unless_present = "run")]
    pub behaviour: Option<Behaviour>,
    /// Plot this run.
    #[arg(long)]
    pub run: Option<i64>,
    /// The PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// The wire enum of a behaviour.
pub fn to_proto(behaviour: Behaviour) -> pb::Behaviour {
    match behaviour {
        Behaviour::WallSeek => pb::Behaviour::WallSeek,
        Behaviour::CornerSeek => pb::Behaviour::CornerSeek,
        Behaviour::CylinderSeek => pb::Behaviour::CylinderSeek,
        Behaviour::Salience => pb::Behaviour::Salience,
    }
}

/// A behaviour from its wire value (`None` for unspecified or unknown values).
pub fn from_proto(value: i32) -> Option<Behaviour> {
    match pb::Behaviour::try_from(value).ok()? {
        pb::Behaviour::WallSeek => Some(Behaviour::WallSeek),
        pb::Behaviour::CornerSeek => Some(Behaviour::CornerSeek),
        pb::Behaviour::CylinderSeek => Some(Behaviour::CylinderSeek),
        pb::Behaviour::Salience => Some(Behaviour::Salience),
        pb::Behaviour::Unspecified => None,
    }
}

fn behaviour_name(value: i32) -> &'static str {
    from_proto(value).map_or("unspecified", Behaviour::name)
}

fn state_name(value: i32) -> &'static str {
    match pb::RunState::try_from(value) {
        Ok(pb::RunState::Waiting) => "waiting",
        Ok(pb::RunState::Running) => "running",
        Ok(pb::RunState::Finished) => "finished",
        _ => "unknown",
    }
}

/// A one-line error for a failed call `what` to `server`.
pub fn status_error(server: &str, what: &str, status: tonic::Status) -> anyhow::Error {
    match status.code() {
        Code::Unauthenticated => anyhow!(
            "the server at {server} refused {what}: UNAUTHENTICATED ({}); pass the right \
             --token, --token-file or EVOLVE_TOKEN",
            status.message()
        ),
        Code::PermissionDenied => {
            anyhow!(
                "the server at {server} refused {what}: PERMISSION_DENIED ({})",
                status.message()
            )
        }
        Code::Unavailable => anyhow!(
            "the server at {server} is unreachable ({what}): {}",
            status.message()
        ),
        code => anyhow!("{what} failed on {server}: {code:?}: {}", status.message()),
    }
}

/// A runtime for one command (the CLI makes a handful of calls; one thread is enough).
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// Opens an authenticated user-service client (fails after the 5 s connect timeout when the
/// server cannot be reached, with a message that names it and the root cause only).
pub async fn connect(config: &ClientConfig) -> anyhow::Result<UserClient> {
    match config.user_client().await {
        Ok(client) => Ok(client),
        Err(ConnectError::Connect { url, source }) => {
            let mut root: &dyn std::error::Error = &source;
            while let Some(next) = root.source() {
                root = next;
            }
            Err(anyhow!("cannot connect to the server at {url}: {root}"))
        }
        Err(error) => Err(error.into()),
    }
}

fn config_of(args: &ClientArgs) -> anyhow::Result<ClientConfig> {
    Ok(args.to_config()?)
}

/// The best genome so far of the newest run of `behaviour` (or of run `run`), as a genome file;
/// `Ok(None)` when the server has none yet (NOT_FOUND).
pub async fn fetch_best(
    config: &ClientConfig,
    behaviour: Behaviour,
    run: Option<i64>,
) -> anyhow::Result<Option<GenomeFile>> {
    let mut client = connect(config).await?;
    let request = pb::GetBestGenomeRequest {
        behaviour: to_proto(behaviour) as i32,
        run_id: run.unwrap_or(0),
    };
    let genome = match client.get_best_genome(request).await {
        Ok(response) => response.into_inner(),
        Err(status) if status.code() == Code::NotFound => return Ok(None),
        Err(status) => return Err(status_error(&config.server, "GetBestGenome", status)),
    };
    let found = from_proto(genome.behaviour).unwrap_or(behaviour);
    if found != behaviour {
        bail!(
            "the server at {} answered a {found} genome to a request for {behaviour}",
            config.server
        );
    }
    let file = GenomeFile {
        fitness: genome.fitness,
        run_id: Some(genome.run_id),
        generation: Some(genome.generation),
        genome_id: Some(genome.genome_id),
        note: Some(format!("best genome fetched from {}", config.server)),
        ..GenomeFile::new(behaviour, genome.weights)
    };
    file.validate(&format!("the genome from {}", config.server))?;
    Ok(Some(file))
}

fn run_fetch_best(args: FetchBestArgs) -> anyhow::Result<()> {
    let config = config_of(&args.client)?;
    let file = runtime()?
        .block_on(fetch_best(&config, args.behaviour, args.run))?
        .ok_or_else(|| match args.run {
            Some(run) => anyhow!(
                "no {} genome in run {run} on {} yet (NOT_FOUND)",
                args.behaviour,
                config.server
            ),
            None => anyhow!(
                "no {} genome on {} yet (NOT_FOUND): no run of it has evaluated a generation",
                args.behaviour,
                config.server
            ),
        })?;
    let file = match args.reevaluate {
        Some(seeds) => runtime()?.block_on(most_robust(&config, &args, &file, seeds))?,
        None => file,
    };
    match &args.out {
        Some(path) => {
            file.write(path)?;
            eprintln!(
                "wrote {} genome {} (run {}, generation {}, fitness {}) to {}",
                file.behaviour,
                file.genome_id.unwrap_or_default(),
                file.run_id.unwrap_or_default(),
                file.generation.unwrap_or_default(),
                file.fitness
                    .map_or("unknown".to_owned(), |f| format!("{f:.4}")),
                path.display()
            );
        }
        None => println!("{}", file.to_json()),
    }
    Ok(())
}

/// `fetch-best --reevaluate`: the best `--candidates` distinct genomes of `best`'s run by
/// stored fitness, replayed on `seeds` held-out seeds; the one with the best mean there, its
/// genome file noting how it was chosen. Prints the ranking on standard error.
async fn most_robust(
    config: &ClientConfig,
    args: &FetchBestArgs,
    best: &GenomeFile,
    seeds: u32,
) -> anyhow::Result<GenomeFile> {
    let trial = match args.behaviour {
        Behaviour::WallSeek => sim::TrialBehaviour::WallSeek,
        Behaviour::CornerSeek => sim::TrialBehaviour::CornerSeek,
        other => bail!(
            "--reevaluate replays fitness trials: it works for wall-seek and corner-seek, not \
             {other}"
        ),
    };
    let run_id = best.run_id.unwrap_or_default();
    let history = run_history(config, run_id, true).await?;
    let control_steps = history
        .run
        .and_then(|run| run.parameters)
        .map(|p| p.control_steps)
        .filter(|&steps| steps > 0)
        .unwrap_or(sim::trial::DEFAULT_CONTROL_STEPS);
    let genomes = history
        .genomes
        .into_iter()
        .map(|g| crate::robust::Candidate {
            genome_id: g.genome_id,
            generation: g.generation,
            weights: g.weights,
            stored_fitness: g.fitness.unwrap_or(f64::NAN),
        })
        .collect();
    let candidates = crate::robust::top_candidates(genomes, args.candidates as usize);
    let compared = candidates.len();
    let held_out: Vec<u64> = (0..u64::from(seeds)).map(|i| args.first_seed + i).collect();
    let threads = std::thread::available_parallelism().map_or(1, usize::from);
    eprintln!(
        "replaying the {} best genomes of run {run_id} on seeds {}..={} ({control_steps} steps \
         each, {threads} threads)",
        candidates.len(),
        held_out[0],
        held_out[held_out.len() - 1],
    );
    let ranked = tokio::task::spawn_blocking(move || {
        crate::robust::rank_on_held_out_seeds(trial, &candidates, &held_out, control_steps, threads)
    })
    .await??;
    eprintln!("  genome  generation  stored fitness  held-out mean");
    for entry in &ranked {
        eprintln!(
            "  {:>6}  {:>10}  {:>14.4}  {:>13.4}",
            entry.candidate.genome_id,
            entry.candidate.generation,
            entry.candidate.stored_fitness,
            entry.held_out_mean
        );
    }
    let chosen = ranked
        .into_iter()
        .next()
        .ok_or_else(|| anyhow!("run {run_id} has no evaluated genome to re-evaluate"))?;
    let file = GenomeFile {
        fitness: Some(chosen.candidate.stored_fitness),
        run_id: Some(run_id),
        generation: Some(chosen.candidate.generation),
        genome_id: Some(chosen.candidate.genome_id),
        note: Some(format!(
            "the best of run {run_id}'s {compared} best genomes on {seeds} held-out seeds from \
             {}: mean fitness {:.4} there (stored fitness {:.4}); fetched from {}",
            args.first_seed, chosen.held_out_mean, chosen.candidate.stored_fitness, config.server
        )),
        ..GenomeFile::new(args.behaviour, chosen.candidate.weights)
    };
    file.validate(&format!("the genome from {}", config.server))?;
    Ok(file)
}

fn fitness_text(value: Option<f64>) -> String {
    value.map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"))
}

fn print_runs(runs: &[pb::Run]) {
    println!(
        "{:>4}  {:<22} {:<16} {:<9} {:>11} {:>12} {:>12}",
        "id", "name", "behaviour", "state", "generation", "best", "mean"
    );
    for run in runs {
        let parameters = run.parameters.unwrap_or_default();
        println!(
            "{:>4}  {:<22} {:<16} {:<9} {:>11} {:>12} {:>12}",
            run.run_id,
            run.name,
            behaviour_name(parameters.behaviour),
            state_name(run.state),
            format!("{}/{}", run.generation, parameters.generations),
            fitness_text(run.best_fitness),
            fitness_text(run.mean_fitness),
        );
    }
    if runs.is_empty() {
        println!("(no runs)");
    }
}

fn run_status(args: ConnectionArgs) -> anyhow::Result<()> {
    let config = config_of(&args.client)?;
    let status = runtime()?.block_on(async {
        let mut client = connect(&config).await?;
        client
            .get_status(pb::GetStatusRequest {})
            .await
            .map(tonic::Response::into_inner)
            .map_err(|status| status_error(&config.server, "GetStatus", status))
    })?;
    println!("server {}", config.server);
    println!();
    print_runs(&status.runs);
    println!();
    let now_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64);
    println!("live workers: {}", status.workers.len());
    if !status.workers.is_empty() {
        println!(
            "  {:<38} {:<20} {:>7} {:>6} {:>10} {:>10}",
            "worker", "host", "threads", "held", "done", "last seen"
        );
    }
    for worker in &status.workers {
        let ago = (now_ms - worker.last_seen_unix_ms).max(0) as f64 / 1000.0;
        println!(
            "  {:<38} {:<20} {:>7} {:>6} {:>10} {:>9.1}s",
            worker.worker_id,
            worker.hostname,
            worker.threads,
            worker.jobs_held,
            worker.jobs_done,
            ago
        );
    }
    println!(
        "evaluations/s (last minute): {:.1}",
        status.evaluations_per_second
    );
    Ok(())
}

fn bar_message(run: &pb::Run) -> String {
    format!(
        "{} [{}] best {} mean {} | jobs {}/{}",
        state_name(run.state),
        behaviour_name(run.parameters.unwrap_or_default().behaviour),
        fitness_text(run.best_fitness),
        fitness_text(run.mean_fitness),
        run.generation_jobs_done,
        run.generation_jobs_total,
    )
}

fn update_bar(bar: &ProgressBar, run: &pb::Run) {
    let budget = u64::from(run.parameters.unwrap_or_default().generations.max(1));
    bar.set_length(budget);
    let finished = run.state == pb::RunState::Finished as i32;
    bar.set_position(if finished {
        budget
    } else {
        u64::from(run.generation).min(budget)
    });
    bar.set_message(bar_message(run));
    if finished {
        bar.finish();
    }
}

fn run_watch(args: ConnectionArgs) -> anyhow::Result<()> {
    let config = config_of(&args.client)?;
    runtime()?.block_on(async {
        // Registered before anything else, so an early Ctrl-C is not lost.
        let mut interrupt =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())
                .context("cannot listen for Ctrl-C")?;
        let mut client = connect(&config).await?;
        let runs = client
            .list_runs(pb::ListRunsRequest {})
            .await
            .map_err(|status| status_error(&config.server, "ListRuns", status))?
            .into_inner()
            .runs;
        let mut stream = client
            .watch_progress(pb::WatchProgressRequest {})
            .await
            .map_err(|status| status_error(&config.server, "WatchProgress", status))?
            .into_inner();
        // Progress bars on a terminal; one plain line per event otherwise (logs, pipes).
        let plain = !std::io::stderr().is_terminal();
        let progress = MultiProgress::new();
        let style = ProgressStyle::with_template(
            "{prefix:<28} [{bar:30.cyan/blue}] gen {pos:>3}/{len:<3} {msg}",
        )?
        .progress_chars("=> ");
        let rate = progress.add(ProgressBar::new_spinner());
        rate.set_message("evaluations/s: waiting for the server");
        let mut bars: BTreeMap<i64, (ProgressBar, bool)> = BTreeMap::new();
        let add = |run: &pb::Run, bars: &mut BTreeMap<i64, (ProgressBar, bool)>| {
            let entry = bars.entry(run.run_id).or_insert_with(|| {
                let bar = progress.add(ProgressBar::new(1).with_style(style.clone()));
                bar.set_prefix(format!("#{} {}", run.run_id, run.name));
                (bar, false)
            });
            update_bar(&entry.0, run);
            entry.1 = run.state == pb::RunState::Finished as i32;
        };
        for run in &runs {
            add(run, &mut bars);
        }
        let all_done = |bars: &BTreeMap<i64, (ProgressBar, bool)>| {
            !bars.is_empty() && bars.values().all(|(_, done)| *done)
        };
        if all_done(&bars) {
            rate.finish_with_message("every run has finished");
            if plain {
                println!("every run has finished");
            }
            return Ok(());
        }
        if bars.is_empty() {
            rate.set_message("no runs yet; waiting for one to be created");
        }
        rate.enable_steady_tick(Duration::from_millis(200));
        loop {
            tokio::select! {
                _ = interrupt.recv() => {
                    rate.finish_with_message("interrupted");
                    if plain {
                        println!("interrupted");
                    }
                    return Ok(());
                }
                event = stream.message() => {
                    let event = event.map_err(|status| {
                        status_error(&config.server, "WatchProgress", status)
                    })?;
                    let Some(event) = event else {
                        rate.finish_with_message("the server closed the progress stream");
                        if plain {
                            println!("the server closed the progress stream");
                        }
                        return Ok(());
                    };
                    rate.set_message(format!(
                        "evaluations/s: {:.1}",
                        event.evaluations_per_second
                    ));
                    if let Some(run) = &event.run {
                        if plain {
                            println!(
                                "run {} {:?}: generation {}/{} {} ({:.1} evaluations/s)",
                                run.run_id,
                                run.name,
                                run.generation,
                                run.parameters.unwrap_or_default().generations,
                                bar_message(run),
                                event.evaluations_per_second
                            );
                        }
                        add(run, &mut bars);
                    }
                    if all_done(&bars) {
                        rate.finish_with_message("every run has finished");
                        if plain {
                            println!("every run has finished");
                        }
                        return Ok(());
                    }
                }
            }
        }
    })
}

fn run_create(args: CreateRunArgs) -> anyhow::Result<()> {
    let config = config_of(&args.client)?;
    for (name, value) in [
        ("--mutation-rate", args.mutation_rate),
        ("--per-gene-rate", args.per_gene_rate),
        ("--crossover-rate", args.crossover_rate),
    ] {
        if let Some(v) = value
            && !(0.0..=1.0).contains(&v)
        {
            bail!("{name} must be a probability in [0, 1], got {v}");
        }
    }
    // On the wire a zero means "the server's default", so a zero asked for here is refused
    // rather than silently replaced.
    for (name, value) in [
        ("--population", args.population.map(u64::from)),
        ("--generations", args.generations.map(u64::from)),
        ("--trials", args.trials.map(u64::from)),
        ("--steps", args.steps.map(u64::from)),
        ("--seed", args.seed),
    ] {
        if value == Some(0) {
            bail!("{name} must be at least 1 (0 is how the protocol asks for the default)");
        }
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration must be a positive number of seconds, got {d}");
    }
    let parameters = pb::RunParameters {
        behaviour: to_proto(args.behaviour) as i32,
        population: args.population.unwrap_or(0),
        generations: args.generations.unwrap_or(0),
        trials_per_genome: args.trials.unwrap_or(0),
        seed: args.seed.unwrap_or(0),
        mutation_probability: args.mutation_rate.unwrap_or(0.0),
        per_gene_mutation_rate: args.per_gene_rate.unwrap_or(0.0),
        crossover_probability: args.crossover_rate.unwrap_or(0.0),
        target_fitness: args.target_fitness,
        control_steps: args.steps.unwrap_or(0),
        foraging_duration_seconds: args.duration.unwrap_or(0.0),
        ..Default::default()
    };
    let request = pb::CreateRunRequest {
        name: args.name.clone().unwrap_or_default(),
        parameters: Some(parameters),
    };
    let run = runtime()?.block_on(async {
        let mut client = connect(&config).await?;
        client
            .create_run(request)
            .await
            .map(tonic::Response::into_inner)
            .map_err(|status| status_error(&config.server, "CreateRun", status))
    })?;
    let p = run.parameters.unwrap_or_default();
    println!(
        "created run {} {:?}: {}, population {}, {} generations, {} trials per genome, seed {}, \
         mutation {} (per gene {}), crossover {}",
        run.run_id,
        run.name,
        behaviour_name(p.behaviour),
        p.population,
        p.generations,
        p.trials_per_genome,
        p.seed,
        p.mutation_probability,
        p.per_gene_mutation_rate,
        p.crossover_probability
    );
    Ok(())
}

/// Every run on the server.
pub async fn list_runs(config: &ClientConfig) -> anyhow::Result<Vec<pb::Run>> {
    let mut client = connect(config).await?;
    Ok(client
        .list_runs(pb::ListRunsRequest {})
        .await
        .map_err(|status| status_error(&config.server, "ListRuns", status))?
        .into_inner()
        .runs)
}

fn run_list(args: ConnectionArgs) -> anyhow::Result<()> {
    let config = config_of(&args.client)?;
    let runs = runtime()?.block_on(list_runs(&config))?;
    print_runs(&runs);
    Ok(())
}

/// Run `run_id`'s history (with every genome it evaluated when `include_genomes`); an unknown
/// run is a message naming the server.
async fn run_history(
    config: &ClientConfig,
    run_id: i64,
    include_genomes: bool,
) -> anyhow::Result<pb::RunHistory> {
    let mut client = connect(config).await?;
    Ok(client
        .get_run_history(pb::GetRunHistoryRequest {
            run_id,
            include_genomes,
        })
        .await
        .map_err(|status| match status.code() {
            Code::NotFound => anyhow!("no run {run_id} on {}", config.server),
            _ => status_error(&config.server, "GetRunHistory", status),
        })?
        .into_inner())
}

/// Best and mean fitness per generation of run `run_id`, with the run itself.
pub async fn fitness_history(
    config: &ClientConfig,
    run_id: i64,
) -> anyhow::Result<(pb::Run, Vec<GenerationPoint>)> {
    let history = run_history(config, run_id, false).await?;
    let points = history
        .generations
        .iter()
        .map(|g| GenerationPoint {
            generation: g.generation,
            best: g.best_fitness,
            mean: g.mean_fitness,
        })
        .collect();
    Ok((history.run.unwrap_or_default(), points))
}

fn run_plot_fitness(args: PlotFitnessArgs) -> anyhow::Result<()> {
    let config = config_of(&args.client)?;
    let runtime = runtime()?;
    let run_id = match (args.run, args.behaviour) {
        (Some(run), _) => run,
        (None, Some(behaviour)) => {
            let runs = runtime.block_on(list_runs(&config))?;
            runs.iter()
                .filter(|r| {
                    r.parameters.unwrap_or_default().behaviour == to_proto(behaviour) as i32
                })
                .map(|r| r.run_id)
                .max()
                .ok_or_else(|| anyhow!("no {behaviour} run on {} yet", config.server))?
        }
        (None, None) => bail!("give --behaviour or --run"),
    };
    let (run, points) = runtime.block_on(fitness_history(&config, run_id))?;
    if points.is_empty() {
        bail!(
            "run {run_id} on {} has no completed generation yet",
            config.server
        );
    }
    let behaviour = behaviour_name(run.parameters.unwrap_or_default().behaviour);
    let title = format!(
        "{behaviour}: fitness per generation (run {run_id} {:?})",
        run.name
    );
    plot::draw_fitness_curve(&args.out, &title, &points)?;
    let last = points.last().copied().unwrap_or(GenerationPoint {
        generation: 0,
        best: 0.0,
        mean: 0.0,
    });
    println!(
        "run {run_id} ({behaviour}): {} generations, last best {:.3}, mean {:.3}; wrote {}",
        points.len(),
        last.best,
        last.mean,
        args.out.display()
    );
    Ok(())
}

/// Trains cylinder-seek by backpropagation (brain's deterministic default training, the same
/// network the server trains) and draws its error curve (Figure 5) to `path`.
pub fn training_figure(path: &std::path::Path) -> anyhow::Result<brain::TrainingReport> {
    let report = brain::cylinder_seek::train_default();
    let title = format!(
        "cylinder-seek backpropagation on {} patterns: error {:.4} after {} iterations",
        brain::cylinder_seek::PATTERN_COUNT,
        report.final_error(),
        report.iterations
    );
    plot::draw_error_curve(
        path,
        &title,
        &report.errors,
        Some(brain::cylinder_seek::TARGET_ERROR),
    )?;
    Ok(report)
}

fn run_plot_training(args: PlotTrainingArgs) -> anyhow::Result<()> {
    let report = training_figure(&args.out)?;
    let target = brain::cylinder_seek::TARGET_ERROR;
    println!(
        "cylinder-seek: {} iterations, total error {:.5} ({}), wrote {}",
        report.iterations,
        report.final_error(),
        if report.converged {
            format!("below {target}")
        } else {
            "not converged".to_owned()
        },
        args.out.display()
    );
    if let Some(path) = &args.genome_out {
        let mut file = GenomeFile::new(Behaviour::CylinderSeek, report.mlp.weights().to_vec());
        file.fitness = None;
        file.note = Some(format!(
            "trained by backpropagation: {} iterations, total error {:.5}",
            report.iterations,
            report.final_error()
        ));
        file.write(path)?;
        println!("wrote the trained network to {}", path.display());
    }
    Ok(())
}

/// Entry point of `fetch-best`.
pub fn fetch_best_command(args: FetchBestArgs) -> anyhow::Result<()> {
    run_fetch_best(args)
}

/// Entry point of `status`.
pub fn status_command(args: ConnectionArgs) -> anyhow::Result<()> {
    run_status(args)
}

/// Entry point of `watch`.
pub fn watch_command(args: ConnectionArgs) -> anyhow::Result<()> {
    run_watch(args)
}

/// Entry point of `runs`.
pub fn runs_command(action: RunsAction) -> anyhow::Result<()> {
    match action {
        RunsAction::Create(args) => run_create(args),
        RunsAction::List(args) => run_list(args),
    }
}

/// Entry point of `plot`.
pub fn plot_command(action: PlotAction) -> anyhow::Result<()> {
    match action {
        PlotAction::Fitness(args) => run_plot_fitness(args),
        PlotAction::Training(args) => run_plot_training(args),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn behaviours_map_to_the_wire_and_back() {
        for behaviour in Behaviour::ALL {
            assert_eq!(from_proto(to_proto(behaviour) as i32), Some(behaviour));
        }
        assert_eq!(from_proto(0), None);
        assert_eq!(from_proto(99), None);
    }

    #[test]
    fn unauthenticated_names_the_server_and_the_fix() {
        let error = status_error(
            "http://h:1",
            "GetStatus",
            tonic::Status::unauthenticated("bad token"),
        );
        let text = error.to_string();
        assert!(
            text.contains("http://h:1") && text.contains("UNAUTHENTICATED"),
            "{text}"
        );
    }
}
