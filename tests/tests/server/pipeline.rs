//! The default experiment on an empty database, run to the end with a trivial worker: wall-seek
//! evolves and ends with its selection round, cylinder-seek is trained on the server, corner-seek
//! waits for both, evolves, and chooses its output in foraging trials that carry wall-seek's
//! output; the salience run waits for the three and then hands out foraging jobs that carry
//! every chosen genome. The progress feed reports each state and generation change.

use super::common;

use std::time::Duration;

use common::*;
use evolve_server::params::RunOverrides;
use proto::v1 as pb;

fn tiny(population: u32, generations: u32) -> RunOverrides {
    RunOverrides {
        population: Some(population),
        generations: Some(generations),
        no_target: true,
        ..RunOverrides::default()
    }
}

#[tokio::test]
async fn the_default_experiment_runs_every_stage_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("evolve.db");
    let mut config = test_config(db.clone());
    config.create_default_experiment = true;
    config.experiment.wall_seek = tiny(4, 2);
    config.experiment.corner_seek = tiny(4, 3);
    config.experiment.salience = RunOverrides {
        foraging_duration_seconds: Some(5.0),
        ..tiny(6, 2)
    };
    let server = TestServer::start(config.clone()).await;
    let mut users = server.users().await;
    let mut feed = users
        .watch_progress(pb::WatchProgressRequest {})
        .await
        .unwrap()
        .into_inner();

    let runs = users
        .list_runs(pb::ListRunsRequest {})
        .await
        .unwrap()
        .into_inner()
        .runs;
    let summary: Vec<(String, i32, i32)> = runs
        .iter()
        .map(|r| (r.name.clone(), r.parameters.unwrap().behaviour, r.state))
        .collect();
    use pb::{Behaviour as B, RunState as S};
    assert_eq!(
        summary,
        vec![
            ("wall-seek".into(), B::WallSeek as i32, S::Running as i32),
            (
                "cylinder-seek".into(),
                B::CylinderSeek as i32,
                S::Finished as i32
            ),
            (
                "corner-seek".into(),
                B::CornerSeek as i32,
                S::Waiting as i32
            ),
            ("salience".into(), B::Salience as i32, S::Waiting as i32),
        ]
    );
    let salience = runs[3].parameters.unwrap();
    assert_eq!(
        (salience.trials_per_genome, salience.initial_range),
        (3, 2.0)
    );
    let cylinder = users
        .get_best_genome(pb::GetBestGenomeRequest {
            behaviour: B::CylinderSeek as i32,
            run_id: 0,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(cylinder.weights.len(), 40);

    // The snapshot: one event per run.
    let mut seen = Vec::new();
    let mut states = std::collections::BTreeMap::new();
    for _ in 0..4 {
        let event = tokio::time::timeout(Duration::from_secs(10), feed.message())
            .await
            .unwrap();
        let run = event.unwrap().unwrap().run.unwrap();
        seen.push(run.run_id);
        states.insert(run.run_id, run.state);
    }
    assert_eq!(seen, vec![1, 2, 3, 4]);

    let mut workers = server.workers().await;
    let worker = register(&mut workers).await;
    let mut foraging_jobs = 0;
    let mut corner_selection_jobs = 0;
    let hand_picked = evolve_server::experiment::hand_picked_salience().to_vec();
    loop {
        let jobs = workers
            .lease_jobs(pb::LeaseJobsRequest {
                worker_id: worker.id.clone(),
                worker_secret: worker.secret.clone(),
                max_jobs: 7,
                wait_ms: 0,
            })
            .await
            .unwrap()
            .into_inner()
            .jobs;
        if jobs.is_empty() {
            break;
        }
        for job in &jobs {
            match &job.task {
                Some(pb::job::Task::ForagingTrial(trial)) if trial.duration_seconds == 5.0 => {
                    foraging_jobs += 1;
                    assert_eq!(trial.wall_seek_weights.len(), 40);
                    assert_eq!(trial.corner_seek_weights.len(), 40);
                    assert_eq!(trial.cylinder_seek_weights, cylinder.weights);
                    assert_eq!(trial.salience_weights.len(), 25);
                }
                Some(pb::job::Task::ForagingTrial(trial)) => {
                    // Corner-seek's selection round: its candidate with wall-seek's output, the
                    // trained cylinder-seek and the hand-picked weights, for 180 s.
                    corner_selection_jobs += 1;
                    assert_eq!(trial.duration_seconds, 180.0);
                    assert_eq!(trial.wall_seek_weights.len(), 40);
                    assert_eq!(trial.corner_seek_weights.len(), 40);
                    assert_eq!(trial.cylinder_seek_weights, cylinder.weights);
                    assert_eq!(trial.salience_weights, hand_picked);
                }
                Some(pb::job::Task::FitnessTrial(trial))
                    if trial.behaviour == B::WallSeek as i32 =>
                {
                    assert_eq!(corner_selection_jobs, 0, "wall-seek finishes first");
                }
                _ => {}
            }
        }
        // Results without a foraging summary are refused for foraging jobs.
        if jobs
            .iter()
            .any(|j| matches!(j.task, Some(pb::job::Task::ForagingTrial(_))))
        {
            let mut bare: Vec<pb::JobResult> = jobs.iter().map(result_for).collect();
            for result in &mut bare {
                result.foraging = None;
            }
            let status = workers
                .submit_results(pb::SubmitResultsRequest {
                    worker_id: worker.id.clone(),
                    worker_secret: worker.secret.clone(),
                    results: bare,
                    lease_max_jobs: 0,
                })
                .await
                .unwrap_err();
            assert_eq!(status.code(), tonic::Code::InvalidArgument);
            assert!(status.message().contains("foraging summary"));
        }
        workers
            .submit_results(pb::SubmitResultsRequest {
                worker_id: worker.id.clone(),
                worker_secret: worker.secret.clone(),
                results: jobs.iter().map(result_for).collect(),
                lease_max_jobs: 0,
            })
            .await
            .unwrap();
    }
    // Two generations of 6 genomes × 3 trials, the selection round's 6 candidates × 20, then the
    // final's 3 × 40.
    assert_eq!(foraging_jobs, 6 * 3 * 2 + 6 * 20 + 3 * 40);
    // 3 islands of 4 genomes × 3 generations evolved: between 12 (the first generation) and 36
    // distinct candidates (the round takes up to 100) × 10 foraging trials, then 10 finalists ×
    // 30.
    assert!(
        (12 * 10 + 10 * 30..=36 * 10 + 10 * 30).contains(&corner_selection_jobs),
        "{corner_selection_jobs}"
    );
    assert_eq!(corner_selection_jobs % 10, 0);
    let runs = users
        .list_runs(pb::ListRunsRequest {})
        .await
        .unwrap()
        .into_inner()
        .runs;
    assert!(
        runs.iter().all(|r| r.state == S::Finished as i32),
        "{runs:?}"
    );

    // The salience run carried the best wall-seek and corner-seek genomes.
    let best_wall = users
        .get_best_genome(pb::GetBestGenomeRequest {
            behaviour: B::WallSeek as i32,
            run_id: 0,
        })
        .await
        .unwrap()
        .into_inner();
    let best_salience = users
        .get_best_genome(pb::GetBestGenomeRequest {
            behaviour: B::Salience as i32,
            run_id: 0,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(best_salience.weights.len(), 25);
    assert_eq!(best_wall.run_id, 1);
    // Every output was chosen by its selection round, and the fitness plots see evolved
    // generations only.
    for run in &runs {
        if run.parameters.unwrap().behaviour != B::CylinderSeek as i32 {
            assert!(run.selection_round, "{run:?}");
            assert!(run.output_genome_id.is_some(), "{run:?}");
            let history = history_with_genomes(&mut users, run.run_id).await;
            assert_eq!(history.generations.len() as u32, run.evolved_generations);
            assert!(
                history
                    .genomes
                    .iter()
                    .any(|g| Some(g.genome_id) == run.output_genome_id)
            );
        }
    }
    let corner_run = runs.iter().find(|r| r.name == "corner-seek").unwrap();
    let best_corner = users
        .get_best_genome(pb::GetBestGenomeRequest {
            behaviour: B::CornerSeek as i32,
            run_id: 0,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(Some(best_corner.genome_id), corner_run.output_genome_id);

    // The feed saw the salience run start and every run finish.
    while states.len() < 4 || states.values().any(|s| *s != S::Finished as i32) {
        let event = tokio::time::timeout(Duration::from_secs(10), feed.message())
            .await
            .unwrap();
        let run = event.unwrap().unwrap().run.unwrap();
        states.insert(run.run_id, run.state);
    }
    server.stop().await.unwrap();

    // A restart on the same database does not create the experiment again.
    let server = TestServer::start(config).await;
    let runs = server
        .users()
        .await
        .list_runs(pb::ListRunsRequest {})
        .await
        .unwrap()
        .into_inner()
        .runs;
    assert_eq!(runs.len(), 4);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn the_default_experiment_has_the_documented_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.create_default_experiment = true;
    let server = TestServer::start(config).await;
    let runs = server
        .users()
        .await
        .list_runs(pb::ListRunsRequest {})
        .await
        .unwrap()
        .into_inner()
        .runs;
    let params: Vec<pb::RunParameters> = runs.iter().map(|r| r.parameters.unwrap()).collect();
    let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(
        names,
        ["wall-seek", "cylinder-seek", "corner-seek", "salience"]
    );
    let wall = params[0];
    assert_eq!(
        (wall.population, wall.generations, wall.trials_per_genome),
        (100, 30, 2)
    );
    assert_eq!(
        (wall.elites, wall.tournament_size, wall.control_steps),
        (2, 4, 3000)
    );
    assert_eq!(
        (wall.mutation_probability, wall.crossover_probability),
        (0.01, 0.5)
    );
    assert_eq!(
        wall.target_fitness,
        Some(evolve_server::params::EXPERIMENT_WALL_SEEK_TARGET_FITNESS)
    );
    assert_eq!(
        (wall.initial_range, wall.per_gene_mutation_rate),
        (4.0, 0.03)
    );
    assert_eq!(
        (params[2].generations, params[2].target_fitness),
        (25, None)
    );
    assert_eq!(
        (
            wall.selection_candidates,
            wall.selection_trials,
            wall.selection_in_foraging
        ),
        (10, 10, false)
    );
    assert_eq!(
        (
            params[2].selection_candidates,
            params[2].selection_trials,
            params[2].selection_in_foraging,
            params[2].foraging_duration_seconds
        ),
        (100, 10, true, 180.0)
    );
    assert_eq!(
        (
            params[2].selection_finalists,
            params[2].selection_final_trials
        ),
        (10, 30)
    );
    assert_eq!((wall.islands, params[2].islands), (3, 3));
    let salience = params[3];
    assert_eq!(
        (
            salience.population,
            salience.generations,
            salience.trials_per_genome
        ),
        (30, 8, 3)
    );
    assert_eq!(salience.foraging_duration_seconds, 180.0);
    assert_eq!(
        (salience.selection_candidates, salience.selection_trials),
        (6, 20)
    );
    assert_eq!(runs[0].generation_jobs_total, 3 * 100 * 2);
    server.stop().await.unwrap();
}
