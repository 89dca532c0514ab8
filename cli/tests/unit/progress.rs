//! Tests of `cli/src/progress.rs`.

use evolve_cli::testing::GenerationLines;
use proto::v1 as pb;

fn run(generation: u32, state: pb::RunState, jobs_done: u64) -> pb::Run {
    pb::Run {
        run_id: 3,
        name: "corner-seek".to_owned(),
        parameters: Some(pb::RunParameters {
            behaviour: pb::Behaviour::CornerSeek as i32,
            generations: 25,
            ..Default::default()
        }),
        state: state as i32,
        generation,
        best_fitness: Some(12.5),
        generation_jobs_done: jobs_done,
        generation_jobs_total: 600,
        ..Default::default()
    }
}

#[test]
fn a_line_per_generation_not_per_poll() {
    let mut lines = GenerationLines::default();
    let first = lines.line(&run(1, pb::RunState::Running, 10), 50.0);
    assert_eq!(
        first.as_deref(),
        Some(
            "run 3 \"corner-seek\": generation 1/25 running [corner-seek] best 12.500 mean - \
             | jobs 10/600 (50.0 evaluations/s)"
        )
    );
    assert_eq!(lines.line(&run(1, pb::RunState::Running, 300), 50.0), None);
    assert!(
        lines
            .line(&run(2, pb::RunState::Running, 0), 50.0)
            .is_some()
    );
    assert!(
        lines
            .line(&run(2, pb::RunState::Finished, 600), 0.0)
            .is_some()
    );
    assert_eq!(lines.line(&run(2, pb::RunState::Finished, 600), 0.0), None);
}
