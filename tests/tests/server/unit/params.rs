//! Unit tests of `evolve_server::params`.

use evo::Behaviour;
use evolve_server::params::*;

#[test]
fn the_default_experiment_widens_the_genes_unless_told_to_use_the_papers_ga() {
    for behaviour in [Behaviour::WallSeek, Behaviour::CornerSeek] {
        let ours = experiment_defaults(behaviour, false);
        assert_eq!(ours.initial_range, EXPERIMENT_INITIAL_RANGE);
        assert_eq!(
            (ours.population, ours.elites, ours.tournament_size),
            (100, 2, 4)
        );
        assert_eq!(
            experiment_defaults(behaviour, true),
            RunParams::defaults(behaviour)
        );
        assert_eq!(RunParams::defaults(behaviour).initial_range, 1.0);
        ours.validate().unwrap();
    }
    let salience = experiment_defaults(Behaviour::Salience, false);
    assert_eq!(
        RunParams {
            selection_candidates: 0,
            selection_trials: 0,
            selection_finalists: 0,
            selection_final_trials: 0,
            foraging_duration_seconds: 120.0,
            ..salience.clone()
        },
        RunParams::defaults(Behaviour::Salience),
        "the default experiment's salience stage differs only in its selection round and \
         its trials' duration"
    );
    assert_eq!(
        (
            salience.selection_candidates,
            salience.selection_trials,
            salience.selection_finalists,
            salience.selection_final_trials,
            salience.foraging_duration_seconds
        ),
        (6, 20, 3, 40, 180.0)
    );
    salience.validate().unwrap();
}

#[test]
fn the_default_experiment_chooses_its_outputs_on_held_out_trials() {
    let wall = experiment_defaults(Behaviour::WallSeek, false);
    assert_eq!((wall.selection_candidates, wall.selection_trials), (10, 10));
    assert!(!wall.selection_in_foraging);
    let corner = experiment_defaults(Behaviour::CornerSeek, false);
    assert_eq!(
        (corner.selection_candidates, corner.selection_trials),
        (
            EXPERIMENT_CORNER_SEEK_SELECTION_CANDIDATES,
            EXPERIMENT_CORNER_SEEK_SELECTION_TRIALS
        )
    );
    assert!(corner.selection_in_foraging);
    assert_eq!(corner.foraging_duration_seconds, 180.0);
    assert_eq!(corner.islands, 3);
    assert_eq!(wall.islands, 3);
    let plan = corner.plan();
    assert!(plan.selection.is_active());
    // The paper's GA has no selection round.
    for behaviour in Behaviour::ALL {
        assert!(!RunParams::defaults(behaviour).plan().selection.is_active());
    }
}

#[test]
fn selection_settings_are_validated() {
    let base = experiment_defaults(Behaviour::CornerSeek, false);
    let half = RunParams {
        selection_trials: 0,
        ..base.clone()
    };
    assert!(
        half.validate()
            .unwrap_err()
            .to_string()
            .contains("selection_trials")
    );
    let no_duration = RunParams {
        foraging_duration_seconds: 0.0,
        ..base.clone()
    };
    assert!(
        no_duration
            .validate()
            .unwrap_err()
            .to_string()
            .contains("foraging_duration_seconds")
    );
    let salience_in_foraging = RunParams {
        selection_in_foraging: true,
        ..experiment_defaults(Behaviour::Salience, false)
    };
    assert!(
        salience_in_foraging
            .validate()
            .unwrap_err()
            .to_string()
            .contains("selection_in_foraging")
    );
}

#[test]
fn corner_seek_mutates_more_genes_than_wall_seek_and_keeps_its_budget() {
    let wall = experiment_defaults(Behaviour::WallSeek, false);
    assert_eq!(
        wall.per_gene_mutation_rate,
        EXPERIMENT_PER_GENE_MUTATION_RATE
    );
    assert_eq!(
        (wall.per_gene_mutation_rate, wall.initial_range, wall.seed),
        (0.03, 4.0, 1)
    );
    assert_eq!(
        wall.target_fitness,
        Some(EXPERIMENT_WALL_SEEK_TARGET_FITNESS)
    );
    let corner = experiment_defaults(Behaviour::CornerSeek, false);
    assert_eq!(corner.per_gene_mutation_rate, 0.2);
    assert_eq!(
        corner.per_gene_mutation_rate,
        EXPERIMENT_CORNER_SEEK_PER_GENE_MUTATION_RATE
    );
    // Everything else as measured: the paper's operators, 2 trials, 25 generations, seed 2.
    assert_eq!(
        (
            corner.population,
            corner.trials_per_genome,
            corner.generations,
            corner.seed
        ),
        (100, 2, 25, 2)
    );
    assert_eq!(
        (
            corner.mutation_probability,
            corner.crossover_probability,
            corner.initial_range,
            corner.target_fitness
        ),
        (0.01, 0.5, EXPERIMENT_INITIAL_RANGE, None)
    );
}

#[test]
fn defaults_validate_and_bad_values_are_named() {
    for behaviour in Behaviour::ALL {
        RunParams::defaults(behaviour).validate().unwrap();
    }
    let base = RunParams::defaults(Behaviour::WallSeek);
    let cases = [
        (
            RunParams {
                population: 0,
                ..base.clone()
            },
            "population",
        ),
        (
            RunParams {
                mutation_probability: -0.5,
                ..base.clone()
            },
            "mutation_probability",
        ),
        (
            RunParams {
                crossover_probability: 2.0,
                ..base.clone()
            },
            "crossover_probability",
        ),
        (
            RunParams {
                generations: 0,
                ..base.clone()
            },
            "generations",
        ),
        (
            RunParams {
                tournament_size: 1,
                ..base.clone()
            },
            "tournament",
        ),
        (
            RunParams {
                elites: 200,
                ..base.clone()
            },
            "elites",
        ),
        (
            RunParams {
                target_fitness: Some(f64::NAN),
                ..base.clone()
            },
            "target_fitness",
        ),
    ];
    for (params, word) in cases {
        let message = params.validate().unwrap_err().to_string();
        assert!(message.contains(word), "{message:?} should name {word}");
    }
}
