//! `evolve-cli pipeline` end to end on a shrunk experiment: every output is written, and a
//! pipeline killed (`kill -9`) mid-run and started again ends with exactly the results of an
//! uninterrupted one. While it runs, the `status` command it prints works with the token file it
//! wrote (owner-only); off a terminal it logs a line per run and generation, without colour codes.

use std::{
    io::BufRead,
    os::unix::fs::PermissionsExt,
    path::Path,
    process::{Command, Stdio},
    sync::mpsc,
    time::{Duration, Instant},
};

fn cli() -> std::path::PathBuf {
    evolve_tests::binary("evolve-cli")
}

/// A small experiment: a few seconds of evolution in the dev profile.
const SMALL_EXPERIMENT: &str = "\
[experiment.wall_seek]
population = 12
generations = 3
no_target = true
[experiment.corner_seek]
population = 12
generations = 3
selection_candidates = 4
selection_trials = 2
selection_finalists = 2
selection_final_trials = 2
foraging_duration_seconds = 20
[experiment.salience]
population = 6
generations = 2
trials_per_genome = 1
foraging_duration_seconds = 20
selection_candidates = 3
selection_trials = 2
selection_finalists = 2
selection_final_trials = 2
";

fn pipeline(out: &Path, config: &Path) -> Command {
    let mut command = Command::new(cli());
    command
        .args([
            "pipeline",
            "--workers",
            "2",
            "--comparison-seeds",
            "2",
            "--out",
        ])
        .arg(out)
        .arg("--config")
        .arg(config)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

/// Runs a pipeline to its end; returns what it wrote to standard error.
fn run_to_the_end(out: &Path, config: &Path) -> String {
    let output = pipeline(out, config).output().expect("pipeline starts");
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "pipeline failed: {stderr}");
    stderr
}

/// The token file beside the database is readable by its owner only.
fn token_file_is_owner_only(out: &Path) {
    let metadata = std::fs::metadata(out.join("token")).expect("OUT/token written");
    assert_eq!(metadata.permissions().mode() & 0o777, 0o600);
}

fn genome(out: &Path, behaviour: &str) -> evo::GenomeFile {
    evo::GenomeFile::read(&out.join("genomes").join(format!("{behaviour}.json")))
        .expect("genome file")
}

#[test]
fn the_pipeline_writes_everything_and_a_killed_one_resumes_to_the_same_result() {
    let root = tempfile::tempdir().expect("temp dir");
    let config = root.path().join("small.toml");
    std::fs::write(&config, SMALL_EXPERIMENT).expect("config written");

    let straight = root.path().join("straight");
    let log = run_to_the_end(&straight, &config);
    token_file_is_owner_only(&straight);
    // A line per run and generation (numbered from 0), and for each selection round.
    let lines: Vec<&str> = log
        .lines()
        .filter(|l| l.starts_with("evolve: run "))
        .collect();
    for (run, generations) in [(1, 3), (3, 3), (4, 2)] {
        for generation in 0..generations {
            let prefix = format!("evolve: run {run} ");
            let at = format!(": generation {generation}/{generations} running ");
            assert!(
                lines
                    .iter()
                    .any(|l| l.starts_with(&prefix) && l.contains(&at)),
                "no line for run {run}, generation {generation}:\n{log}"
            );
        }
        let round = format!("evolve: run {run} ");
        assert!(
            lines
                .iter()
                .any(|l| l.starts_with(&round) && l.contains(": selection round ")),
            "no line for run {run}'s selection round:\n{log}"
        );
    }
    assert!(lines.len() < 40, "more than a line per generation:\n{log}");
    let worker_log = std::fs::read_to_string(straight.join("logs/worker-0.log")).expect("log");
    for (what, text) in [("pipeline", &log), ("worker", &worker_log)] {
        assert!(
            !text.contains('\x1b'),
            "colour codes in the {what} log:\n{text}"
        );
    }
    for file in [
        "SUMMARY.md",
        "evolve.db",
        "genomes/wall-seek.json",
        "genomes/corner-seek.json",
        "genomes/cylinder-seek.json",
        "genomes/salience.json",
        "figures/fitness-wall-seek.png",
        "figures/fitness-corner-seek.png",
        "figures/fitness-salience.png",
        "figures/trajectory-wall-seek.png",
        "figures/trajectory-corner-seek.png",
        "figures/cylinder-seek-training.png",
        "forage-hand-picked/ethogram.png",
        "forage-hand-picked/table1.csv",
        "forage-tuned/table1.md",
        "forage-tuned/trace.csv",
        "comparison/comparison.png",
        "comparison/comparison.md",
    ] {
        assert!(straight.join(file).is_file(), "{file} missing");
    }

    // Kill a second pipeline once the coordinator has stored some work, then start it again.
    let resumed = root.path().join("resumed");
    let mut first = pipeline(&resumed, &config)
        .spawn()
        .expect("pipeline starts");
    let (line_tx, lines) = mpsc::channel();
    let stderr = std::io::BufReader::new(first.stderr.take().expect("stderr"));
    std::thread::spawn(move || {
        for line in stderr.lines().map_while(Result::ok) {
            let _ = line_tx.send(line);
        }
    });
    // The status command it prints, run as printed, while the pipeline runs.
    let printed = loop {
        let line = lines
            .recv_timeout(Duration::from_secs(60))
            .expect("the pipeline prints how to look in");
        if let Some((_, command)) = line.split_once("from another shell: evolve-cli ") {
            break command.to_owned();
        }
    };
    token_file_is_owner_only(&resumed);
    let status = Command::new(cli())
        .args(printed.split_whitespace())
        .env_remove("EVOLVE_TOKEN")
        .env_remove("EVOLVE_SERVER")
        .output()
        .expect("evolve-cli status runs");
    assert!(
        status.status.success(),
        "{printed}: {}",
        String::from_utf8_lossy(&status.stderr)
    );
    let shown = String::from_utf8_lossy(&status.stdout);
    assert!(
        shown.contains("wall-seek") && shown.contains("live workers"),
        "{shown}"
    );
    let deadline = Instant::now() + Duration::from_secs(60);
    let wal = resumed.join("evolve.db-wal");
    while !(wal.is_file() && wal.metadata().map_or(0, |m| m.len()) > 64 * 1024) {
        assert!(Instant::now() < deadline, "the pipeline stored nothing");
        if first.try_wait().expect("poll").is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = first.kill();
    let _ = first.wait();
    run_to_the_end(&resumed, &config);

    for behaviour in ["wall-seek", "corner-seek", "cylinder-seek", "salience"] {
        let (a, b) = (genome(&straight, behaviour), genome(&resumed, behaviour));
        assert_eq!(a.weights, b.weights, "{behaviour}: different best genome");
        assert_eq!(
            a.fitness.map(f64::to_bits),
            b.fitness.map(f64::to_bits),
            "{behaviour}: different fitness"
        );
    }
    let table = |dir: &Path| std::fs::read_to_string(dir.join("comparison/comparison.md")).unwrap();
    assert_eq!(table(&straight), table(&resumed));
}
