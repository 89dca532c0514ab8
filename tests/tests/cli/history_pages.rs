//! A run too big for one message: 15 generations of 1000 corner-seek genomes (about 5 MB of
//! weights against the 4 MiB message limit). `GetRunHistory` pages its genomes, each page below the
//! limit, every genome once and in order, and `evolve-cli fetch-best --reevaluate` (which reads
//! every genome of the run) works on it.

use std::process::Command;

use prost::Message;
use proto::v1::{self as pb, user_service_client::UserServiceClient};

use super::server_commands::{Server, channel, evolve_with, start_server_with};

const POPULATION: u32 = 1000;
const GENERATIONS: u32 = 15;

fn start() -> Server {
    start_server_with(|config| config.create_default_experiment = false)
}

/// Evolves the run to its end with a trivial fitness (the weights' sum), as a worker would.
async fn evolve(url: &str, run_id: i64) {
    evolve_with(url, 500, |weights, _| weights.iter().sum::<f64>()).await;
    let mut users = UserServiceClient::new(channel(url).await);
    let run = users
        .list_runs(pb::ListRunsRequest {})
        .await
        .expect("runs")
        .into_inner()
        .runs
        .into_iter()
        .find(|run| run.run_id == run_id)
        .expect("the run");
    assert_eq!(run.state, pb::RunState::Finished as i32, "{run:?}");
}

#[test]
fn a_history_bigger_than_a_message_comes_in_pages_and_fetch_best_reads_it_all() {
    let coordinator = start();
    let url = coordinator.url.clone();
    let run_id = coordinator.runtime.block_on(async {
        let mut users = UserServiceClient::new(channel(&url).await);
        let run = users
            .create_run(pb::CreateRunRequest {
                name: "big".into(),
                parameters: Some(pb::RunParameters {
                    behaviour: pb::Behaviour::CornerSeek as i32,
                    population: POPULATION,
                    generations: GENERATIONS,
                    trials_per_genome: 1,
                    seed: 7,
                    ..Default::default()
                }),
            })
            .await
            .expect("create")
            .into_inner();
        evolve(&url, run.run_id).await;
        run.run_id
    });

    let pages = coordinator.runtime.block_on(async {
        let mut users = UserServiceClient::new(channel(&url).await);
        let mut pages = Vec::new();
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
            let next = page.next_genome_offset;
            pages.push(page);
            match next {
                Some(next) => offset = next,
                None => break pages,
            }
        }
    });
    assert!(pages.len() >= 2, "{} pages", pages.len());
    for page in &pages {
        assert!(
            page.encoded_len() < 4 * 1024 * 1024,
            "{}",
            page.encoded_len()
        );
    }
    assert_eq!(pages[0].generations.len(), GENERATIONS as usize);
    assert!(pages[1..].iter().all(|page| page.generations.is_empty()));
    let genomes: Vec<&pb::Genome> = pages.iter().flat_map(|page| &page.genomes).collect();
    assert_eq!(genomes.len(), (POPULATION * GENERATIONS) as usize);
    for (position, genome) in genomes.iter().enumerate() {
        let position = position as u32;
        assert_eq!(
            (genome.generation, genome.index),
            (position / POPULATION, position % POPULATION)
        );
    }

    // A page size asked for is honoured, and an offset past the end is an empty last page.
    let (small, past_end) = coordinator.runtime.block_on(async {
        let mut users = UserServiceClient::new(channel(&url).await);
        let mut request = pb::GetRunHistoryRequest {
            run_id,
            include_genomes: true,
            genome_offset: 10,
            max_genomes: 7,
        };
        let small = users.get_run_history(request).await.expect("small");
        request.genome_offset = u64::MAX;
        let past_end = users.get_run_history(request).await.expect("past the end");
        (small.into_inner(), past_end.into_inner())
    });
    assert_eq!(small.genomes.len(), 7);
    assert_eq!(small.genomes[0].index, 10);
    assert_eq!(small.next_genome_offset, Some(17));
    assert!(past_end.genomes.is_empty() && past_end.next_genome_offset.is_none());

    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("best.json");
    let output = Command::new(evolve_tests::binary("evolve-cli"))
        .args(["fetch-best", "--behaviour", "corner-seek", "--run"])
        .arg(run_id.to_string())
        .args(["--reevaluate", "1", "--candidates", "2", "--out"])
        .arg(&out)
        .env("EVOLVE_SERVER", &url)
        .env_remove("EVOLVE_TOKEN")
        .output()
        .expect("the binary runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("genome file")).expect("json");
    assert_eq!(file["run_id"], serde_json::json!(run_id), "{file}");
}
