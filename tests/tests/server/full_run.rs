//! A whole small run against the real server: generations, elites, history, fitness means.

use super::common;

use common::*;
use proto::v1 as pb;

#[tokio::test]
async fn a_small_run_completes_with_elites_and_history() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    let mut workers = server.workers().await;
    let run = users
        .create_run(tiny_run(6, 4, 2, 77))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(run.state, pb::RunState::Running as i32);
    assert_eq!(run.generation_jobs_total, 12);

    let worker = register(&mut workers).await;
    let evaluated = work_until_idle(&mut workers, &worker, 5).await;
    assert_eq!(evaluated, 4 * 6 * 2);

    let history = users
        .get_run_history(pb::GetRunHistoryRequest {
            run_id: run.run_id,
            include_genomes: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let finished = history.run.unwrap();
    assert_eq!(finished.state, pb::RunState::Finished as i32);
    assert_eq!(finished.generation, 3);
    assert_eq!((finished.jobs_done, finished.jobs_total), (48, 48));
    assert_eq!(history.generations.len(), 4);
    assert_eq!(history.genomes.len(), 24);
    for summary in &history.generations {
        assert!(summary.worst_fitness <= summary.mean_fitness);
        assert!(summary.mean_fitness <= summary.best_fitness);
    }

    for generation in 0..3u32 {
        let this: Vec<&pb::Genome> = history
            .genomes
            .iter()
            .filter(|g| g.generation == generation)
            .collect();
        let next: Vec<&pb::Genome> = history
            .genomes
            .iter()
            .filter(|g| g.generation == generation + 1)
            .collect();
        let mut ranked = this.clone();
        ranked.sort_by(|a, b| b.fitness.unwrap().total_cmp(&a.fitness.unwrap()));
        // The two elites: unchanged weights, one parent each, the two best of the generation.
        for (elite, best) in next.iter().take(2).zip(&ranked) {
            assert_eq!(elite.weights, best.weights);
            assert_eq!(elite.parent_ids, vec![best.genome_id]);
        }
        for child in &next[2..] {
            assert_eq!(child.parent_ids.len(), 2);
            assert!(
                child
                    .parent_ids
                    .iter()
                    .all(|p| this.iter().any(|g| g.genome_id == *p))
            );
        }
        // The stored statistics are those of the genomes.
        let best = ranked[0].fitness.unwrap();
        assert_eq!(history.generations[generation as usize].best_fitness, best);
    }
    // A genome's fitness is the mean of its two trials (sum of weights plus a seed term each).
    let genome = &history.genomes[0];
    let sum: f64 = genome.weights.iter().sum();
    assert!((genome.fitness.unwrap() - sum).abs() < 1e-3);

    let best = users
        .get_best_genome(pb::GetBestGenomeRequest {
            behaviour: pb::Behaviour::WallSeek as i32,
            run_id: 0,
        })
        .await
        .unwrap()
        .into_inner();
    let top = history
        .genomes
        .iter()
        .map(|g| g.fitness.unwrap())
        .fold(f64::MIN, f64::max);
    assert_eq!(best.fitness, Some(top));
    assert_eq!(best.weights.len(), 40);
    server.stop().await.unwrap();
}
