//! The `evolve-cli` binary from the outside: flags, messages, exit codes and outputs.

use std::process::{Command, Output};

use evo::{Behaviour, GenomeFile};

fn cli(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_evolve-cli"))
        .args(args)
        .env_remove("EVOLVE_SERVER")
        .env_remove("EVOLVE_TOKEN")
        .output()
        .expect("the binary runs")
}

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn help_lists_the_commands() {
    let output = cli(&["--help"]);
    assert!(output.status.success());
    let text = stdout(&output);
    for command in [
        "replay",
        "bench",
        "bg",
        "fetch-best",
        "status",
        "watch",
        "runs",
    ] {
        assert!(
            text.contains(command),
            "--help does not mention {command}:\n{text}"
        );
    }
}

#[test]
fn an_unknown_flag_is_a_usage_error() {
    let output = cli(&["bg", "--saliences", "0.1", "--no-such-flag"]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(stderr(&output).contains("--no-such-flag"));
}

#[test]
fn replay_of_a_missing_genome_file_fails_with_its_name() {
    let output = cli(&[
        "replay",
        "--behaviour",
        "wall-seek",
        "--genome",
        "/nonexistent/genome.json",
        "--seed",
        "1",
    ]);
    assert_eq!(output.status.code(), Some(1));
    let message = stderr(&output);
    assert!(message.contains("/nonexistent/genome.json"), "{message}");
    assert_eq!(
        message.trim().lines().count(),
        1,
        "one-line message expected: {message}"
    );
}

#[test]
fn a_broken_genome_file_is_rejected_clearly() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("short.json");
    std::fs::write(&path, r#"{"behaviour":"wall-seek","weights":[1.0,2.0]}"#).expect("write");
    let path = path.to_str().expect("utf-8 path");
    let output = cli(&[
        "replay",
        "--behaviour",
        "wall-seek",
        "--genome",
        path,
        "--seed",
        "1",
    ]);
    assert_eq!(output.status.code(), Some(1));
    let message = stderr(&output);
    assert!(
        message.contains("40") && message.contains("found 2"),
        "{message}"
    );
}

#[test]
fn bg_prints_the_spec_check_values() {
    let output = cli(&["bg", "--saliences", "0.4,0.6,0,0,0", "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report: serde_json::Value = serde_json::from_str(&stdout(&output)).expect("JSON");
    let gpi: Vec<f64> = report["outputs"]["gpi"]
        .as_array()
        .expect("gpi array")
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect();
    let expected = [0.2335, 0.0415, 0.4775, 0.4775, 0.4775];
    assert_eq!(gpi.len(), 5);
    for (got, want) in gpi.iter().zip(expected) {
        assert!((got - want).abs() < 5e-4, "GPi {gpi:?} vs {expected:?}");
    }
}

#[test]
fn number_and_list_flags_take_negative_values() {
    let output = cli(&[
        "bg",
        "--saliences",
        "-0.3,0.5,0,0,0",
        "--dopamine",
        "-0.2",
        "--steps",
        "30",
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report: serde_json::Value = serde_json::from_str(&stdout(&output)).expect("JSON");
    assert_eq!(
        report["saliences"],
        serde_json::json!([-0.3, 0.5, 0.0, 0.0, 0.0])
    );
    assert_eq!(report["dopamine"], serde_json::json!(-0.2));
    // A negative value the command refuses is its own message, not clap's "unexpected argument".
    let output = cli(&["bg", "--saliences", "0.4,0.6", "--dt", "-0.1"]);
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("--dt must be a positive number"),
        "{}",
        stderr(&output)
    );
    let output = cli(&[
        "fetch-best",
        "--behaviour",
        "wall-seek",
        "--first-seed",
        "-1",
    ]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("invalid value '-1' for '--first-seed"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn a_closed_standard_output_ends_the_command_quietly() {
    use std::io::Read;
    let mut child = Command::new(env!("CARGO_BIN_EXE_evolve-cli"))
        .args(["bg", "--saliences", "0.4,0.6,0,0,0", "--trace"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let mut first = [0u8; 16];
    child
        .stdout
        .take()
        .expect("stdout")
        .read_exact(&mut first)
        .expect("a first line");
    let status = child.wait().expect("exits");
    let mut message = String::new();
    child
        .stderr
        .take()
        .expect("stderr")
        .read_to_string(&mut message)
        .expect("stderr");
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(libc::SIGPIPE), "{status}: {message}");
    assert_eq!(message, "");
}

#[test]
fn bg_sweep_draws_the_map() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("map.png");
    let output = cli(&[
        "bg",
        "sweep",
        "--out",
        path.to_str().expect("utf-8"),
        "--steps",
        "150",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(std::fs::metadata(&path).expect("PNG written").len() > 1000);
}

#[test]
fn replay_twice_gives_identical_output_and_a_plot() {
    let dir = tempfile::tempdir().expect("temp dir");
    let genome = dir.path().join("avoider.json");
    GenomeFile::new(
        Behaviour::WallSeek,
        forage::reference_controllers::wall_avoider_weights().to_vec(),
    )
    .write(&genome)
    .expect("write genome");
    let plot = dir.path().join("trajectory.png");
    let args = [
        "replay",
        "--behaviour",
        "wall-seek",
        "--genome",
        genome.to_str().expect("utf-8"),
        "--seed",
        "11",
        "--json",
    ];
    let first = cli(&args);
    assert!(first.status.success(), "{}", stderr(&first));
    let mut with_plot = args.to_vec();
    with_plot.extend(["--plot", plot.to_str().expect("utf-8")]);
    let second = cli(&with_plot);
    assert!(second.status.success(), "{}", stderr(&second));
    assert_eq!(stdout(&first), stdout(&second));
    let report: serde_json::Value = serde_json::from_str(&stdout(&first)).expect("JSON");
    assert_eq!(report["steps"], 3000);
    assert!(report["fitness"].as_f64().expect("fitness") > 0.0);
    assert!(std::fs::metadata(&plot).expect("plot written").len() > 1000);
    // A title of one's own draws the same trial under it; without a plot it is a usage error.
    let titled = dir.path().join("titled.png");
    let mut with_title = args.to_vec();
    with_title.extend([
        "--plot",
        titled.to_str().expect("utf-8"),
        "--title",
        "the avoider, seed 11",
    ]);
    let third = cli(&with_title);
    assert!(third.status.success(), "{}", stderr(&third));
    assert_eq!(stdout(&first), stdout(&third));
    let default_png = std::fs::read(&plot).expect("plot");
    let titled_png = std::fs::read(&titled).expect("titled plot");
    assert!(titled_png.len() > 1000 && titled_png != default_png);
    let mut title_only = args.to_vec();
    title_only.extend(["--title", "no plot"]);
    assert_eq!(cli(&title_only).status.code(), Some(2));
}

#[test]
fn an_unreachable_server_is_named_in_the_message() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("address")
        .port();
    let url = format!("http://127.0.0.1:{port}");
    let output = cli(&["fetch-best", "--behaviour", "corner-seek", "--server", &url]);
    assert_eq!(output.status.code(), Some(1));
    assert!(stderr(&output).contains(&url), "{}", stderr(&output));
}

#[test]
fn forage_writes_every_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let output = cli(&[
        "forage",
        "--out",
        out.to_str().expect("utf-8"),
        "--duration",
        "30",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    for name in [
        "ethogram.png",
        "salience.png",
        "trajectory.png",
        "table1.md",
        "table1.csv",
        "trace.csv",
    ] {
        let size = std::fs::metadata(out.join(name))
            .map(|m| m.len())
            .unwrap_or(0);
        assert!(size > 100, "{name} missing or empty");
    }
    let trace = std::fs::read_to_string(out.join("trace.csv")).expect("trace");
    assert_eq!(
        trace.lines().count(),
        1 + 30 * 150,
        "one header and one line per step"
    );
    let text = stdout(&output);
    assert!(
        text.contains("Cylinder-seek") && text.contains("Total"),
        "{text}"
    );
}

#[test]
fn forage_rejects_a_genome_of_the_wrong_behaviour() {
    let dir = tempfile::tempdir().expect("temp dir");
    let genome = dir.path().join("salience.json");
    GenomeFile::new(Behaviour::Salience, vec![0.0; 25])
        .write(&genome)
        .expect("write");
    let output = cli(&[
        "forage",
        "--wall-seek",
        genome.to_str().expect("utf-8"),
        "--out",
        dir.path().to_str().expect("utf-8"),
    ]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("expected wall-seek"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn forage_compare_writes_the_figure_and_the_table() {
    let dir = tempfile::tempdir().expect("temp dir");
    let tuned = dir.path().join("tuned.json");
    std::fs::write(&tuned, brain::SalienceWeights::hand_picked().to_json()).expect("write");
    let out = dir.path().join("compare");
    let output = cli(&[
        "forage",
        "compare",
        "--tuned",
        tuned.to_str().expect("utf-8"),
        "--seeds",
        "2",
        "--duration",
        "10",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        std::fs::metadata(out.join("comparison.png"))
            .expect("figure")
            .len()
            > 1000
    );
    let text = stdout(&output);
    assert!(
        text.contains("cylinders deposited") && text.contains("fitness"),
        "{text}"
    );
    // The same weights on the same seeds: identical results, so not "better".
    assert!(text.contains("NOT better"), "{text}");
}

#[test]
fn forage_seeds_prints_the_averages() {
    let dir = tempfile::tempdir().expect("temp dir");
    let output = cli(&[
        "forage",
        "seeds",
        "--seeds",
        "2",
        "--duration",
        "5",
        "--out",
        dir.path().to_str().expect("utf-8"),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stdout(&output).contains("Over 2 seeds"),
        "{}",
        stdout(&output)
    );
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    assert_eq!(summary["seeds"], serde_json::json!([1, 2]));
}

#[test]
fn plot_training_draws_the_error_curve_and_writes_the_network() {
    let dir = tempfile::tempdir().expect("temp dir");
    let png = dir.path().join("training.png");
    let genome = dir.path().join("cylinder-seek.json");
    let output = cli(&[
        "plot",
        "training",
        "--out",
        png.to_str().expect("utf-8"),
        "--genome-out",
        genome.to_str().expect("utf-8"),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stdout(&output).contains("below 0.02"),
        "{}",
        stdout(&output)
    );
    assert!(std::fs::metadata(&png).expect("figure").len() > 1000);
    let file = GenomeFile::read_expecting(&genome, Behaviour::CylinderSeek).expect("genome");
    assert_eq!(file.weights.len(), 40);
}

#[test]
fn bg_accepts_negative_saliences_and_selects_the_strongest() {
    let output = cli(&["bg", "--saliences", "0.6,0,0.9,0.2,-1.5", "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report: serde_json::Value = serde_json::from_str(&stdout(&output)).expect("JSON");
    assert_eq!(report["outputs"]["gpi"][2].as_f64(), Some(0.0), "{report}");
    assert_eq!(report["selected"], serde_json::json!([2]));
}

#[test]
fn forage_takes_a_salience_genome_file_and_rejects_a_broken_one() {
    let dir = tempfile::tempdir().expect("temp dir");
    let weights = dir.path().join("weights.json");
    GenomeFile::new(
        Behaviour::Salience,
        brain::SalienceWeights::hand_picked().to_genome().to_vec(),
    )
    .write(&weights)
    .expect("write");
    let out = dir.path().join("run");
    let args = |weights: &std::path::Path| {
        cli(&[
            "forage",
            "--weights",
            weights.to_str().expect("utf-8"),
            "--duration",
            "2",
            "--out",
            out.to_str().expect("utf-8"),
        ])
    };
    let output = args(&weights);
    assert!(output.status.success(), "{}", stderr(&output));
    let broken = dir.path().join("broken.json");
    std::fs::write(&broken, "{\"weights\": [1, 2").expect("write");
    let output = args(&broken);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("broken.json"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn bench_times_every_kind_of_run_and_the_floor() {
    let output = cli(&["bench", "--trials", "1", "--steps", "60", "--batch", "2"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = stdout(&output);
    for row in [
        "wall-seek trial, full stepping",
        "corner-seek trials, batched by 2",
        "corner-seek bare rapier loop",
        "foraging run, fast stepping",
        "rapier's floor, robots sliding along a wall",
        "us per robot-step 2 in one world",
        "ms at any batch size",
    ] {
        assert!(text.contains(row), "bench does not print {row:?}:\n{text}");
    }
    let zero = cli(&["bench", "--batch", "0"]);
    assert!(!zero.status.success());
    assert!(stderr(&zero).contains("--batch"), "{}", stderr(&zero));
}
