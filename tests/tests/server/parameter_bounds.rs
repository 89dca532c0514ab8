//! Every numeric run parameter at its extremes (over the maximum, 0 where 0 is not "default",
//! NaN, ±infinity, huge) is refused by `CreateRun` with INVALID_ARGUMENT naming the field,
//! nothing is stored, and the server still answers (a table of cases against the real server).

use super::common;

use common::*;
use proto::v1 as pb;
use tonic::Code;

/// A setter of one field of the request's parameters.
type Change = Box<dyn Fn(&mut pb::RunParameters)>;

fn cases() -> Vec<(&'static str, String, Change)> {
    let huge = 1.7e308;
    let mut cases: Vec<(&'static str, String, Change)> = Vec::new();
    let mut add = |field: &'static str, label: String, change: Change| {
        cases.push((field, label, change));
    };
    for value in [100_001, u32::MAX] {
        add(
            "population",
            format!("population {value}"),
            Box::new(move |p| p.population = value),
        );
        add(
            "generations",
            format!("generations {value}"),
            Box::new(move |p| p.generations = value),
        );
        add(
            "islands",
            format!("islands {value}"),
            Box::new(move |p| p.islands = value),
        );
        add(
            "control_steps",
            format!("control_steps {value}"),
            Box::new(move |p| p.control_steps = value.saturating_mul(10)),
        );
    }
    for value in [1001, u32::MAX] {
        add(
            "trials_per_genome",
            format!("trials_per_genome {value}"),
            Box::new(move |p| p.trials_per_genome = value),
        );
        add(
            "selection_candidates",
            format!("selection_candidates {value}"),
            Box::new(move |p| {
                p.selection_candidates = value;
                p.selection_trials = 1;
            }),
        );
        add(
            "selection_trials",
            format!("selection_trials {value}"),
            Box::new(move |p| {
                p.selection_candidates = 1;
                p.selection_trials = value;
            }),
        );
        add(
            "selection_finalists",
            format!("selection_finalists {value}"),
            Box::new(move |p| {
                (p.selection_candidates, p.selection_trials) = (2, 2);
                (p.selection_finalists, p.selection_final_trials) = (value, 1);
            }),
        );
        add(
            "selection_final_trials",
            format!("selection_final_trials {value}"),
            Box::new(move |p| {
                (p.selection_candidates, p.selection_trials) = (2, 2);
                (p.selection_finalists, p.selection_final_trials) = (1, value);
            }),
        );
    }
    add(
        "jobs per generation",
        "population 10000 × 11 trials".into(),
        Box::new(|p| (p.population, p.trials_per_genome, p.tournament_size) = (10_000, 11, 4)),
    );
    add(
        "selection_candidates × selection_trials is limited to 100000 jobs",
        "a selection round of 1000 × 101".into(),
        Box::new(|p| (p.selection_candidates, p.selection_trials) = (1000, 101)),
    );
    add(
        "selection_finalists × selection_final_trials is limited to 100000 jobs",
        "a final of 1000 × 101".into(),
        Box::new(|p| {
            (p.selection_candidates, p.selection_trials) = (1000, 1);
            (p.selection_finalists, p.selection_final_trials) = (1000, 101);
        }),
    );
    add(
        "selection_trials",
        "half a round".into(),
        Box::new(|p| p.selection_candidates = 3),
    );
    add(
        "selection_final_trials",
        "half a final".into(),
        Box::new(|p| {
            (
                p.selection_candidates,
                p.selection_trials,
                p.selection_finalists,
            ) = (2, 2, 1)
        }),
    );
    for value in [5, u32::MAX] {
        add(
            "elites",
            format!("elites {value}"),
            Box::new(move |p| p.elites = value),
        );
    }
    for value in [1, 5, u32::MAX] {
        add(
            "tournament_size",
            format!("tournament_size {value}"),
            Box::new(move |p| p.tournament_size = value),
        );
    }
    let bad_floats = [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        -1.0,
        huge,
        -huge,
    ];
    for value in bad_floats.into_iter().chain([1.5]) {
        add(
            "mutation_probability",
            format!("mutation_probability {value}"),
            Box::new(move |p| p.mutation_probability = value),
        );
        add(
            "per_gene_mutation_rate",
            format!("per_gene_mutation_rate {value}"),
            Box::new(move |p| p.per_gene_mutation_rate = value),
        );
        add(
            "crossover_probability",
            format!("crossover_probability {value}"),
            Box::new(move |p| p.crossover_probability = value),
        );
    }
    for value in bad_floats.into_iter().chain([1001.0]) {
        add(
            "initial_range",
            format!("initial_range {value}"),
            Box::new(move |p| p.initial_range = value),
        );
    }
    for value in [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        huge,
        -huge,
        1.1e12,
    ] {
        add(
            "target_fitness",
            format!("target_fitness {value}"),
            Box::new(move |p| p.target_fitness = Some(value)),
        );
    }
    for value in bad_floats.into_iter().chain([3601.0]) {
        add(
            "foraging_duration_seconds",
            format!("salience foraging_duration_seconds {value}"),
            Box::new(move |p| {
                p.behaviour = pb::Behaviour::Salience as i32;
                p.foraging_duration_seconds = value;
            }),
        );
        add(
            "foraging_duration_seconds",
            format!("foraging selection round foraging_duration_seconds {value}"),
            Box::new(move |p| {
                (p.selection_candidates, p.selection_trials) = (2, 2);
                p.selection_in_foraging = true;
                p.foraging_duration_seconds = value;
            }),
        );
    }
    // A salience run waits for its inputs; it is validated in full when it is created.
    for value in [huge, f64::INFINITY] {
        add(
            "initial_range",
            format!("salience initial_range {value}"),
            Box::new(move |p| {
                p.behaviour = pb::Behaviour::Salience as i32;
                p.initial_range = value;
            }),
        );
    }
    cases
}

#[tokio::test]
async fn every_numeric_parameter_is_bounded_and_a_refusal_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(test_config(dir.path().join("evolve.db"))).await;
    let mut users = server.users().await;
    // A finished wall-seek run, so that a salience run would wait for its other inputs.
    let mut workers = server.workers().await;
    users.create_run(tiny_run(4, 1, 1, 3)).await.unwrap();
    let worker = register(&mut workers).await;
    work_until_idle(&mut workers, &worker, 16).await;
    let before = all_runs(&mut users).await;
    let cases = cases();
    for (field, label, change) in &cases {
        let mut request = tiny_run(4, 2, 1, 5);
        change(request.parameters.as_mut().unwrap());
        let status = users.create_run(request).await.unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{label}: {status:?}");
        assert!(
            status.message().contains(field),
            "{label}: the message does not name {field}: {}",
            status.message()
        );
        assert_eq!(
            all_runs(&mut users).await,
            before,
            "{label}: something was stored"
        );
    }
    assert_eq!(cases.len(), 78);
    // The server still answers and still creates valid runs.
    users.create_run(tiny_run(4, 2, 1, 5)).await.unwrap();
    assert_eq!(all_runs(&mut users).await.len(), before.len() + 1);
    server.stop().await.unwrap();
}
