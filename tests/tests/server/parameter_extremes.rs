//! A property test of `CreateRun` over every parameter at once, each drawn from its extremes (0,
//! the smallest and largest value allowed and one past it, the type's maximum; for floats also
//! −0, NaN, ±infinity, the largest and the smallest positive double): a request is either refused
//! with INVALID_ARGUMENT (or FAILED_PRECONDITION for a run whose inputs do not exist yet) and
//! stores nothing, or accepted with a first generation of finite genes in range. Never a panic:
//! the server answers every case and, at the end, still creates runs.

use super::common;

use common::*;
use evolve_server::{params::MAX_INITIAL_RANGE, wire};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use proto::v1 as pb;
use tonic::Code;

/// Mostly 0 (the behaviour's default), so that some combinations are valid; otherwise an
/// extreme.
fn counts() -> impl Strategy<Value = u32> {
    let extremes = prop::sample::select(vec![
        0,
        1,
        2,
        3,
        4,
        1000,
        1001,
        100_000,
        100_001,
        1_000_000,
        1_000_001,
        u32::MAX,
    ]);
    prop_oneof![8 => Just(0), 3 => extremes]
}

/// Mostly 0 (the behaviour's default), otherwise an extreme.
fn reals() -> impl Strategy<Value = f64> {
    let extremes = prop::sample::select(vec![
        0.0,
        -0.0,
        f64::MIN_POSITIVE,
        0.5,
        1.0,
        1.5,
        MAX_INITIAL_RANGE,
        MAX_INITIAL_RANGE * 1.001,
        3600.0,
        3601.0,
        1e12,
        1.7e308,
        f64::MAX,
        -1.0,
        -1.7e308,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ]);
    prop_oneof![8 => Just(0.0), 3 => extremes]
}

prop_compose! {
    fn parameters()(
        // Cylinder-seek (3) is trained on the server, not evolved: its parameters are not used.
        behaviour in prop_oneof![
            4 => Just(1), 4 => Just(2), 3 => Just(4), 1 => Just(0), 1 => Just(5), 1 => Just(-1)
        ],
        sizes in prop::array::uniform7(counts()),
        rounds in prop::array::uniform4(counts()),
        rates in prop::array::uniform3(reals()),
        duration in reals(),
        range in reals(),
        target in prop::option::of(reals()),
        seed in prop::sample::select(vec![0, 1, u64::MAX]),
        selection_in_foraging in prop::bool::weighted(0.2),
    ) -> pb::RunParameters {
        pb::RunParameters {
            behaviour,
            population: sizes[0],
            generations: sizes[1],
            trials_per_genome: sizes[2],
            elites: sizes[3],
            tournament_size: sizes[4],
            control_steps: sizes[5],
            islands: sizes[6],
            seed,
            mutation_probability: rates[0],
            per_gene_mutation_rate: rates[1],
            crossover_probability: rates[2],
            target_fitness: target,
            foraging_duration_seconds: duration,
            initial_range: range,
            selection_candidates: rounds[0],
            selection_trials: rounds[1],
            selection_finalists: rounds[2],
            selection_final_trials: rounds[3],
            selection_in_foraging,
        }
    }
}

/// What became of one request.
#[derive(Debug, Default)]
struct Tally {
    refused: usize,
    waiting_for_inputs: usize,
    created: usize,
}

#[test]
fn create_run_refuses_or_accepts_every_combination_of_extremes_and_never_panics() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let server = runtime.block_on(TestServer::start(test_config(dir.path().join("evolve.db"))));
    let users = runtime.block_on(server.users());
    let tally = std::cell::RefCell::new(Tally::default());
    let config = Config {
        cases: 400,
        failure_persistence: None,
        ..Config::default()
    };
    let rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut runner = TestRunner::new_with_rng(config, rng);
    runner
        .run(&parameters(), |parameters| {
            // What the server makes of the request, in-process: a refusal names the fault; an
            // accepted run's first generation can be drawn.
            let accepted = wire::params_from_wire(&parameters);
            if let Ok(params) = &accepted {
                // Every number the accepted run uses is finite.
                let foraging =
                    params.behaviour == evo::Behaviour::Salience || params.selection_in_foraging;
                let reals = [
                    params.mutation_probability,
                    params.per_gene_mutation_rate,
                    params.crossover_probability,
                    if foraging {
                        params.foraging_duration_seconds
                    } else {
                        0.0
                    },
                    params.initial_range,
                    params.target_fitness.unwrap_or(0.0),
                ];
                prop_assert!(reals.iter().all(|x| x.is_finite()), "accepted {:?}", params);
                let jobs = u64::from(params.islands)
                    * u64::from(params.population)
                    * u64::from(params.trials_per_genome);
                prop_assert!(jobs <= evolve_server::params::MAX_JOBS_PER_GENERATION);
                let genomes = evo::run::first_generation(&params.plan())
                    .map_err(|e| TestCaseError::fail(format!("accepted, then {e}")))?;
                prop_assert_eq!(genomes.len(), (params.islands * params.population) as usize);
                // A salience run starts around a known genome; a network run uniform in range.
                let bound = if params.behaviour == evo::Behaviour::Salience {
                    f64::MAX
                } else {
                    params.initial_range
                };
                prop_assert!(
                    genomes
                        .iter()
                        .flatten()
                        .all(|g| g.is_finite() && g.abs() <= bound)
                );
            }
            // The same request to the server. Accepted runs whose generation is large are only
            // drawn above: writing a million jobs per case would take the test minutes.
            let small = accepted.as_ref().is_ok_and(|params| {
                u64::from(params.islands)
                    * u64::from(params.population)
                    * u64::from(params.trials_per_genome)
                    <= 2000
            });
            if accepted.is_ok() && !small {
                return Ok(());
            }
            let mut users = users.clone();
            runtime.block_on(async {
                let before = all_runs(&mut users).await;
                let request = pb::CreateRunRequest {
                    name: "extreme".into(),
                    parameters: Some(parameters),
                };
                match users.create_run(request).await {
                    Ok(run) => {
                        prop_assert!(accepted.is_ok(), "created what validation refuses");
                        let run = run.into_inner();
                        prop_assert_eq!(all_runs(&mut users).await.len(), before.len() + 1);
                        prop_assert!(run.run_id > 0);
                        // Stored exactly as validated.
                        let stored = run.parameters.expect("a run has its parameters");
                        let validated = accepted.as_ref().ok().map(wire::params);
                        prop_assert_eq!(Some(stored), validated);
                        tally.borrow_mut().created += 1;
                    }
                    Err(status) if status.code() == Code::InvalidArgument => {
                        let error = accepted
                            .as_ref()
                            .expect_err("refused what validation accepts");
                        prop_assert_eq!(status.message(), error.to_string());
                        prop_assert!(
                            status.message().starts_with("invalid run parameters: ")
                                || status.message().starts_with("unknown behaviour ")
                                || status.message() == "parameters.behaviour is unspecified",
                            "{}",
                            status.message()
                        );
                        prop_assert_eq!(all_runs(&mut users).await, before);
                        tally.borrow_mut().refused += 1;
                    }
                    Err(status) if status.code() == Code::FailedPrecondition => {
                        // A salience run or a foraging selection round needs the other
                        // behaviours' runs (no cylinder-seek run is ever made here).
                        let params = accepted.as_ref().expect("a valid run");
                        prop_assert!(
                            params.behaviour == evo::Behaviour::Salience
                                || params.selection_in_foraging
                        );
                        prop_assert!(status.message().contains("run to take its genome from"));
                        prop_assert_eq!(all_runs(&mut users).await, before);
                        tally.borrow_mut().waiting_for_inputs += 1;
                    }
                    Err(status) => {
                        return Err(TestCaseError::fail(format!("unexpected {status:?}")));
                    }
                }
                Ok::<(), TestCaseError>(())
            })
        })
        .unwrap();
    let tally = tally.into_inner();
    assert!(
        tally.refused > 100 && tally.created > 0 && tally.waiting_for_inputs > 0,
        "{tally:?}"
    );
    runtime.block_on(async {
        let mut users = users.clone();
        users.create_run(tiny_run(4, 2, 1, 5)).await.unwrap();
        server.stop().await.unwrap();
    });
}
