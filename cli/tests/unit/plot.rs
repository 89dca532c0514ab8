//! Tests of `cli/src/plot/mod.rs`.

use evolve_cli::testing::plot::*;

/// Every figure draws from made-up data and from empty data (no panics, a PNG appears).
#[test]
fn every_figure_draws_with_data_and_without() {
    let dir = tempfile::tempdir().expect("temp dir");
    let png = |name: &str| dir.path().join(name);
    let points: Vec<GenerationPoint> = (0..24)
        .map(|g| GenerationPoint {
            generation: g,
            best: 100.0 * f64::from(g).sqrt(),
            mean: 40.0 * f64::from(g).sqrt(),
        })
        .collect();
    draw_fitness_curve(&png("fitness.png"), "wall-seek", &points).expect("fitness");
    draw_fitness_curve(&png("fitness-empty.png"), "empty", &[]).expect("empty fitness");
    let errors: Vec<f64> = (0..100).map(|i| 2.0 * 0.95f64.powi(i)).collect();
    draw_error_curve(&png("error.png"), "training", &errors, Some(0.02)).expect("error");
    draw_error_curve(&png("error-empty.png"), "empty", &[], None).expect("empty error");
    let metrics = vec![
        ComparisonMetric {
            name: "deposited".into(),
            first: vec![1.0, 2.0, 3.0],
            second: vec![3.0, 4.0, 4.0],
        },
        ComparisonMetric {
            name: "fitness".into(),
            first: vec![-0.5, 0.1],
            second: vec![],
        },
    ];
    draw_comparison(&png("comparison.png"), "test", ["a", "b"], &metrics).expect("compare");
    draw_comparison(&png("comparison-empty.png"), "none", ["a", "b"], &[]).expect("empty");
    let steps = 300;
    let times: Vec<f64> = (0..steps).map(|i| f64::from(i) / 150.0).collect();
    let selected: Vec<Option<usize>> = (0..steps)
        .map(|i| {
            if i % 70 < 10 {
                None
            } else {
                Some((i / 70) as usize % 5)
            }
        })
        .collect();
    let ethogram = EthogramData {
        title: "test".into(),
        times: times.clone(),
        selected: selected.clone(),
        fear: times.iter().map(|t| (-t).exp()).collect(),
        hunger: times.iter().map(|t| t / 2.0).collect(),
    };
    draw_ethogram(&png("ethogram.png"), &ethogram).expect("ethogram");
    draw_ethogram(&png("ethogram-empty.png"), &EthogramData::default()).expect("empty");
    let salience = SalienceGpiData {
        title: "test".into(),
        times,
        saliences: (0..steps).map(|i| vec![f64::from(i) / 300.0; 5]).collect(),
        gpi: (0..steps).map(|_| vec![0.2; 5]).collect(),
        threshold: Some(0.025),
    };
    draw_salience_gpi(&png("salience.png"), &salience).expect("salience");
    draw_salience_gpi(&png("salience-empty.png"), &SalienceGpiData::default()).expect("empty");
    let trajectory = TrajectoryData {
        title: "test".into(),
        arena: ArenaShapes {
            min: (0.0, 0.0),
            max: (1.0, 1.0),
            walls: vec![vec![(0.4, 0.4), (0.6, 0.4), (0.6, 0.45), (0.4, 0.45)]],
            cylinders: vec![CircleShape {
                center: (0.2, 0.2),
                radius: 0.0125,
            }],
            placed_cylinders: vec![CircleShape {
                center: (0.05, 0.05),
                radius: 0.0125,
            }],
        },
        path: (0..steps).map(|i| (f64::from(i) / 400.0, 0.3)).collect(),
        labels: selected,
        robot_radius: 0.0275,
    };
    draw_trajectory(&png("trajectory.png"), &trajectory).expect("trajectory");
    draw_trajectory(&png("trajectory-empty.png"), &TrajectoryData::default()).expect("empty");
    let map = SelectionMap {
        title: "test".into(),
        values: vec![0.0, 0.5, 1.0],
        outcomes: vec![vec![SelectionOutcome::Neither; 3]; 3],
    };
    draw_selection_map(&png("map.png"), &map).expect("map");
    for entry in std::fs::read_dir(dir.path()).expect("listing") {
        let entry = entry.expect("entry");
        assert!(
            entry.metadata().expect("metadata").len() > 1000,
            "{:?}",
            entry.path()
        );
    }
    if let Ok(keep) = std::env::var("EVOLVE_KEEP_TEST_FIGURES") {
        for entry in std::fs::read_dir(dir.path()).expect("listing").flatten() {
            std::fs::copy(
                entry.path(),
                std::path::Path::new(&keep).join(entry.file_name()),
            )
            .expect("copy");
        }
    }
}
