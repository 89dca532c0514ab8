//! Tests of `cli/src/plot/trajectory.rs`.

use evolve_cli::testing::trajectory_runs as runs;

#[test]
fn runs_split_where_the_label_changes_and_overlap_by_one_point() {
    let labels = [Some(0), Some(0), None, None, Some(2)];
    assert_eq!(
        runs(&labels, 5),
        vec![(Some(0), 0, 3), (None, 2, 5), (Some(2), 4, 5)]
    );
    assert_eq!(runs(&[], 0), vec![]);
}
