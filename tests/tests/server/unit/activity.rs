//! Unit tests of `evolve_server::activity`.

use std::collections::BTreeMap;

use evo::{JobId, RunId};
use evolve_server::activity::*;

fn submission(at_ms: i64, worker: &str, jobs: &[i64]) -> Submission {
    Submission {
        at_ms,
        worker_id: worker.to_owned(),
        job_ids: jobs.iter().map(|&id| JobId(id)).collect(),
    }
}

/// Jobs 1..=10 belong to run 1, 11..=20 to run 2.
fn runs() -> BTreeMap<JobId, RunId> {
    (1..=20)
        .map(|id| (JobId(id), RunId(if id <= 10 { 1 } else { 2 })))
        .collect()
}

#[test]
fn results_count_for_their_own_runs_over_the_window() {
    let meter = ActivityMeter::new(0);
    meter.record(submission(100_000, "a", &[1, 2, 3, 11]));
    meter.record(submission(110_000, "b", &[4, 12]));
    let queued = meter.take_queued(120_000);
    assert_eq!(queued.len(), 2);
    assert!(meter.take_queued(120_000).is_empty(), "taken once");
    meter.attribute(&queued, &runs());
    // Within the last lease period (5 s) of 112 s only b submitted, for both runs.
    let report = meter.report(112_000, 5_000, &[]);
    assert_eq!(report[&RunId(1)].live_workers, 1);
    assert_eq!(report[&RunId(2)].live_workers, 1);
    let report = meter.report(120_000, 5_000, &[]);
    assert_eq!(report[&RunId(1)].evaluations_per_second, 4.0 / 60.0);
    assert_eq!(report[&RunId(2)].evaluations_per_second, 2.0 / 60.0);
    assert_eq!(
        report[&RunId(1)].live_workers,
        0,
        "nobody submitted since 115 s"
    );
}

#[test]
fn lease_holders_are_live_and_old_results_drop_out() {
    let meter = ActivityMeter::new(0);
    meter.record(submission(1_000, "a", &[1]));
    meter.attribute(&meter.take_queued(1_000), &runs());
    let holders = vec![(RunId(2), "a".to_owned()), (RunId(2), "b".to_owned())];
    let report = meter.report(70_000, 5_000, &holders);
    assert!(!report.contains_key(&RunId(1)), "{report:?}");
    assert_eq!(
        report[&RunId(2)],
        RunActivity {
            evaluations_per_second: 0.0,
            live_workers: 2
        }
    );
}

#[test]
fn queued_submissions_older_than_the_window_are_dropped_unread() {
    let meter = ActivityMeter::new(0);
    meter.record(submission(1_000, "a", &[1]));
    meter.record(submission(62_000, "a", &[2]));
    assert_eq!(
        meter.take_queued(62_000),
        vec![submission(62_000, "a", &[2])]
    );
    meter.record(submission(63_000, "a", &[]));
    assert!(meter.take_queued(63_000).is_empty());
}

#[test]
fn a_young_server_divides_by_its_age() {
    let meter = ActivityMeter::new(10_000);
    meter.record(submission(12_000, "a", &[1, 2, 3, 4]));
    meter.attribute(&meter.take_queued(14_000), &runs());
    let report = meter.report(14_000, 5_000, &[]);
    assert_eq!(report[&RunId(1)].evaluations_per_second, 1.0);
}
