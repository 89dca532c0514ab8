//! `evolve-cli pipeline`: the whole job with one command. It starts an embedded coordinator
//! (SQLite in the output folder) and local worker processes, follows every stage with a progress
//! bar until the coordinator has finished them all (wall-seek, corner-seek, cylinder-seek
//! training, salience tuning), then runs the final foraging trials with the hand-picked and the
//! tuned weights and writes every figure and table.
//!
//! Resuming is the coordinator's: everything it has done is in `OUT/evolve.db`, so a pipeline
//! that is interrupted (Ctrl-C, a crash, `kill -9`) and started again on the same folder goes on
//! where it stopped. The figures and tables are written again from the stored results at the end.
//! This module does no evaluation of its own until the coordinator has finished.
//!
//! The coordinator listens on a free loopback port with a fresh random token, which is written to
//! `OUT/token` (owner-only) so that `evolve-cli status`, `watch` and `fetch-best` can look in
//! while it runs; the exact commands are printed at start. Off a terminal (a log file, CI) the
//! bars become one line per run and generation.

use std::{
    collections::BTreeMap,
    fmt::Write as _,
    io::{Read, Write as _},
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    time::{Duration, Instant},
};

use anyhow::{Context, bail};
use brain::{Mlp, salience::SalienceWeights};
use clap::Args;
use evo::{Behaviour, GenomeFile};
use evolve_server::{FileConfig, ServerConfig};
use evolve_worker::ClientConfig;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use proto::v1 as pb;
use tokio::net::TcpListener;

use crate::{
    comparison::compare_weights,
    foraging::{self, Controllers},
    plot::{self, GenerationPoint},
    progress::{self, GenerationLines},
    remote::{self, Progress},
    trials::{draw_trial, fitness_trial},
    wire::{self, behaviour_from_proto},
};

/// Runs every stage of the experiment on this machine and writes the results.
#[derive(Debug, Args)]
pub struct PipelineArgs {
    /// Local worker processes to start (one trial thread each).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub workers: u32,
    /// The output folder: the database, genomes, figures and tables go here.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// A server config file (TOML) whose `[experiment]` table overrides the default
    /// experiment's parameters; read only when the database is new.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Held-out seeds for the comparison of the hand-picked and the tuned salience weights.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub comparison_seeds: u32,
    /// The first held-out seed (seeds are consecutive from here; the salience stage's trial
    /// seeds are derived from its run seed, so they do not coincide).
    #[arg(long, default_value_t = 1_000_000)]
    pub first_held_out_seed: u64,
}

/// The local worker processes; each stops when its stdin closes, which dropping does.
struct LocalWorkers {
    children: Vec<Child>,
}

impl LocalWorkers {
    fn start(count: u32, server: &str, token: &str, logs: &Path) -> anyhow::Result<LocalWorkers> {
        let exe = std::env::current_exe().context("cannot find the evolve-cli executable")?;
        let mut children = Vec::new();
        for index in 0..count {
            let log_path = logs.join(format!("worker-{index}.log"));
            let log = std::fs::File::create(&log_path)
                .with_context(|| format!("cannot create {}", log_path.display()))?;
            let child = Command::new(&exe)
                .args(["local-worker", "--server", server, "--threads", "1"])
                .env("EVOLVE_TOKEN", token)
                .env("RUST_LOG", "info")
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()
                .with_context(|| format!("cannot start worker process {index}"))?;
            children.push(child);
        }
        Ok(LocalWorkers { children })
    }

    /// Closes every worker's stdin and waits (bounded) for it to hand its jobs back and exit.
    fn stop(&mut self) {
        for child in &mut self.children {
            drop(child.stdin.take());
        }
        let deadline = Instant::now() + Duration::from_secs(30);
        for child in &mut self.children {
            loop {
                match child.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() > deadline => {
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(50)),
                }
            }
        }
        self.children.clear();
    }
}

impl Drop for LocalWorkers {
    fn drop(&mut self) {
        self.stop();
    }
}

/// A fresh random token for this pipeline's coordinator (the workers get it in their
/// environment), so that nothing else on the machine can talk to it.
fn random_token() -> anyhow::Result<String> {
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .context("cannot read /dev/urandom for the pipeline's token")?;
    Ok(bytes.iter().fold(String::new(), |mut text, b| {
        let _ = write!(text, "{b:02x}");
        text
    }))
}

fn stage_name(run: &pb::Run) -> String {
    let behaviour = run.parameters.as_ref().map_or(0, |p| p.behaviour);
    behaviour_from_proto(behaviour).map_or_else(|| format!("run {}", run.run_id), |b| b.to_string())
}

fn finished(run: &pb::Run) -> bool {
    run.state == pb::RunState::Finished as i32
}

/// One progress bar per run, advanced from the coordinator's state.
struct StageBars {
    multi: MultiProgress,
    bars: Vec<(i64, ProgressBar)>,
}

impl StageBars {
    fn new() -> StageBars {
        StageBars {
            multi: MultiProgress::new(),
            bars: Vec::new(),
        }
    }

    fn update(&mut self, run: &pb::Run) {
        let index = match self.bars.iter().position(|(id, _)| *id == run.run_id) {
            Some(index) => index,
            None => {
                let bar = self.multi.add(ProgressBar::new(1));
                bar.set_style(
                    ProgressStyle::with_template(
                        "{prefix:>14} [{bar:30}] {pos:>3}/{len:3} gen  {msg}",
                    )
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("=> "),
                );
                bar.set_prefix(stage_name(run));
                self.bars.push((run.run_id, bar));
                self.bars.len() - 1
            }
        };
        let bar = &self.bars[index].1;
        let budget = run.parameters.as_ref().map_or(1, |p| p.generations.max(1));
        bar.set_length(u64::from(budget));
        let state = match pb::RunState::try_from(run.state) {
            Ok(pb::RunState::Waiting) => "waiting for the behaviours".to_owned(),
            Ok(pb::RunState::Finished) => "finished".to_owned(),
            _ if run.selection_round => format!(
                "selection: {}/{} held-out trials",
                run.generation_jobs_done, run.generation_jobs_total
            ),
            _ => format!(
                "generation {}: {}/{} trials",
                run.generation, run.generation_jobs_done, run.generation_jobs_total
            ),
        };
        let best = run
            .best_fitness
            .map_or_else(String::new, |b| format!("  best {b:.3}"));
        bar.set_message(format!("{state}{best}"));
        if finished(run) {
            bar.set_position(u64::from(budget));
            bar.finish();
        } else {
            bar.set_position(u64::from(run.generation.min(budget)));
        }
    }
}

/// Follows the coordinator's progress stream until every run has finished: bars on a terminal,
/// otherwise a line on standard error per run and generation.
async fn follow_until_finished(config: &ClientConfig) -> anyhow::Result<Vec<pb::Run>> {
    let mut bars = StageBars::new();
    let mut lines = progress::as_lines().then(GenerationLines::default);
    let mut show = |run: &pb::Run, evaluations_per_second: f64| {
        bars.update(run);
        if let Some(line) = lines
            .as_mut()
            .and_then(|lines| lines.line(run, evaluations_per_second))
        {
            eprintln!("evolve: {line}");
        }
    };
    let (runs, mut feed) = remote::ProgressFeed::open(config).await?;
    let mut latest: BTreeMap<i64, pb::Run> = BTreeMap::new();
    for run in runs {
        show(&run, 0.0);
        latest.insert(run.run_id, run);
    }
    // The stream starts with every run and then sends each change of state or generation, and
    // every second the runs whose job counts moved (after a lag, every run that differs).
    while latest.is_empty() || !latest.values().all(finished) {
        match feed.next().await? {
            Progress::Event(event) => {
                if let Some(run) = event.run {
                    show(&run, event.evaluations_per_second);
                    latest.insert(run.run_id, run);
                }
            }
            Progress::Reopened(runs) => {
                for run in runs {
                    show(&run, 0.0);
                    latest.insert(run.run_id, run);
                }
            }
            Progress::Closed => bail!("the coordinator closed the progress stream"),
        }
    }
    Ok(latest.into_values().collect())
}

/// Writes the coordinator's token to `path`, readable and writable by the owner only (also when
/// the file is left from an earlier start).
fn write_token_file(path: &Path, token: &str) -> anyhow::Result<()> {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("cannot write the token file {}", path.display()))?;
    file.set_permissions(std::fs::Permissions::from_mode(0o600))
        .and_then(|()| writeln!(file, "{token}"))
        .with_context(|| format!("cannot write the token file {}", path.display()))
}

/// `path` as one word for a POSIX shell: as it is when it has only safe characters, otherwise in
/// single quotes.
fn shell_word(path: &Path) -> String {
    let text = path.display().to_string();
    let safe = |c: char| c.is_ascii_alphanumeric() || "/._-+,:@%=".contains(c);
    if !text.is_empty() && text.chars().all(safe) {
        text
    } else {
        format!("'{}'", text.replace('\'', "'\\''"))
    }
}

/// What the coordinator produced, fetched once every stage has finished.
struct StageResults {
    runs: Vec<pb::Run>,
    genomes: Vec<GenomeFile>,
}

impl StageResults {
    fn genome(&self, behaviour: Behaviour) -> anyhow::Result<&GenomeFile> {
        self.genomes
            .iter()
            .find(|g| g.behaviour == behaviour)
            .with_context(|| format!("the coordinator has no {behaviour} genome"))
    }
}

/// Runs the coordinator and the workers until every stage is done; writes the genomes and the
/// fitness curves.
async fn evolve_everything(args: &PipelineArgs, out: &Path) -> anyhow::Result<StageResults> {
    let database = out.join("evolve.db");
    let token = random_token()?;
    let mut server_config = ServerConfig::new(&database);
    server_config.token = Some(token.clone());
    if let Some(path) = &args.config {
        server_config.experiment = FileConfig::load(path)?.experiment;
    }
    let listener = TcpListener::bind("127.0.0.1:0")
        .await
        .context("cannot bind the embedded coordinator to 127.0.0.1")?;
    let address = listener.local_addr()?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(evolve_server::run(server_config, listener, async move {
        let _ = stopped.await;
    }));
    let url = format!("http://{address}");
    let client = ClientConfig::new(url.clone()).with_token(token.clone());
    let token_file = std::path::absolute(out.join("token"))
        .with_context(|| format!("cannot resolve {}", out.display()))?;
    write_token_file(&token_file, &token)?;

    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let mut workers = LocalWorkers::start(args.workers, &url, &token, &logs)?;
    eprintln!(
        "evolve: coordinator on {url} (database {}), {} local workers",
        database.display(),
        args.workers
    );
    let token_file = shell_word(&token_file);
    eprintln!(
        "evolve: to look in from another shell: evolve-cli status --server {url} --token-file \
         {token_file}"
    );
    eprintln!(
        "evolve: or follow every run: evolve-cli watch --server {url} --token-file {token_file}"
    );

    let followed = tokio::select! {
        followed = follow_until_finished(&client) => followed,
        result = tokio::signal::ctrl_c() => {
            result.context("cannot listen for Ctrl-C")?;
            workers.stop();
            let _ = stop.send(());
            let _ = server.await;
            bail!("interrupted; run the same command again to continue where it stopped");
        }
    };
    let runs = match followed {
        Ok(runs) => runs,
        Err(error) => {
            // If the coordinator died, say why rather than what the client saw.
            if server.is_finished()
                && let Ok(Err(server_error)) = server.await
            {
                return Err(anyhow::Error::new(server_error).context("the coordinator stopped"));
            }
            return Err(error);
        }
    };
    workers.stop();

    let genome_dir = out.join("genomes");
    let figure_dir = out.join("figures");
    for dir in [&genome_dir, &figure_dir] {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut genomes = Vec::new();
    for run in &runs {
        let Some(behaviour) = run
            .parameters
            .as_ref()
            .and_then(|p| behaviour_from_proto(p.behaviour))
        else {
            continue;
        };
        if let Some(genome) =
            remote::fetch_best(&client, behaviour, Some(wire::run_id(run))).await?
        {
            crate::output::write_file(
                &genome_dir.join(format!("{behaviour}.json")),
                genome.to_json() + "\n",
            )?;
            genomes.push(genome);
        }
        if behaviour != Behaviour::CylinderSeek {
            let (_, points) = remote::fitness_history(&client, wire::run_id(run)).await?;
            plot::draw_fitness_curve(
                &figure_dir.join(format!("fitness-{behaviour}.png")),
                &format!("{behaviour}: best and mean fitness per generation"),
                &points,
            )?;
            write_fitness_table(&out.join(format!("fitness-{behaviour}.csv")), &points)?;
        }
    }
    let _ = stop.send(());
    server
        .await
        .context("the coordinator task failed")?
        .context("the coordinator stopped with an error")?;
    Ok(StageResults { runs, genomes })
}

fn write_fitness_table(path: &Path, points: &[GenerationPoint]) -> anyhow::Result<()> {
    let mut table = csv::Writer::from_writer(Vec::new());
    table.write_record(["generation", "best", "mean"])?;
    for point in points {
        table.write_record([
            point.generation.to_string(),
            point.best.to_string(),
            point.mean.to_string(),
        ])?;
    }
    crate::output::write_file(path, table.into_inner()?)
}

/// `evolve-cli pipeline`.
pub fn run(args: PipelineArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let out = args.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let results = runtime.block_on(evolve_everything(&args, &out))?;
    drop(runtime);
    let evolved_after = started.elapsed();
    eprintln!(
        "evolve: every stage finished after {:.0} s",
        evolved_after.as_secs_f64()
    );

    let figure_dir = out.join("figures");
    let training = brain::cylinder_seek::train_default();
    plot::draw_error_curve(
        &figure_dir.join("cylinder-seek-training.png"),
        &format!(
            "cylinder-seek: total error per iteration ({} iterations)",
            training.iterations
        ),
        &training.errors,
        Some(brain::cylinder_seek::TARGET_ERROR),
    )?;

    for behaviour in [Behaviour::WallSeek, Behaviour::CornerSeek] {
        draw_replay(
            results.genome(behaviour)?,
            args.first_held_out_seed,
            &figure_dir.join(format!("trajectory-{behaviour}.png")),
        )?;
    }
    let final_stage = final_foraging(&results, &args, &out)?;

    let total = started.elapsed();
    let summary = summary_markdown(&results, &final_stage, evolved_after, total);
    crate::output::write_file(&out.join("SUMMARY.md"), &summary)?;
    println!("{summary}");
    eprintln!(
        "evolve: done in {:.0} s; results in {}",
        total.as_secs_f64(),
        out.display()
    );
    Ok(())
}

/// Replays a best genome on a held-out seed and draws its trajectory (the paper's Figure 9 style).
fn draw_replay(genome: &GenomeFile, seed: u64, path: &Path) -> anyhow::Result<()> {
    let trial = fitness_trial(genome.behaviour)
        .with_context(|| format!("{} genomes have no fitness trial", genome.behaviour))?;
    let options = sim::TrialOptions {
        record_trace: true,
        ..sim::TrialOptions::default()
    };
    let report = sim::run_trial(trial, &network(genome)?, seed, &options)?;
    let title = format!(
        "best {} genome (generation {}), held-out seed {seed}: fitness {:.1}, {} collision(s)",
        genome.behaviour,
        genome.generation.unwrap_or_default(),
        report.fitness,
        report.collisions
    );
    draw_trial(path, title, &report)
}

fn network(genome: &GenomeFile) -> anyhow::Result<Mlp> {
    Mlp::from_weights(&genome.weights).with_context(|| {
        format!(
            "the stored {} genome is not a 6-5-2 network",
            genome.behaviour
        )
    })
}

/// The final foraging runs: one traced run with each weight set (ethogram, Table 1, figures), and
/// the comparison of the hand-picked and the tuned weights on held-out seeds. Returns the
/// Markdown that the summary shows.
fn final_foraging(
    results: &StageResults,
    args: &PipelineArgs,
    out: &Path,
) -> anyhow::Result<String> {
    let tuned_genome = results.genome(Behaviour::Salience)?;
    let controllers = Controllers {
        wall_seek: network(results.genome(Behaviour::WallSeek)?)?,
        corner_seek: network(results.genome(Behaviour::CornerSeek)?)?,
        cylinder_seek: network(results.genome(Behaviour::CylinderSeek)?)?,
        sources: vec!["the pipeline's coordinator".to_owned()],
    };
    let tuned = SalienceWeights::from_genome(&tuned_genome.weights)
        .context("the stored salience genome is not a 5 x 5 weight table")?;
    let hand_picked = SalienceWeights::hand_picked();
    // The final runs last as long as the salience stage's trials, so the fitness compared is the
    // one the stage optimised.
    let duration = results
        .runs
        .iter()
        .filter_map(|run| run.parameters.as_ref())
        .find(|p| behaviour_from_proto(p.behaviour) == Some(Behaviour::Salience))
        .map(|p| p.foraging_duration_seconds)
        .filter(|d| *d > 0.0)
        .unwrap_or(forage::DEFAULT_DURATION_SECONDS);

    let mut text = String::new();
    for (name, folder, weights) in [
        ("hand-picked weights", "forage-hand-picked", hand_picked),
        ("tuned weights", "forage-tuned", tuned),
    ] {
        let mut config =
            foraging::config_for(&controllers, weights, args.first_held_out_seed, duration);
        config.record_trace = true;
        let report = forage::run_foraging(&config);
        foraging::write_outputs(&out.join(folder), name, &config, &report)?;
        let table = std::fs::read_to_string(out.join(folder).join("table1.md")).unwrap_or_default();
        let _ = writeln!(
            text,
            "## Foraging with the {name} (seed {}, {duration:.0} s)\n\n{} of 4 cylinders \
             deposited; figures in `{folder}/`.\n\n{table}\n",
            args.first_held_out_seed, report.cylinders_deposited
        );
    }

    let seeds: Vec<u64> = (0..u64::from(args.comparison_seeds))
        .map(|i| args.first_held_out_seed + i)
        .collect();
    let bar = ProgressBar::new_spinner();
    bar.set_message(format!(
        "comparing the hand-picked and the tuned weights on {} held-out seeds",
        seeds.len()
    ));
    bar.enable_steady_tick(Duration::from_millis(200));
    let base = foraging::config_for(&controllers, hand_picked, seeds[0], duration);
    let comparison = compare_weights(
        &base,
        hand_picked,
        tuned,
        &seeds,
        foraging::default_threads(Some(args.workers as usize)),
    );
    bar.finish_and_clear();
    comparison.write(&out.join("comparison"))?;
    let _ = writeln!(
        text,
        "## Hand-picked against tuned salience weights\n\n{}\nFigure: `comparison/comparison.png`.\n",
        comparison.to_markdown()
    );
    Ok(text)
}

fn summary_markdown(
    results: &StageResults,
    final_stage: &str,
    evolved_after: Duration,
    total: Duration,
) -> String {
    let mut text = String::from("# evolve pipeline results\n\n## Stages\n\n");
    text.push_str("| run | stage | generations | best fitness | mean fitness |\n");
    text.push_str("|---|---|---|---|---|\n");
    for run in &results.runs {
        let show = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"));
        let _ = writeln!(
            text,
            "| {} | {} | {} | {} | {} |",
            run.run_id,
            stage_name(run),
            run.evolved_generations,
            show(run.best_fitness),
            show(run.mean_fitness)
        );
    }
    text.push('\n');
    text.push_str(final_stage);
    let _ = writeln!(
        text,
        "\nEvolution finished after {:.0} s; the whole pipeline took {:.0} s.",
        evolved_after.as_secs_f64(),
        total.as_secs_f64()
    );
    text
}
