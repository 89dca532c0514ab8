//! `evolve-cli export` against a real coordinator: a run bigger than one message (12
//! generations of 1000 corner-seek genomes, two trials each: about 5 MB with the weights
//! against the 4 MiB message limit) exported as CSV and as JSON lines, with and without the
//! weights, read back with the `csv` crate and `serde_json` and checked row by row against the
//! store's history (GetRunHistory); the stream's pages each stay below the limit; bad input
//! fails with what was wrong and writes no file.

use std::process::{Command, Output};

use prost::Message;
use proto::v1::{self as pb, user_service_client::UserServiceClient};

use super::server_commands::{channel, evolve_with, start_server_with};

const POPULATION: u32 = 1000;
const GENERATIONS: u32 = 12;
const TRIALS: u32 = 2;
const WEIGHTS: usize = 40;

/// A trial's fitness as this test's worker reports it: the weights' sum plus the trial's seed
/// as a fraction in [0, 1), so that the trials of one genome (their seeds differ) differ.
fn trial_fitness(weights: &[f64], seed: u64) -> f64 {
    weights.iter().sum::<f64>() + (seed >> 11) as f64 / (1u64 << 53) as f64
}

/// Every genome of the run as the store has it (GetRunHistory, page by page).
async fn stored_genomes(url: &str, run_id: i64) -> Vec<pb::Genome> {
    let mut users = UserServiceClient::new(channel(url).await);
    let mut genomes = Vec::new();
    let mut offset = 0;
    loop {
        let page = users
            .get_run_history(pb::GetRunHistoryRequest {
                run_id,
                include_genomes: true,
                genome_offset: offset,
                max_genomes: 0,
            })
            .await
            .expect("a page")
            .into_inner();
        genomes.extend(page.genomes);
        match page.next_genome_offset {
            Some(next) => offset = next,
            None => return genomes,
        }
    }
}

fn export(url: &str, args: &[&str]) -> Output {
    Command::new(evolve_tests::binary("evolve-cli"))
        .arg("export")
        .args(args)
        .env("EVOLVE_SERVER", url)
        .env_remove("EVOLVE_TOKEN")
        .output()
        .expect("the binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn succeeds(output: &Output) {
    assert!(output.status.success(), "{}", text(&output.stderr));
}

/// One exported individual, whatever the format.
#[derive(Debug, PartialEq)]
struct Row {
    generation: u32,
    index: u32,
    genome_id: i64,
    fitness: Option<f64>,
    trials: Vec<Option<f64>>,
    weights: Option<Vec<f64>>,
}

fn number(field: &str) -> Option<f64> {
    (!field.is_empty()).then(|| field.parse().expect("a number"))
}

fn rows_of_csv(bytes: &[u8], with_weights: bool) -> Vec<Row> {
    let mut reader = csv::Reader::from_reader(bytes);
    let header: Vec<String> = reader
        .headers()
        .expect("a header")
        .iter()
        .map(str::to_owned)
        .collect();
    let mut expected = vec![
        "generation",
        "index",
        "genome_id",
        "fitness",
        "trial_0",
        "trial_1",
    ]
    .into_iter()
    .map(str::to_owned)
    .collect::<Vec<_>>();
    if with_weights {
        expected.extend((0..WEIGHTS).map(|w| format!("weight_{w}")));
    }
    assert_eq!(header, expected);
    reader
        .records()
        .map(|record| {
            let record = record.expect("a record");
            Row {
                generation: record[0].parse().expect("generation"),
                index: record[1].parse().expect("index"),
                genome_id: record[2].parse().expect("genome id"),
                fitness: number(&record[3]),
                trials: (4..6).map(|t| number(&record[t])).collect(),
                weights: with_weights.then(|| {
                    (6..6 + WEIGHTS)
                        .map(|w| number(&record[w]).unwrap())
                        .collect()
                }),
            }
        })
        .collect()
}

fn rows_of_jsonl(text: &str) -> Vec<Row> {
    text.lines()
        .map(|line| {
            let value: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
            let floats = |key: &str| -> Option<Vec<Option<f64>>> {
                value.get(key).map(|array| {
                    array
                        .as_array()
                        .expect("an array")
                        .iter()
                        .map(serde_json::Value::as_f64)
                        .collect()
                })
            };
            Row {
                generation: value["generation"].as_u64().expect("generation") as u32,
                index: value["index"].as_u64().expect("index") as u32,
                genome_id: value["genome_id"].as_i64().expect("genome id"),
                fitness: value["fitness"].as_f64(),
                trials: floats("trials").expect("trials"),
                weights: floats("weights")
                    .map(|weights| weights.into_iter().map(Option::unwrap).collect()),
            }
        })
        .collect()
}

#[test]
fn an_export_streams_every_individual_of_a_run_bigger_than_a_message() {
    let coordinator = start_server_with(|config| config.create_default_experiment = false);
    let url = coordinator.url.clone();
    let run_id = coordinator.runtime.block_on(async {
        let mut users = UserServiceClient::new(channel(&url).await);
        let run = users
            .create_run(pb::CreateRunRequest {
                name: "export".into(),
                parameters: Some(pb::RunParameters {
                    behaviour: pb::Behaviour::CornerSeek as i32,
                    population: POPULATION,
                    generations: GENERATIONS,
                    trials_per_genome: TRIALS,
                    seed: 11,
                    ..Default::default()
                }),
            })
            .await
            .expect("create")
            .into_inner();
        evolve_with(&url, 1000, trial_fitness).await;
        run.run_id
    });
    let stored = coordinator.runtime.block_on(stored_genomes(&url, run_id));
    assert_eq!(stored.len(), (POPULATION * GENERATIONS) as usize);

    // The stream itself: more than one page of individuals, each page below the limit.
    let pages = coordinator.runtime.block_on(async {
        let mut users = UserServiceClient::new(channel(&url).await);
        let mut stream = users
            .export_run(pb::ExportRunRequest {
                run_id,
                include_weights: true,
            })
            .await
            .expect("export")
            .into_inner();
        let mut pages = Vec::new();
        while let Some(page) = stream.message().await.expect("a page") {
            pages.push(page);
        }
        pages
    });
    assert_eq!(pages[0].run.as_ref().map(|run| run.run_id), Some(run_id));
    let full_pages = pages.iter().filter(|page| !page.individuals.is_empty());
    assert!(full_pages.count() >= 2, "{} pages", pages.len());
    for page in &pages {
        assert!(
            page.encoded_len() < 4 * 1024 * 1024,
            "{}",
            page.encoded_len()
        );
    }

    let dir = tempfile::tempdir().expect("temp dir");
    let run = run_id.to_string();
    let csv_path = dir.path().join("run.csv");
    let with_weights_csv = export(
        &url,
        &[
            "--run",
            &run,
            "--format",
            "csv",
            "--genomes",
            "--out",
            csv_path.to_str().unwrap(),
        ],
    );
    succeeds(&with_weights_csv);
    assert!(
        text(&with_weights_csv.stderr).contains(&format!(
            "exported {} individuals of run {run_id}",
            POPULATION * GENERATIONS
        )),
        "{}",
        text(&with_weights_csv.stderr)
    );
    let csv_rows = rows_of_csv(&std::fs::read(&csv_path).expect("the CSV file"), true);
    let plain_csv = export(&url, &["--run", &run, "--format", "csv"]);
    succeeds(&plain_csv);
    let plain_csv_rows = rows_of_csv(&plain_csv.stdout, false);
    let jsonl = export(&url, &["--run", &run, "--format", "jsonl", "--genomes"]);
    succeeds(&jsonl);
    let jsonl_rows = rows_of_jsonl(&text(&jsonl.stdout));
    let plain_jsonl = export(&url, &["--run", &run, "--format", "jsonl"]);
    succeeds(&plain_jsonl);
    let plain_jsonl_rows = rows_of_jsonl(&text(&plain_jsonl.stdout));

    assert_eq!(csv_rows.len(), stored.len());
    for (row, genome) in csv_rows.iter().zip(&stored) {
        assert_eq!(
            (row.generation, row.index, row.genome_id),
            (genome.generation, genome.index, genome.genome_id)
        );
        // Bit for bit: the export writes each number in a form that reads back exactly.
        assert_eq!(
            row.fitness.map(f64::to_bits),
            genome.fitness.map(f64::to_bits)
        );
        assert_eq!(row.weights.as_deref(), Some(genome.weights.as_slice()));
        // Every trial is there, and the stored fitness is their mean in trial order.
        let trials: Vec<f64> = row
            .trials
            .iter()
            .map(|t| t.expect("a done trial"))
            .collect();
        assert_eq!(trials.len(), TRIALS as usize);
        let mean = trials.iter().sum::<f64>() / trials.len() as f64;
        assert_eq!(Some(mean), genome.fitness, "genome {}", genome.genome_id);
        assert_ne!(trials[0], trials[1], "genome {}", genome.genome_id);
    }
    assert_eq!(jsonl_rows, csv_rows);
    let without_weights = |rows: &[Row]| -> Vec<Row> {
        rows.iter()
            .map(|row| Row {
                weights: None,
                trials: row.trials.clone(),
                ..*row
            })
            .collect()
    };
    assert_eq!(plain_csv_rows, without_weights(&csv_rows));
    assert_eq!(plain_jsonl_rows, without_weights(&csv_rows));

    // Bad input: a precise error, and no file written.
    let absent = dir.path().join("absent.csv");
    let absent_arg = absent.to_str().unwrap();
    let unknown = export(
        &url,
        &["--run", "999", "--format", "csv", "--out", absent_arg],
    );
    assert_eq!(unknown.status.code(), Some(1), "{}", text(&unknown.stderr));
    assert!(
        text(&unknown.stderr).contains(&format!("no run 999 on {url}")),
        "{}",
        text(&unknown.stderr)
    );
    let negative = export(
        &url,
        &["--run", "-3", "--format", "csv", "--out", absent_arg],
    );
    assert_eq!(
        negative.status.code(),
        Some(2),
        "{}",
        text(&negative.stderr)
    );
    assert!(
        text(&negative.stderr).contains("invalid value '-3' for '--run <ID>'"),
        "{}",
        text(&negative.stderr)
    );
    let format = export(
        &url,
        &["--run", &run, "--format", "xml", "--out", absent_arg],
    );
    assert_eq!(format.status.code(), Some(2), "{}", text(&format.stderr));
    assert!(
        text(&format.stderr).contains("invalid value 'xml' for '--format <FORMAT>'")
            && text(&format.stderr).contains("[possible values: csv, jsonl]"),
        "{}",
        text(&format.stderr)
    );
    assert!(!absent.exists());
}
