//! A run with a selection round and a final, evaluated through the coordinator by a trivial
//! worker, ends with exactly what the run engine gives when it drives the same plan in-process
//! with the same scores: the same generations, candidates, finalists and output genome.

use super::common;

use common::*;
use evolve_server::params::RunParams;
use proto::v1 as pb;

#[tokio::test]
async fn the_store_persists_the_engines_selection_round_and_final() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    let mut request = tiny_run(6, 3, 2, 41);
    let wire = request.parameters.as_mut().unwrap();
    wire.selection_candidates = 5;
    wire.selection_trials = 2;
    wire.selection_finalists = 3;
    wire.selection_final_trials = 4;
    let run = users.create_run(request).await.unwrap().into_inner();
    let worker = register(&mut workers).await;
    let evaluated = work_until_idle(&mut workers, &worker, 4).await;
    // Three generations of 6 × 2 trials, the round's 5 candidates × 2, the final's 3 × 4.
    assert_eq!(evaluated, 3 * 6 * 2 + 5 * 2 + 3 * 4);

    let finished = all_runs(&mut users)
        .await
        .into_iter()
        .find(|r| r.run_id == run.run_id)
        .unwrap();
    assert_eq!(finished.state, pb::RunState::Finished as i32);
    assert!(finished.selection_round);
    assert_eq!((finished.generation, finished.evolved_generations), (4, 3));

    // The engine, driven in-process with the trivial worker's scores.
    let params = RunParams {
        population: 6,
        generations: 3,
        trials_per_genome: 2,
        seed: 41,
        target_fitness: Some(1e12),
        selection_candidates: 5,
        selection_trials: 2,
        selection_finalists: 3,
        selection_final_trials: 4,
        ..RunParams::defaults(evo::Behaviour::WallSeek)
    };
    let plan = params.plan();
    let first = evo::run::first_generation(&plan).unwrap();
    let record = evo::run::drive(&plan, first, |_, genes, jobs| {
        jobs.iter()
            .map(|job| {
                genes[job.genome_index as usize].iter().sum::<f64>()
                    + (job.seed % 1000) as f64 * 1e-6
            })
            .collect()
    })
    .unwrap();
    let last = record.final_round.as_ref().expect("the plan has a final");
    assert_eq!(last.finalists.len(), 3);

    let history = history_with_genomes(&mut users, run.run_id).await;
    let bests: Vec<f64> = history.generations.iter().map(|g| g.best_fitness).collect();
    let engine_bests: Vec<f64> = record.stats.iter().map(|s| s.best).collect();
    assert_eq!(bests, engine_bests);
    let output = history
        .genomes
        .iter()
        .find(|g| Some(g.genome_id) == finished.output_genome_id)
        .expect("the output is an evolved genome of the run");
    assert_eq!(output.weights, record.output_genes());
    assert_eq!(
        (output.generation as usize, output.index as usize),
        record.output
    );
    let best = users
        .get_best_genome(pb::GetBestGenomeRequest {
            behaviour: pb::Behaviour::WallSeek as i32,
            run_id: run.run_id,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(best.weights, record.output_genes());
    server.stop().await.unwrap();
}

#[tokio::test]
async fn a_final_without_its_trials_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    for (finalists, final_trials, expected) in [
        (2, 0, "selection_final_trials"),
        (0, 3, "selection_finalists"),
    ] {
        let mut request = tiny_run(6, 3, 2, 41);
        let wire = request.parameters.as_mut().unwrap();
        wire.selection_candidates = 5;
        wire.selection_trials = 2;
        wire.selection_finalists = finalists;
        wire.selection_final_trials = final_trials;
        let status = users.create_run(request).await.unwrap_err();
        assert_eq!(status.code(), tonic::Code::InvalidArgument);
        assert!(status.message().contains(expected), "{}", status.message());
    }
    assert!(
        all_runs(&mut users).await.is_empty(),
        "a refused run stores nothing"
    );
    server.stop().await.unwrap();
}
