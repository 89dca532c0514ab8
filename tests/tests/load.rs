//! Load: 200 concurrent simulated workers (tokio tasks in this process, each with its own gRPC
//! connection) register, lease in small batches, submit a trivial deterministic fitness (the sum
//! of the genome's weights) and heartbeat against one real `evolve-server` for at most 20 s or
//! until the run finishes. Then: no RPC error but the benign kind (a lease that expired), every
//! job accepted at most once and every accepted job stored as done with exactly the submitted
//! fitness, the genomes of every completed generation carrying the mean of their jobs, the run
//! several generations further on, the server's memory bounded, and `PRAGMA integrity_check` ok.
//!
//! The simulated workers are the benchmark's (`bench/src/bin/coordinator_load.rs`), included here as a
//! module; this test checks what they did, the benchmark measures how fast.

#[path = "../../bench/src/bin/coordinator_load.rs"]
#[allow(dead_code)]
pub(crate) mod coordinator_load;

use std::{
    collections::{BTreeMap, BTreeSet},
    time::Duration,
};

use coordinator_load::{LoadOptions, pid_with_argument, proc_status_kb, run_load, trivial_fitness};
use evolve_tests::{
    ServerOptions, ServerProcess, Store, check_jobs_and_fitness, create_run, run_status, small_run,
};
use proto::v1::Behaviour;
use tonic::Code;

const WORKERS: usize = 200;
const POPULATION: u32 = 400;
const TRIALS: u32 = 2;
const GENERATIONS: u32 = 20;
/// The server's resident memory must stay below this.
const MEMORY_LIMIT_KB: u64 = 300 * 1024;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_hundred_workers_lease_and_submit_with_no_job_lost_or_counted_twice() {
    let dir = tempfile::tempdir().expect("temp dir");
    let server = ServerProcess::start(
        dir.path(),
        ServerOptions {
            lease_seconds: 6,
            ..ServerOptions::default()
        },
    )
    .await
    .expect("server");
    let pid = pid_with_argument(&server.db_path).expect("the server's pid");
    let mut client = server.user_client().await.expect("client");
    let parameters = small_run(
        Behaviour::WallSeek,
        POPULATION,
        GENERATIONS,
        TRIALS,
        3000,
        99,
    );
    let run = create_run(&mut client, "load", parameters)
        .await
        .expect("run created");
    let options = LoadOptions {
        workers: WORKERS,
        batch: 4,
        duration: Duration::from_secs(20),
        max_retry_wait: Duration::from_millis(100),
    };
    let report = run_load(&server.client_config(), &options, pid, run.run_id)
        .await
        .expect("load ran");
    let status = run_status(&server.client_config(), run.run_id)
        .await
        .expect("status");
    eprintln!(
        "{} evaluations accepted in {:.1} s ({:.0}/s), run at generation {} ({}), heartbeats {}, \
         empty leases {}, errors {:?}, server RSS {} kB at the start, {} kB at the end, peak {} kB",
        report.tally.accepted.len(),
        report.elapsed.as_secs_f64(),
        report.evaluations_per_second(),
        status.generation,
        if report.run_finished {
            "finished"
        } else {
            "still running"
        },
        report.tally.heartbeats,
        report.tally.empty_leases,
        report.error_counts(),
        report.rss_start_kb,
        report.rss_end_kb,
        report.rss_peak_kb,
    );

    // Every worker connected and registered; the only tolerated failure is a lease that
    // expired (FAILED_PRECONDITION: the job went back to the queue, nothing was stored).
    assert_eq!(report.failed_to_start, 0, "{:?}", report.tally.errors);
    let unexpected: Vec<_> = report
        .tally
        .errors
        .iter()
        .filter(|error| error.code != Code::FailedPrecondition)
        .collect();
    assert!(
        unexpected.is_empty(),
        "unexpected RPC errors: {unexpected:?}"
    );
    assert!(report.tally.heartbeats > 0, "no worker heartbeat");

    // Each job accepted at most once across all workers.
    let accepted: BTreeSet<i64> = report.tally.accepted.iter().copied().collect();
    assert_eq!(
        accepted.len(),
        report.tally.accepted.len(),
        "a job was accepted twice"
    );

    let store = Store::open(&server.db_path).await.expect("open store");
    let jobs = store.jobs(run.run_id).await.expect("jobs");
    let genomes = store.genomes(run.run_id).await.expect("genomes");
    // The jobs done in the store are exactly the ones accepted, each with the submitted fitness.
    let done: BTreeSet<i64> = jobs
        .iter()
        .filter(|job| job.state == "done")
        .map(|job| job.job_id)
        .collect();
    assert_eq!(
        done, accepted,
        "stored done jobs differ from the accepted ones"
    );
    assert_eq!(
        status.jobs_done,
        done.len() as u64,
        "the run's jobs_done counter"
    );
    let weights: BTreeMap<i64, &[f64]> = genomes
        .iter()
        .map(|genome| (genome.genome_id, genome.weights.as_slice()))
        .collect();
    for job in jobs.iter().filter(|job| job.state == "done") {
        let expected = trivial_fitness(weights[&job.genome_id]);
        assert_eq!(
            job.fitness.map(f64::to_bits),
            Some(expected.to_bits()),
            "job {} stored fitness {:?}, submitted {expected}",
            job.job_id,
            job.fitness
        );
    }

    // Completed generations: every job done once, every genome's fitness the mean of its jobs.
    let mut generation_states: BTreeMap<i64, bool> = BTreeMap::new();
    for job in &jobs {
        let complete = generation_states.entry(job.generation).or_insert(true);
        *complete &= job.state == "done";
    }
    let complete: BTreeSet<i64> = generation_states
        .iter()
        .filter(|(_, complete)| **complete)
        .map(|(generation, _)| *generation)
        .collect();
    assert!(
        complete.len() >= 2,
        "only generations {complete:?} completed; the run did not advance under load"
    );
    let complete_jobs: Vec<_> = jobs
        .iter()
        .filter(|job| complete.contains(&job.generation))
        .cloned()
        .collect();
    let complete_genomes: Vec<_> = genomes
        .iter()
        .filter(|genome| complete.contains(&genome.generation))
        .cloned()
        .collect();
    let checked = check_jobs_and_fitness(&complete_jobs, &complete_genomes, i64::from(TRIALS))
        .expect("bookkeeping of the completed generations");
    assert_eq!(
        checked,
        complete.len() * (POPULATION * TRIALS) as usize,
        "jobs per completed generation"
    );
    for genome in genomes
        .iter()
        .filter(|genome| !complete.contains(&genome.generation))
    {
        assert_eq!(
            genome.fitness, None,
            "genome {} of an unfinished generation has a fitness",
            genome.genome_id
        );
    }
    if report.run_finished {
        assert_eq!(complete.len(), GENERATIONS as usize);
    } else {
        assert_eq!(status.generation as usize, complete.len());
    }

    // Memory stays bounded.
    let rss_now = proc_status_kb(pid, "VmRSS").expect("server RSS");
    assert!(
        report.rss_end_kb < MEMORY_LIMIT_KB && rss_now < MEMORY_LIMIT_KB,
        "server RSS {} kB at the end of the load, {rss_now} kB now",
        report.rss_end_kb
    );
    assert!(report.rss_start_kb > 0, "could not read the server's RSS");

    assert_eq!(store.integrity_check().await.expect("integrity"), "ok");
    store.close().await;
}
