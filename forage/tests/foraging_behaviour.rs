//! The paper's foraging behaviour with the reference configuration (hand-picked salience
//! weights, the hand-designed networks), and the run's bookkeeping: Table 1 and determinism.

use forage::ethogram::bouts;
use forage::trial::{CORNER_SEEK, CYLINDER_DEPOSIT, CYLINDER_PICKUP, CYLINDER_SEEK, WALL_SEEK};
use forage::{
    DEFAULT_SEED, ForagingConfig, ForagingEvent, ForagingReport, PersistenceRule, run_foraging,
    summary_over_seeds, table1, trace_to_csv,
};

fn run(seed: u64, record_trace: bool) -> ForagingReport {
    let mut config = ForagingConfig::reference();
    config.seed = seed;
    config.record_trace = record_trace;
    run_foraging(&config)
}

/// The selected behaviours in order, "None" left out and repeats merged.
fn behaviour_sequence(selections: &[Option<usize>]) -> Vec<usize> {
    let mut sequence: Vec<usize> = Vec::new();
    for bout in bouts(selections) {
        if bout.row < 5 && sequence.last() != Some(&bout.row) {
            sequence.push(bout.row);
        }
    }
    sequence
}

#[test]
fn the_default_run_avoids_first_then_forages_in_the_papers_order() {
    let report = run(DEFAULT_SEED, false);
    let first_deposit = report
        .events
        .iter()
        .find(|e| matches!(e.event, ForagingEvent::Deposit { .. }))
        .expect("the default run deposits a cylinder");
    let until_deposit = &report.selections[..=first_deposit.step];
    assert_eq!(
        behaviour_sequence(until_deposit),
        vec![
            WALL_SEEK,
            CORNER_SEEK,
            CYLINDER_SEEK,
            CYLINDER_PICKUP,
            WALL_SEEK,
            CORNER_SEEK,
            CYLINDER_DEPOSIT
        ]
    );
    assert_eq!(
        report.selections[first_deposit.step],
        Some(CYLINDER_DEPOSIT)
    );
}

#[test]
fn the_default_run_deposits_at_least_three_cylinders_in_corners() {
    let report = run(DEFAULT_SEED, false);
    assert!(
        report.cylinders_deposited >= 3,
        "{}",
        report.cylinders_deposited
    );
    assert_eq!(report.releases_elsewhere, 0);
    assert!(report.last_deposit_seconds < report.duration_seconds);
}

#[test]
fn a_handful_of_seeds_deposits_well_on_average() {
    let seeds = 0..8u64;
    let deposited: Vec<u32> = seeds
        .map(|seed| run(seed, false).cylinders_deposited)
        .collect();
    let mean = deposited.iter().sum::<u32>() as f64 / deposited.len() as f64;
    assert!(mean >= 3.0, "{deposited:?}");
}

#[test]
fn table1_rows_sum_to_the_duration_and_match_the_trace() {
    let report = run(DEFAULT_SEED, true);
    let table = &report.table1;
    let summed: f64 = table.rows.iter().map(|row| row.total_duration).sum();
    assert!((summed - report.duration_seconds).abs() < 1e-6);
    assert!((table.duration - 180.0).abs() < 1e-9);
    let bouts: usize = table.rows.iter().map(|row| row.freq).sum();
    assert_eq!(bouts, table.total.freq);
    assert_eq!(report.behaviour_switches as usize, bouts - 1);

    let trace = report.trace.as_ref().expect("trace recorded");
    let selections: Vec<Option<usize>> = trace.iter().map(|step| step.selected).collect();
    assert_eq!(&table1(&selections, sim::CONTROL_STEP_SECONDS), table);
}

#[test]
fn the_same_seed_gives_an_identical_trace() {
    let first = run(3, true);
    let second = run(3, true);
    assert_eq!(first.trace, second.trace);
    assert_eq!(
        trace_to_csv(first.trace.as_deref().unwrap_or_default()),
        trace_to_csv(second.trace.as_deref().unwrap_or_default())
    );
    assert_eq!(first.fitness.to_bits(), second.fitness.to_bits());
    let other = run(4, true);
    assert_ne!(first.trace, other.trace);
}

#[test]
fn a_deposit_in_a_corner_drops_hunger_and_a_pickup_precedes_it() {
    let report = run(DEFAULT_SEED, true);
    let trace = report.trace.as_ref().expect("trace recorded");
    let deposits: Vec<usize> = report
        .events
        .iter()
        .filter(|e| matches!(e.event, ForagingEvent::Deposit { .. }))
        .map(|e| e.step)
        .collect();
    assert_eq!(deposits.len() as u32, report.deposit_events);
    for &step in &deposits {
        let drop = trace[step - 1].hunger - trace[step].hunger;
        assert!(
            (drop - 0.05).abs() < 0.001,
            "hunger drop {drop} at step {step}"
        );
        assert_eq!(trace[step].selected, Some(CYLINDER_DEPOSIT));
    }
    let pickups = report
        .events
        .iter()
        .filter(|e| matches!(e.event, ForagingEvent::Pickup { .. }))
        .count();
    assert!(pickups as u32 >= report.deposit_events);
    // Fear only decays, hunger stays in [0, 1].
    assert!(trace.windows(2).all(|w| w[1].fear <= w[0].fear));
    assert!(trace.iter().all(|s| (0.0..=1.0).contains(&s.hunger)));
}

#[test]
fn with_specs_ungated_persistence_the_first_behaviour_never_lets_go() {
    // The reason for the goal-released persistence [choice]: with SPEC's signal alone the
    // selected behaviour's persistence outweighs every perceptual change.
    let mut config = ForagingConfig::reference();
    config.persistence_rule = PersistenceRule::Spec;
    config.duration_seconds = 60.0;
    let report = run_foraging(&config);
    assert_eq!(report.cylinders_deposited, 0);
    assert!(
        report.behaviour_switches <= 4,
        "{}",
        report.behaviour_switches
    );
}

#[test]
fn the_summary_over_seeds_does_not_depend_on_the_thread_count() {
    let mut config = ForagingConfig::reference();
    config.duration_seconds = 40.0;
    let seeds = [5, 6, 7];
    let one = summary_over_seeds(&config, &seeds, 1);
    let three = summary_over_seeds(&config, &seeds, 3);
    assert_eq!(one, three);
    assert_eq!(one.per_seed.len(), 3);
    assert_eq!(one.per_seed[1].seed, 6);
    let mean = one
        .per_seed
        .iter()
        .map(|r| f64::from(r.cylinders_deposited))
        .sum::<f64>()
        / 3.0;
    assert!((one.mean_deposited - mean).abs() < 1e-12);
    let markdown = one.to_markdown();
    assert!(markdown.contains("| 6. None |") && markdown.contains("| Total |"));
}
