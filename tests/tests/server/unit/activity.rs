//! Unit tests of `evolve_server::activity`.

use evo::RunId;
use evolve_server::activity::*;

fn submission(at_ms: i64, worker: &str, per_run: &[(i64, u64)]) -> Submission {
    Submission {
        at_ms,
        worker_id: worker.to_owned(),
        per_run: per_run.iter().map(|&(run, n)| (RunId(run), n)).collect(),
    }
}

#[test]
fn results_count_for_their_own_runs_over_the_window() {
    let meter = ActivityMeter::new(0);
    meter.record(submission(100_000, "a", &[(1, 3), (2, 1)]));
    meter.record(submission(110_000, "b", &[(1, 1), (2, 1)]));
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
    meter.record(submission(1_000, "a", &[(1, 1)]));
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
fn a_run_keeps_only_the_last_minute_even_when_nobody_asks() {
    let meter = ActivityMeter::new(0);
    meter.record(submission(1_000, "a", &[(1, 5)]));
    meter.record(submission(62_000, "a", &[(1, 2)]));
    // The second at 1 s fell out of the window when 62 s was recorded, before any report.
    let report = meter.report(62_000, 5_000, &[]);
    assert_eq!(report[&RunId(1)].evaluations_per_second, 2.0 / 60.0);
    // A run given no result is not counted, nor its submitter live for it.
    meter.record(submission(63_000, "b", &[(3, 0)]));
    assert!(!meter.report(63_000, 5_000, &[]).contains_key(&RunId(3)));
}

#[test]
fn late_submissions_count_in_their_own_second() {
    let meter = ActivityMeter::new(0);
    meter.record(submission(120_000, "a", &[(1, 1)]));
    meter.record(submission(118_500, "b", &[(1, 2)]));
    meter.record(submission(119_000, "b", &[(1, 4)]));
    // The window of each report holds the seconds after its own second less 60: at 177 s all
    // three, at 178 s those from 119 s, at 179 s only the one at 120 s.
    assert_eq!(
        meter.report(177_000, 5_000, &[])[&RunId(1)].evaluations_per_second,
        7.0 / 60.0
    );
    assert_eq!(
        meter.report(178_700, 5_000, &[])[&RunId(1)].evaluations_per_second,
        5.0 / 60.0
    );
    assert_eq!(
        meter.report(179_500, 5_000, &[])[&RunId(1)].evaluations_per_second,
        1.0 / 60.0
    );
}

#[test]
fn a_young_server_divides_by_its_age() {
    let meter = ActivityMeter::new(10_000);
    meter.record(submission(12_000, "a", &[(1, 4)]));
    let report = meter.report(14_000, 5_000, &[]);
    assert_eq!(report[&RunId(1)].evaluations_per_second, 1.0);
}
