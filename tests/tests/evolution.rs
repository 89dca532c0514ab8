//! End to end with the real binaries: a small wall-seek evolution on two worker processes; the
//! best genome (from the server and from `evolve-cli fetch-best`) replays locally to its stored
//! fitness bit for bit; a worker killed with SIGKILL mid-generation and a server killed and
//! restarted do not stop the run, and no job is counted twice; `evolve-cli watch` follows the
//! run through the restart.

use std::{process::Stdio, time::Duration};

use brain::mlp::Mlp;
use evolve_tests::{
    ServerOptions, ServerProcess, Store, TEST_TOKEN, WorkerProcess, check_jobs_and_fitness, cli,
    create_run, server_with_run, small_run, wait_finished, wait_jobs_done,
};
use proto::v1::{Behaviour, Genome, GetBestGenomeRequest, GetStatusRequest, RunParameters};
use sim::{TrialBehaviour, TrialOptions};

/// The fitness a genome gets when replayed locally: its trials with the run engine's seeds
/// (`evo::run::job_seed`), averaged as the engine does (`evo::run::genome_fitness`).
fn replayed_fitness(genome: &Genome, parameters: &RunParameters) -> f64 {
    let controller = Mlp::from_weights(&genome.weights).expect("40 weights");
    let options = TrialOptions {
        control_steps: parameters.control_steps,
        ..TrialOptions::default()
    };
    let trials: Vec<f64> = (0..parameters.trials_per_genome)
        .map(|trial| {
            let seed = evo::run::job_seed(parameters.seed, genome.generation, genome.index, trial);
            sim::run_trial(TrialBehaviour::WallSeek, &controller, seed, &options)
                .expect("trial runs")
                .fitness
        })
        .collect();
    evo::run::genome_fitness(&trials)
}

/// `evolve-cli fetch-best --behaviour wall-seek --run RUN [extra] --out OUT`: the genome file it
/// wrote and what it printed on standard error.
async fn fetch_best_with_log(
    server: &ServerProcess,
    run: &str,
    extra: &[&str],
    out: &std::path::Path,
) -> (evo::GenomeFile, String) {
    let mut args = vec!["fetch-best", "--behaviour", "wall-seek", "--run", run];
    args.extend_from_slice(extra);
    args.extend(["--out", out.to_str().unwrap()]);
    let output = cli(Some(server), &args).await.expect("evolve-cli runs");
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(
        output.status.success(),
        "fetch-best {extra:?} failed: {stderr}"
    );
    (evo::GenomeFile::read(out).expect("a genome file"), stderr)
}

async fn fetch_best(
    server: &ServerProcess,
    run: &str,
    extra: &[&str],
    out: &std::path::Path,
) -> evo::GenomeFile {
    fetch_best_with_log(server, run, extra, out).await.0
}

async fn check_store(server: &ServerProcess, run_id: i64, trials: i64, expected_jobs: usize) {
    let store = Store::open(&server.db_path).await.expect("open store");
    let jobs = store.jobs(run_id).await.expect("jobs");
    let genomes = store.genomes(run_id).await.expect("genomes");
    let count = check_jobs_and_fitness(&jobs, &genomes, trials).expect("bookkeeping");
    assert_eq!(count, expected_jobs);
    assert_eq!(
        store.integrity_check().await.expect("integrity check"),
        "ok"
    );
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_workers_evolve_wall_seek_and_the_best_genome_replays_bit_for_bit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let parameters = small_run(Behaviour::WallSeek, 12, 3, 2, 400, 2024);
    let (server, run) = server_with_run(dir.path(), "wall-seek e2e", parameters).await;
    let mut client = server.user_client().await.expect("client");
    let mut workers: Vec<WorkerProcess> = (0..2)
        .map(|i| {
            WorkerProcess::start(&server, 1, dir.path().join(format!("worker{i}.log")))
                .expect("worker")
        })
        .collect();
    let finished = wait_finished(&server.client_config(), run.run_id, Duration::from_secs(90))
        .await
        .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
    assert_eq!(finished.jobs_done, 12 * 3 * 2);
    let parameters = finished.parameters.expect("parameters");

    let best = client
        .get_best_genome(GetBestGenomeRequest {
            behaviour: Behaviour::WallSeek as i32,
            run_id: run.run_id,
        })
        .await
        .expect("best genome")
        .into_inner();
    let stored = best.fitness.expect("the best genome has a fitness");
    let replayed = replayed_fitness(&best, &parameters);
    assert_eq!(
        replayed.to_bits(),
        stored.to_bits(),
        "replayed {replayed}, stored {stored}"
    );

    // The same genome through the command line's genome file.
    let out = dir.path().join("best.json");
    let run_flag = run.run_id.to_string();
    let file = fetch_best(&server, &run_flag, &[], &out).await;
    let file_bits: Vec<u64> = file.weights.iter().map(|w| w.to_bits()).collect();
    let best_bits: Vec<u64> = best.weights.iter().map(|w| w.to_bits()).collect();
    assert_eq!(
        file_bits, best_bits,
        "the genome file holds the exact weights"
    );
    let from_file = Genome {
        weights: file.weights.clone(),
        ..best.clone()
    };
    assert_eq!(
        replayed_fitness(&from_file, &parameters).to_bits(),
        stored.to_bits()
    );

    // `--reevaluate`: of the 3 best distinct genomes by stored fitness, the one with the best
    // mean on held-out seeds 500 and 501, as computed here from the store.
    let robust_out = dir.path().join("robust.json");
    let extra = [
        "--reevaluate",
        "2",
        "--candidates",
        "3",
        "--first-seed",
        "500",
    ];
    let (robust, stderr) = fetch_best_with_log(&server, &run_flag, &extra, &robust_out).await;
    let store = Store::open(&server.db_path).await.expect("open store");
    let mut genomes = store.genomes(run.run_id).await.expect("genomes");
    store.close().await;
    genomes.retain(|g| g.fitness.is_some());
    genomes.sort_by(|a, b| {
        b.fitness
            .unwrap()
            .total_cmp(&a.fitness.unwrap())
            .then(a.generation.cmp(&b.generation))
            .then(a.genome_id.cmp(&b.genome_id))
    });
    let mut seen = std::collections::BTreeSet::new();
    genomes.retain(|g| seen.insert(g.weights.iter().map(|w| w.to_bits()).collect::<Vec<_>>()));
    let options = TrialOptions {
        control_steps: parameters.control_steps,
        ..TrialOptions::default()
    };
    let held_out_mean = |weights: &[f64]| {
        let controller = Mlp::from_weights(weights).expect("40 weights");
        [500, 501]
            .iter()
            .map(|&seed| {
                sim::run_trial(TrialBehaviour::WallSeek, &controller, seed, &options)
                    .expect("trial")
                    .fitness
            })
            .sum::<f64>()
            / 2.0
    };
    // Best held-out mean; ties go to the higher stored fitness, then to the earlier candidate.
    let computed: Vec<(i64, f64, f64)> = genomes
        .iter()
        .take(3)
        .map(|g| (g.genome_id, held_out_mean(&g.weights), g.fitness.unwrap()))
        .collect();
    let expected = computed
        .iter()
        .copied()
        .reduce(|best, next| {
            if next.1 > best.1 || (next.1 == best.1 && next.2 > best.2) {
                next
            } else {
                best
            }
        })
        .expect("three candidates");
    assert_eq!(robust.genome_id, Some(expected.0), "{computed:?}\n{stderr}");
    let chosen = genomes.iter().find(|g| g.genome_id == expected.0).unwrap();
    assert_eq!(robust.weights, chosen.weights);
    assert_eq!(robust.fitness, chosen.fitness);
    assert!(
        robust
            .note
            .as_deref()
            .is_some_and(|note| note.contains(&format!("mean fitness {:.4}", expected.1))),
        "{:?}",
        robust.note
    );

    check_store(&server, run.run_id, 2, 12 * 3 * 2).await;
    for worker in &mut workers {
        worker.stop_cleanly().await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_killed_mid_generation_does_not_stop_the_run_nor_count_a_job_twice() {
    let dir = tempfile::tempdir().expect("temp dir");
    let options = ServerOptions {
        lease_seconds: 2,
        ..ServerOptions::default()
    };
    let server = ServerProcess::start(dir.path(), options)
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let parameters = small_run(Behaviour::WallSeek, 60, 3, 1, 3000, 7);
    let run = create_run(&mut client, "kill a worker", parameters)
        .await
        .expect("run created");
    // The victim works alone at first, so the leases held at the kill are its own.
    let mut victim =
        WorkerProcess::start(&server, 1, dir.path().join("victim.log")).expect("worker");
    let config = server.client_config();
    wait_jobs_done(&config, run.run_id, 3, Duration::from_secs(60))
        .await
        .expect("progress");
    let status = client
        .get_status(GetStatusRequest {})
        .await
        .expect("status")
        .into_inner();
    victim.kill9();
    let held: u32 = status.workers.iter().map(|w| w.jobs_held).sum();
    let at_kill = status
        .runs
        .iter()
        .find(|r| r.run_id == run.run_id)
        .expect("the run");
    assert!(held > 0, "the victim held leases when it was killed");
    assert_eq!(at_kill.generation, 0, "killed in the first generation");
    assert!(at_kill.generation_jobs_done < at_kill.generation_jobs_total);
    let mut survivor =
        WorkerProcess::start(&server, 1, dir.path().join("survivor.log")).expect("worker");
    let finished = wait_finished(&config, run.run_id, Duration::from_secs(90))
        .await
        .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
    assert_eq!(finished.jobs_done, 60 * 3);
    check_store(&server, run.run_id, 1, 60 * 3).await;
    let status = survivor
        .terminate(Duration::from_secs(20))
        .await
        .expect("worker exits");
    assert!(status.success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_killed_and_restarted_resumes_the_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let options = ServerOptions {
        lease_seconds: 2,
        ..ServerOptions::default()
    };
    let mut server = ServerProcess::start(dir.path(), options)
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let parameters = small_run(Behaviour::WallSeek, 16, 4, 1, 1500, 99);
    let run = create_run(&mut client, "kill the server", parameters)
        .await
        .expect("run created");
    drop(client);
    // `evolve-cli watch` follows the run through the restart. Not a terminal: one line per event
    // on standard output.
    let watch = tokio::process::Command::new(evolve_tests::binary("evolve-cli"))
        .args(["watch", "--server", &server.url(), "--token", TEST_TOKEN])
        .env_remove("EVOLVE_SERVER")
        .env_remove("EVOLVE_TOKEN")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("evolve-cli watch starts");
    let mut workers: Vec<WorkerProcess> = (0..2)
        .map(|i| {
            WorkerProcess::start(&server, 1, dir.path().join(format!("worker{i}.log")))
                .expect("worker")
        })
        .collect();
    let config = server.client_config();
    // Kill it in the middle of the second generation.
    wait_jobs_done(&config, run.run_id, 16 + 5, Duration::from_secs(60))
        .await
        .expect("progress");
    server.kill9();
    tokio::time::sleep(Duration::from_millis(500)).await;
    for worker in &mut workers {
        assert!(
            !worker.has_exited(),
            "workers wait for the server; log:\n{}",
            worker.log()
        );
    }
    server.restart().await.expect("server restarts");
    let finished = wait_finished(&config, run.run_id, Duration::from_secs(90))
        .await
        .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
    assert_eq!(finished.jobs_done, 16 * 4);
    check_store(&server, run.run_id, 1, 16 * 4).await;

    let output = tokio::time::timeout(Duration::from_secs(30), watch.wait_with_output())
        .await
        .expect("watch ends once the run has finished")
        .expect("watch's output");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "watch failed: {stderr}");
    assert!(
        stderr.contains("opening it again"),
        "watch did not see its stream break: {stderr}"
    );
    assert!(
        stdout.trim_end().ends_with("every run has finished"),
        "watch stopped before the end: {stdout}"
    );
    for worker in &mut workers {
        worker.stop_cleanly().await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_stopped_with_sigterm_hands_its_jobs_back_at_once() {
    let dir = tempfile::tempdir().expect("temp dir");
    // Leases long enough that only a release (not an expiry) lets the run finish in time.
    let options = ServerOptions {
        lease_seconds: 60,
        ..ServerOptions::default()
    };
    let server = ServerProcess::start(dir.path(), options)
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    let parameters = small_run(Behaviour::WallSeek, 40, 2, 1, 3000, 21);
    let run = create_run(&mut client, "sigterm", parameters)
        .await
        .expect("run created");
    let mut leaving = WorkerProcess::start_with(
        &server,
        1,
        dir.path().join("leaving.log"),
        &["--batch", "8"],
    )
    .expect("worker");
    let config = server.client_config();
    wait_jobs_done(&config, run.run_id, 2, Duration::from_secs(60))
        .await
        .expect("progress");
    leaving.stop_cleanly().await;
    let after = client
        .get_status(GetStatusRequest {})
        .await
        .expect("status")
        .into_inner();
    let held: u32 = after.workers.iter().map(|w| w.jobs_held).sum();
    assert_eq!(
        held,
        0,
        "the stopped worker holds nothing; log:\n{}",
        leaving.log()
    );
    assert!(leaving.log().contains("handing back"), "{}", leaving.log());
    let mut other = WorkerProcess::start(&server, 2, dir.path().join("other.log")).expect("worker");
    let finished = wait_finished(&config, run.run_id, Duration::from_secs(30))
        .await
        .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.log()));
    assert_eq!(finished.jobs_done, 80);
    check_store(&server, run.run_id, 1, 80).await;
    let status = other
        .terminate(Duration::from_secs(20))
        .await
        .expect("worker exits");
    assert!(status.success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heartbeats_keep_the_leases_of_trials_longer_than_a_lease() {
    let dir = tempfile::tempdir().expect("temp dir");
    let options = ServerOptions {
        lease_seconds: 1,
        ..ServerOptions::default()
    };
    let server = ServerProcess::start(dir.path(), options)
        .await
        .expect("server");
    let mut client = server.user_client().await.expect("client");
    // About 1.5 s of simulation per trial, longer than the 1 s lease.
    let parameters = small_run(Behaviour::WallSeek, 4, 1, 1, 450_000, 5);
    let run = create_run(&mut client, "long trials", parameters)
        .await
        .expect("run created");
    let mut worker =
        WorkerProcess::start(&server, 2, dir.path().join("worker.log")).expect("worker");
    let finished = wait_finished(&server.client_config(), run.run_id, Duration::from_secs(60))
        .await
        .unwrap_or_else(|e| panic!("{e}\nworker log:\n{}", worker.log()));
    assert_eq!(finished.jobs_done, 4);
    let log = worker.log();
    assert!(!log.contains("dropping"), "no lease was lost: {log}");
    check_store(&server, run.run_id, 1, 4).await;
    let status = worker
        .terminate(Duration::from_secs(20))
        .await
        .expect("worker exits");
    assert!(status.success());
}
