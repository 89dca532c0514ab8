//! The whole default experiment, shrunk, through the real binaries: wall-seek evolves,
//! cylinder-seek is trained on the server, corner-seek evolves on two islands and chooses its
//! output in foraging trials, then the salience run's foraging jobs run on workers that start in
//! an empty folder and hold no files: every job carries its genomes. The
//! stored foraging summaries and fitness are checked against a local foraging run of the same
//! genomes and seed.

use std::time::Duration;

use evolve_tests::{ServerOptions, ServerProcess, Store, WorkerProcess, wait_for};
use proto::v1::{Behaviour, GetBestGenomeRequest, GetRunHistoryRequest, ListRunsRequest, RunState};

const CONFIG: &str = r#"
[experiment.wall_seek]
population = 6
generations = 2
trials_per_genome = 1
control_steps = 300
no_target = true

[experiment.corner_seek]
population = 6
generations = 2
trials_per_genome = 1
control_steps = 300
islands = 2
selection_candidates = 2
selection_trials = 1
selection_finalists = 2
selection_final_trials = 1
foraging_duration_seconds = 6.0

[experiment.salience]
population = 4
generations = 2
trials_per_genome = 1
foraging_duration_seconds = 6.0
selection_candidates = 2
selection_trials = 1
selection_finalists = 2
selection_final_trials = 1
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foraging_jobs_carry_everything_a_worker_needs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let config_path = dir.path().join("experiment.toml");
    std::fs::write(&config_path, CONFIG).expect("write config");
    let options = ServerOptions {
        empty: false,
        lease_seconds: 5,
        extra_args: vec!["--config".to_owned(), config_path.display().to_string()],
        ..ServerOptions::default()
    };
    let server = ServerProcess::start(dir.path(), options)
        .await
        .expect("server");
    let empty = tempfile::tempdir().expect("an empty working folder");
    let mut workers: Vec<WorkerProcess> = (0..2)
        .map(|i| {
            WorkerProcess::start_in(
                &server,
                1,
                dir.path().join(format!("worker{i}.log")),
                empty.path(),
            )
            .expect("worker")
        })
        .collect();
    let mut client = server.user_client().await.expect("client");
    let runs = wait_for("every run to finish", Duration::from_secs(120), || {
        let mut client = client.clone();
        async move {
            let runs = client
                .list_runs(ListRunsRequest {})
                .await
                .ok()?
                .into_inner()
                .runs;
            let all_done =
                runs.len() >= 4 && runs.iter().all(|r| r.state == RunState::Finished as i32);
            all_done.then_some(runs)
        }
    })
    .await
    .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
    let run_of = |behaviour: Behaviour| {
        runs.iter()
            .find(|r| {
                r.parameters
                    .as_ref()
                    .is_some_and(|p| p.behaviour == behaviour as i32)
            })
            .unwrap_or_else(|| panic!("a {behaviour:?} run"))
    };
    let salience = run_of(Behaviour::Salience);
    // Two generations of 4, the selection round (2 candidates × 1 held-out trial), the final
    // (2 × 1 more).
    assert_eq!(salience.jobs_done, 4 * 2 + 2 + 2);
    let corner = run_of(Behaviour::CornerSeek);
    // Two islands of 6 for two generations, then 2 candidates in one foraging trial each, and
    // the final's one more each.
    assert_eq!(corner.jobs_done, 2 * 6 * 2 + 2 + 2);
    assert_eq!(corner.evolved_generations, 2);
    assert!(corner.selection_round && corner.output_genome_id.is_some());
    assert_eq!(
        std::fs::read_dir(empty.path()).expect("folder").count(),
        0,
        "workers wrote no files"
    );

    // Replay the best salience genome locally with the behaviour genomes the jobs carried.
    let best = client
        .get_best_genome(GetBestGenomeRequest {
            behaviour: Behaviour::Salience as i32,
            run_id: salience.run_id,
        })
        .await
        .expect("best salience genome")
        .into_inner();
    assert_eq!(best.weights.len(), 25);
    assert_eq!(Some(best.genome_id), salience.output_genome_id);
    let history = client
        .get_run_history(GetRunHistoryRequest {
            run_id: salience.run_id,
            include_genomes: true,
            ..Default::default()
        })
        .await
        .expect("history")
        .into_inner();
    assert_eq!(history.genomes.len(), 8);
    let store = Store::open(&server.db_path).await.expect("store");
    let jobs = store.jobs(salience.run_id).await.expect("jobs");
    assert!(
        jobs.iter()
            .all(|j| j.state == "done" && j.fitness.is_some_and(f64::is_finite))
    );
    let ids = store
        .behaviour_genome_ids(salience.run_id)
        .await
        .expect("behaviour genomes");
    let mut carried = Vec::new();
    for id in ids {
        let id = id.expect("the salience run records the genomes its jobs carry");
        carried.push(store.genome_weights(id).await.expect("weights"));
    }
    let job = jobs
        .iter()
        .find(|j| j.genome_id == best.genome_id)
        .expect("the best genome's job");
    let network = |weights: &[f64]| brain::Mlp::from_weights(weights).expect("40 weights");
    let mut config = forage::ForagingConfig::new(
        network(&carried[0]),
        network(&carried[1]),
        network(&carried[2]),
    );
    config.salience = brain::SalienceWeights::from_genome(&best.weights).expect("25 weights");
    config.seed = job.seed;
    config.duration_seconds = 6.0;
    let report = forage::try_run_foraging(&config).expect("foraging runs");
    assert_eq!(
        Some(report.fitness.to_bits()),
        job.fitness.map(f64::to_bits),
        "the stored foraging fitness is the local run's"
    );
    assert_eq!(store.integrity_check().await.expect("integrity"), "ok");
    store.close().await;
    for worker in &mut workers {
        worker.stop_cleanly().await;
    }
}
