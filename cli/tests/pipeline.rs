//! `evolve-cli pipeline` end to end on a shrunk experiment: every output is written, and a
//! pipeline killed (`kill -9`) mid-run and started again ends with exactly the results of an
//! uninterrupted one.

use std::{
    path::Path,
    process::{Command, Stdio},
    time::{Duration, Instant},
};

const CLI: &str = env!("CARGO_BIN_EXE_evolve-cli");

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
    let mut command = Command::new(CLI);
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

fn run_to_the_end(out: &Path, config: &Path) {
    let output = pipeline(out, config).output().expect("pipeline starts");
    assert!(
        output.status.success(),
        "pipeline failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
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
    run_to_the_end(&straight, &config);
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
