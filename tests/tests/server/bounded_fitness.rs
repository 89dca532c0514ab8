//! A fitness that passes the finiteness check but would overflow a mean (1.7e308 twice for one
//! genome's trials) is refused at submission with nothing stored, and the run still completes.

use super::common;

use common::*;
use proto::v1 as pb;
use tonic::Code;

#[tokio::test]
async fn a_fitness_that_would_overflow_a_mean_is_refused_and_the_run_completes() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    let run = users
        .create_run(tiny_run(4, 2, 2, 9))
        .await
        .unwrap()
        .into_inner();
    let worker = register(&mut workers).await;
    let jobs = lease(&mut workers, &worker, 8).await;
    assert_eq!(jobs.len(), 8);
    let before = all_runs(&mut users).await;

    // Genome 0's two trials (jobs are genome-major), each at 1.7e308: finite alone, +inf as a
    // sum.
    let huge: Vec<pb::JobResult> = jobs[..2]
        .iter()
        .map(|job| pb::JobResult {
            fitness: 1.7e308,
            ..result_for(job)
        })
        .collect();
    assert_eq!(huge.len(), 2);
    for batch in [
        huge.clone(),
        vec![huge[0].clone()],
        vec![pb::JobResult {
            fitness: -2e12,
            ..huge[1].clone()
        }],
    ] {
        let status = workers
            .submit_results(pb::SubmitResultsRequest {
                worker_id: worker.id.clone(),
                worker_secret: worker.secret.clone(),
                results: batch.clone(),
                lease_max_jobs: 0,
            })
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        let fitness = format!("{:e}", batch[0].fitness);
        assert!(
            status.message().contains(&format!(
                "job {}: fitness {fitness} exceeds the bound of ±1e12",
                batch[0].job_id
            )),
            "{}",
            status.message()
        );
        assert!(
            status.message().contains("nothing stored"),
            "{}",
            status.message()
        );
    }
    assert_eq!(
        all_runs(&mut users).await,
        before,
        "a refused batch stores nothing"
    );

    // The same jobs, still leased, take valid results, and the run completes.
    workers
        .submit_results(pb::SubmitResultsRequest {
            worker_id: worker.id.clone(),
            worker_secret: worker.secret.clone(),
            results: jobs.iter().map(result_for).collect(),
            lease_max_jobs: 0,
        })
        .await
        .unwrap();
    work_until_idle(&mut workers, &worker, 8).await;
    let history = history_with_genomes(&mut users, run.run_id).await;
    let finished = history.run.unwrap();
    assert_eq!(finished.state, pb::RunState::Finished as i32);
    assert_eq!((finished.jobs_done, finished.jobs_total), (16, 16));
    for generation in &history.generations {
        for value in [
            generation.best_fitness,
            generation.mean_fitness,
            generation.worst_fitness,
        ] {
            assert!(value.is_finite() && value.abs() < 1e12);
        }
    }
    assert!(
        history
            .genomes
            .iter()
            .all(|g| g.fitness.unwrap().is_finite())
    );
    // The server still answers.
    assert_eq!(all_runs(&mut users).await.len(), 1);
    server.stop().await.unwrap();
}
