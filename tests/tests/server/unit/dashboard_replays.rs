//! Unit tests of `evolve_server::dashboard::replays`.

use std::sync::Arc;

use evo::GenomeId;
use evo::{Behaviour, JobId};
use evolve_server::dashboard::replays::*;
use evolve_server::store::LeasedJob;
use evolve_server::store::{FitnessTask, TaskSpec};
use tokio::sync::watch;

fn job() -> LeasedJob {
    LeasedJob {
        job_id: JobId(5),
        lease_token: String::new(),
        seed: 9,
        task: TaskSpec::Fitness(FitnessTask {
            behaviour: Behaviour::WallSeek,
            weights: vec![0.0; 40],
            control_steps: 10,
        }),
    }
}

const TRACE: &str = r#"{"format":"evolve-replay/1","frames":[{"t":0}]}"#;

#[test]
fn a_replay_is_queued_once_leased_once_and_kept() {
    let (_stop, stopping) = watch::channel(false);
    let replays = Replays::new(stopping);
    let key = (GenomeId(3), 0);
    assert!(matches!(replays.request(key, job), ReplayState::Pending));
    assert!(matches!(replays.request(key, job), ReplayState::Pending));
    let leased = replays.lease().expect("queued");
    assert_eq!(leased.job.expect("job").seed, 9);
    assert!(replays.lease().is_none(), "queued twice");
    replays
        .finish(
            leased.replay_id,
            ReplayState::Ready(Arc::new(TRACE.to_owned())),
        )
        .expect("finish");
    assert!(matches!(replays.request(key, job), ReplayState::Ready(_)));
    let again = replays.finish(leased.replay_id, ReplayState::Failed("x".to_owned()));
    assert_eq!(
        again.expect_err("twice").code(),
        tonic::Code::FailedPrecondition
    );
    assert_eq!(
        replays
            .finish(99, ReplayState::Failed("x".to_owned()))
            .expect_err("unknown")
            .code(),
        tonic::Code::NotFound
    );
}

#[test]
fn only_a_replay_document_is_a_trace() {
    assert_eq!(trace_problem(TRACE), None);
    assert!(trace_problem("{").expect("bad").contains("not JSON"));
    assert!(
        trace_problem(r#"{"format":"x","frames":[1]}"#)
            .expect("bad")
            .contains("format")
    );
    assert!(
        trace_problem(r#"{"format":"evolve-replay/1","frames":[]}"#)
            .expect("bad")
            .contains("no frames")
    );
}
