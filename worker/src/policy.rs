//! The worker's batching and backoff policy: how many jobs to keep in hand, when to lease and
//! how many, when to submit, and how long to wait after an empty lease or a failed call. Pure
//! decisions on counts and durations the caller measured, at a `now` the caller passes in: this
//! module reads no clock, draws no random number, makes no call (that is [`mod@crate::run`]) and
//! holds no job (that is the trial pool).
//!
//! # Decisions
//! - **Jobs in hand** (queued + running + results not yet submitted) are kept near a target:
//!   `--batch` when given (at least 1); otherwise it adapts [choice] to the measured lease round
//!   trip and trial time (see `Policy::target_in_hand`): enough for the round trip plus
//!   [`BATCH_WORK`] of trials per thread, from `2 × threads` (long trials, or nothing measured
//!   yet) to `32 × threads` (trials of a few milliseconds, where each call would otherwise cost
//!   the coordinator a noticeable share of the cores). Large batches do not lengthen a
//!   generation's tail: towards its end the server deals jobs in shrinking guided shares.
//! - **Leasing**: the worker leases up to the target once the jobs in hand fall to half of it and
//!   no result is waiting (with results waiting, the submission leases: one call instead of two).
//!   Holding no job at all, it asks with a long poll ([`LONG_POLL`]).
//! - **Drained**: a lease (or a submission's lease) that brings fewer jobs than asked means the
//!   server has none to spare (the rest of the generation is in the workers' hands). The worker
//!   then leases on its own only once it holds nothing; until then only a submission asks for
//!   more, and it submits once the jobs queued or running are down to what the threads run
//!   (nothing queued any more), instead of one call per finished job.
//! - **Submitting**: results are submitted once the jobs queued or running are down to half the
//!   target (drained: to `threads`), with a lease for the jobs that top the target up when they
//!   are down to half of it; or once the oldest result has been held [`MAX_RESULT_HOLD`].
//! - **Empty leases**: the server held a long poll (it answered after at least half the wait it
//!   was allowed): ask again at once. Otherwise the first [`IDLE_POLLS_BEFORE_BACKOFF`] + 1 empty
//!   answers in a row are each followed by [`FIRST_IDLE_POLL`], and every further one doubles the
//!   wait, never beyond the server's `retry_after_ms` nor [`MAX_IDLE_POLL`], and never under
//!   1 ms [choice]. A lease that brings jobs starts the count again.
//! - **Backoff** after a failed call: [`BACKOFF_MIN`] doubling with each failure to
//!   [`BACKOFF_MAX`], times a jitter factor the caller draws from [`BACKOFF_JITTER`] (±25 %);
//!   any successful call starts it again.

use std::{ops::Range, time::Duration};

use tokio::time::Instant;

/// First wait after a failed call.
pub const BACKOFF_MIN: Duration = Duration::from_millis(100);
/// Longest wait between attempts (before jitter).
pub const BACKOFF_MAX: Duration = Duration::from_secs(10);
/// The range the jitter factor of a backoff is drawn from.
pub const BACKOFF_JITTER: Range<f64> = 0.75..1.25;
/// Longest wait for new jobs when the server has none, whatever it asks for.
pub const MAX_IDLE_POLL: Duration = Duration::from_secs(1);
/// Wait after an empty lease for the first [`IDLE_POLLS_BEFORE_BACKOFF`] + 1 empty answers in a
/// row; it doubles with each further one, up to the server's `retry_after_ms` (and
/// [`MAX_IDLE_POLL`]).
pub const FIRST_IDLE_POLL: Duration = Duration::from_millis(10);
/// Empty lease answers in a row after which the wait starts doubling (the next one still waits
/// [`FIRST_IDLE_POLL`], the one after it twice that).
pub const IDLE_POLLS_BEFORE_BACKOFF: u32 = 20;
/// How long a lease asked for while holding no job lets the server hold the call open until a
/// job is pending (a long poll: the next generation reaches the worker the moment it exists).
pub const LONG_POLL: Duration = Duration::from_secs(1);
/// The trial time a batch of jobs in hand covers per thread beyond a lease's round trip
/// [choice]: with trials of a few milliseconds a call every ~50 ms per thread, so the
/// coordinator's share of the cores stays small (its CPU per evaluation: `server/README.md`,
/// Throughput; see `Policy::target_in_hand`).
pub const BATCH_WORK: Duration = Duration::from_millis(100);
/// The longest a finished result is held to be submitted with others, counted from the moment
/// its trial thread left it (the submission itself may wait further for a call in flight).
pub const MAX_RESULT_HOLD: Duration = Duration::from_millis(500);

/// The most doublings of [`FIRST_IDLE_POLL`] (far beyond [`MAX_IDLE_POLL`] already).
const MAX_IDLE_DOUBLINGS: u32 = 10;
/// The most doublings of [`BACKOFF_MIN`] (far beyond [`BACKOFF_MAX`] already).
const MAX_BACKOFF_DOUBLINGS: u32 = 16;
/// The adaptive target per thread never exceeds this before it is clamped to
/// `Policy::max_in_hand`.
const MAX_ROUND_TRIPS_PER_THREAD: f64 = 64.0;

/// An exponentially weighted moving average of durations, in seconds (each new sample weighs
/// 0.2).
#[derive(Clone, Copy, Debug, Default)]
struct Average {
    seconds: Option<f64>,
}

impl Average {
    fn add(&mut self, sample: Duration) {
        let sample = sample.as_secs_f64();
        self.seconds = Some(match self.seconds {
            None => sample,
            Some(mean) => 0.8 * mean + 0.2 * sample,
        });
    }
}

/// What the worker holds at one moment: the counts the policy decides on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Held {
    /// Jobs leased and not finished (queued or running on a thread).
    pub running: usize,
    /// Finished results the server has not accepted yet.
    pub unsubmitted: usize,
    /// When the oldest of the unsubmitted results finished.
    pub unsubmitted_since: Option<Instant>,
}

impl Held {
    /// Every job in hand: running, queued, or finished and not yet submitted.
    pub fn in_hand(&self) -> usize {
        self.running + self.unsubmitted
    }

    /// When the oldest unsubmitted result must be submitted (`None`: no result is held).
    pub fn hold_deadline(&self) -> Option<Instant> {
        if self.unsubmitted == 0 {
            return None;
        }
        self.unsubmitted_since.map(|since| since + MAX_RESULT_HOLD)
    }
}

/// The answer to a lease call, as the policy needs it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LeaseAnswer {
    /// Jobs asked for.
    pub asked: usize,
    /// Jobs the server sent.
    pub received: usize,
    /// From sending the call to its answer.
    pub round_trip: Duration,
    /// How long the server was allowed to hold the call (see [`Policy::lease_wait`]).
    pub long_poll: Duration,
    /// The wait the server asked for before the next lease (`retry_after_ms`).
    pub retry_after: Duration,
}

/// The batching policy: the configured batch and threads, what it has measured, and what the
/// last answers said.
#[derive(Clone, Debug)]
pub(crate) struct Policy {
    threads: usize,
    batch: Option<usize>,
    /// How long a lease call (or a submission that leased) takes.
    lease_time: Average,
    /// How long a trial takes.
    trial_time: Average,
    /// The last lease brought fewer jobs than asked: the server has none to spare until one of
    /// its generations ends, so the worker does not lease on its own while it holds any job.
    drained: bool,
    /// Empty lease answers in a row (not counting held long polls).
    idle_polls: u32,
}

impl Policy {
    /// A policy for `threads` trial threads; `batch`: the jobs to keep in hand (`None`: adapted).
    pub fn new(threads: usize, batch: Option<usize>) -> Policy {
        Policy {
            threads,
            batch,
            lease_time: Average::default(),
            trial_time: Average::default(),
            drained: false,
            idle_polls: 0,
        }
    }

    /// The smallest adaptive target of jobs in hand.
    fn min_in_hand(&self) -> usize {
        2 * self.threads
    }

    /// The largest adaptive target of jobs in hand.
    fn max_in_hand(&self) -> usize {
        32 * self.threads
    }

    /// How many jobs to keep in hand: `batch` when given (at least 1); otherwise twice what keeps
    /// every thread busy for a lease call's round trip plus [`BATCH_WORK`] (the worker submits
    /// and leases again at half of it): `threads × 2 × ⌈(lease time + BATCH_WORK) / trial time⌉`,
    /// between `2 × threads` and `32 × threads`, and `2 × threads` until both times are measured.
    /// Short trials go in large batches (few calls per trial; the server's guided shares keep a
    /// generation's tail short), long ones two at a time.
    pub fn target_in_hand(&self) -> usize {
        if let Some(batch) = self.batch {
            return batch.max(1);
        }
        let per_thread = match (self.lease_time.seconds, self.trial_time.seconds) {
            (Some(lease), Some(trial)) if trial > 0.0 => {
                2 * ((lease + BATCH_WORK.as_secs_f64()) / trial)
                    .ceil()
                    .min(MAX_ROUND_TRIPS_PER_THREAD) as usize
            }
            _ => 2,
        };
        (self.threads * per_thread).clamp(self.min_in_hand(), self.max_in_hand())
    }

    /// The jobs still queued or running at or below which the results are submitted (and a trial
    /// thread wakes the network task): half the target in hand, or, drained, what the threads
    /// run (nothing queued any more: the server has none to spare, so nothing is gained by
    /// holding the results, and the call asks again while the last trials run).
    pub fn submit_threshold(&self) -> usize {
        if self.drained {
            self.threads
        } else {
            self.target_in_hand() / 2
        }
    }

    /// Whether to lease on its own (without a submission): no result is waiting (the submission
    /// will lease), the jobs in hand are down to half the target, and the worker is not drained
    /// while it still holds a job.
    pub fn wants_lease(&self, held: Held) -> bool {
        held.unsubmitted == 0
            && held.in_hand() <= self.target_in_hand() / 2
            && !(self.drained && held.in_hand() > 0)
    }

    /// How many jobs a lease asks for: up to the target in hand (0: no call).
    pub fn lease_size(&self, held: Held) -> usize {
        self.target_in_hand().saturating_sub(held.in_hand())
    }

    /// How long the server may hold a lease call until a job is pending: [`LONG_POLL`] when the
    /// worker holds nothing (it cannot need to submit or heartbeat meanwhile), else not at all.
    pub fn lease_wait(&self, held: Held) -> Duration {
        if held.in_hand() == 0 {
            LONG_POLL
        } else {
            Duration::ZERO
        }
    }

    /// Records a lease's answer; returns how long to wait before leasing again (`None`: at once).
    pub fn lease_answered(&mut self, answer: LeaseAnswer) -> Option<Duration> {
        self.drained = answer.received < answer.asked;
        if answer.received > 0 {
            self.idle_polls = 0;
            self.lease_time.add(answer.round_trip);
            return None;
        }
        if !answer.long_poll.is_zero() && answer.round_trip >= answer.long_poll / 2 {
            // The server held the call: ask again at once (it holds the next one too).
            self.idle_polls = 0;
            return None;
        }
        Some(self.next_idle_poll(answer.retry_after))
    }

    /// The wait after an empty answer the server did not hold: steady short polls first (a
    /// generation boundary lasts tens of milliseconds), then doubling.
    fn next_idle_poll(&mut self, retry_after: Duration) -> Duration {
        let doublings = self
            .idle_polls
            .saturating_sub(IDLE_POLLS_BEFORE_BACKOFF)
            .min(MAX_IDLE_DOUBLINGS);
        let doubling = FIRST_IDLE_POLL.saturating_mul(1 << doublings);
        self.idle_polls = self.idle_polls.saturating_add(1);
        doubling
            .min(retry_after)
            .min(MAX_IDLE_POLL)
            .max(Duration::from_millis(1))
    }

    /// How many jobs a submission asks for in the same call: those that top the target in hand
    /// up, when the jobs still queued or running are down to half of it (else none).
    pub fn submission_lease_size(&self, running: usize) -> usize {
        let target = self.target_in_hand();
        if running <= target / 2 {
            target.saturating_sub(running)
        } else {
            0
        }
    }

    /// Records a submission's answer: `asked` jobs wanted with it, `received` came, in
    /// `round_trip`. A submission that asked for none leaves the drained state as it was.
    pub fn submission_answered(&mut self, asked: usize, received: usize, round_trip: Duration) {
        if asked > 0 {
            self.drained = received < asked;
        }
        if received > 0 {
            self.idle_polls = 0;
            self.lease_time.add(round_trip);
        }
    }

    /// Records a trial's duration.
    pub fn trial_finished(&mut self, elapsed: Duration) {
        self.trial_time.add(elapsed);
    }

    /// Whether to submit the held results `now` [choice]: once the jobs still queued or running
    /// are down to [`Policy::submit_threshold`] (the moment the worker would lease again, so one
    /// call does both), or once the oldest has waited [`MAX_RESULT_HOLD`]. Holding them meanwhile
    /// delays no generation: the worker still has jobs of its own to finish first.
    pub fn should_submit(&self, held: Held, now: Instant) -> bool {
        let ready = held.running <= self.submit_threshold();
        held.unsubmitted > 0 && (ready || held.hold_deadline().is_some_and(|at| at <= now))
    }
}

/// Exponential backoff after failed calls.
#[derive(Debug, Default)]
pub(crate) struct Backoff {
    /// Failed calls since the last success.
    failures: u32,
}

impl Backoff {
    /// The wait before the next attempt, counting one more failure: [`BACKOFF_MIN`] doubled per
    /// earlier failure, at most [`BACKOFF_MAX`], times `jitter` (the caller draws it from
    /// [`BACKOFF_JITTER`]).
    pub fn next_delay(&mut self, jitter: f64) -> Duration {
        let doubling = BACKOFF_MIN.saturating_mul(1 << self.failures.min(MAX_BACKOFF_DOUBLINGS));
        self.failures = self.failures.saturating_add(1);
        doubling.min(BACKOFF_MAX).mul_f64(jitter)
    }

    /// A call succeeded: the next failure waits [`BACKOFF_MIN`] again.
    pub fn reset(&mut self) {
        self.failures = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(millis: u64) -> Duration {
        Duration::from_millis(millis)
    }

    fn held(running: usize, unsubmitted: usize) -> Held {
        Held {
            running,
            unsubmitted,
            unsubmitted_since: None,
        }
    }

    /// A lease answer the server did not hold (no long poll allowed).
    fn answer(asked: usize, received: usize, retry_after: Duration) -> LeaseAnswer {
        LeaseAnswer {
            asked,
            received,
            round_trip: ms(5),
            long_poll: Duration::ZERO,
            retry_after,
        }
    }

    /// A policy for `threads` threads that measured one lease of `lease` and one trial of `trial`.
    fn measured(threads: usize, lease: Duration, trial: Duration) -> Policy {
        let mut policy = Policy::new(threads, None);
        policy.trial_finished(trial);
        let asked = policy.lease_size(Held::default());
        assert_eq!(
            policy.lease_answered(LeaseAnswer {
                round_trip: lease,
                ..answer(asked, asked, ms(100))
            }),
            None
        );
        policy
    }

    #[test]
    fn the_target_is_two_jobs_per_thread_until_both_times_are_measured() {
        let mut policy = Policy::new(3, None);
        assert_eq!(policy.target_in_hand(), 6);
        assert_eq!(policy.submit_threshold(), 3);
        // Trials alone are not enough: the lease's round trip is not known yet.
        policy.trial_finished(ms(1));
        assert_eq!(policy.target_in_hand(), 6);
    }

    #[test]
    fn the_target_in_hand_follows_the_measured_lease_and_trial_times() {
        // (30 ms + 100 ms) / 40 ms = 3.25 → 4 trials per round trip, twice that per thread.
        let policy = measured(4, ms(30), ms(40));
        assert_eq!(policy.target_in_hand(), 4 * 2 * 4);
        assert_eq!(policy.submit_threshold(), 16);
        // Trials of a millisecond: capped at 32 per thread.
        assert_eq!(measured(4, ms(30), ms(1)).target_in_hand(), 32 * 4);
        // Trials of ten seconds: two per thread.
        assert_eq!(
            measured(4, ms(30), Duration::from_secs(10)).target_in_hand(),
            2 * 4
        );
        // A zero trial time measures nothing: the smallest target.
        assert_eq!(measured(4, ms(30), Duration::ZERO).target_in_hand(), 2 * 4);
    }

    #[test]
    fn the_measured_times_are_moving_averages() {
        // Trials of 10 ms then 60 ms average 0.8 × 10 + 0.2 × 60 = 20 ms:
        // (30 ms + 100 ms) / 20 ms = 6.5 → 7 per round trip, 14 per thread (the last sample
        // alone, 60 ms, would give 6).
        let mut policy = measured(1, ms(30), ms(10));
        policy.trial_finished(ms(60));
        assert_eq!(policy.target_in_hand(), 14);
    }

    #[test]
    fn a_given_batch_overrides_the_adaptive_target() {
        let mut policy = Policy::new(4, Some(5));
        policy.trial_finished(ms(1));
        policy.lease_answered(answer(5, 5, ms(100)));
        assert_eq!(policy.target_in_hand(), 5);
        assert_eq!(policy.submit_threshold(), 2);
        assert_eq!(Policy::new(4, Some(0)).target_in_hand(), 1);
    }

    #[test]
    fn the_worker_leases_at_half_the_target_and_only_without_results_waiting() {
        let policy = Policy::new(2, None); // target 4
        assert!(policy.wants_lease(held(0, 0)));
        assert!(policy.wants_lease(held(2, 0)));
        assert!(!policy.wants_lease(held(3, 0)));
        assert!(
            !policy.wants_lease(held(0, 1)),
            "the submission will lease instead"
        );
        assert_eq!(policy.lease_size(held(2, 0)), 2);
        assert_eq!(policy.lease_size(held(5, 1)), 0);
        assert_eq!(policy.submission_lease_size(2), 2);
        assert_eq!(policy.submission_lease_size(3), 0);
    }

    #[test]
    fn holding_nothing_the_worker_lets_the_server_hold_the_lease() {
        let policy = Policy::new(2, None);
        assert_eq!(policy.lease_wait(held(0, 0)), LONG_POLL);
        assert_eq!(policy.lease_wait(held(1, 0)), Duration::ZERO);
        assert_eq!(policy.lease_wait(held(0, 1)), Duration::ZERO);
    }

    #[test]
    fn a_short_lease_drains_the_worker_until_a_submission_leases_in_full() {
        let mut policy = Policy::new(1, Some(8));
        assert_eq!(policy.submit_threshold(), 4);
        assert_eq!(policy.lease_answered(answer(8, 3, ms(100))), None);
        // Drained: no lease of its own while it holds a job, however few.
        assert!(!policy.wants_lease(held(1, 0)));
        assert!(policy.wants_lease(held(0, 0)));
        // Results go back once nothing is queued (one thread: one job running).
        assert_eq!(policy.submit_threshold(), 1);
        // A submission that asked for no jobs changes nothing.
        policy.submission_answered(0, 0, ms(5));
        assert!(!policy.wants_lease(held(1, 0)));
        // A submission whose lease came back short keeps it drained...
        policy.submission_answered(7, 6, ms(5));
        assert!(!policy.wants_lease(held(1, 0)));
        // ...one that brought every job asked for ends it.
        policy.submission_answered(7, 7, ms(5));
        assert!(policy.wants_lease(held(1, 0)));
        assert_eq!(policy.submit_threshold(), 4);
        // So does a full lease.
        policy.lease_answered(answer(8, 3, ms(100)));
        policy.lease_answered(answer(4, 4, ms(100)));
        assert!(policy.wants_lease(held(1, 0)));
    }

    #[test]
    fn results_are_submitted_at_the_threshold_or_at_the_hold_deadline() {
        let base = Instant::now();
        let policy = Policy::new(4, None); // target 8, threshold 4
        let waiting = Held {
            running: 6,
            unsubmitted: 1,
            unsubmitted_since: Some(base),
        };
        assert_eq!(waiting.hold_deadline(), Some(base + MAX_RESULT_HOLD));
        assert!(!policy.should_submit(waiting, base));
        assert!(!policy.should_submit(waiting, base + MAX_RESULT_HOLD - ms(1)));
        assert!(policy.should_submit(waiting, base + MAX_RESULT_HOLD));
        // At the threshold they go at once.
        let ready = Held {
            running: 4,
            ..waiting
        };
        assert!(policy.should_submit(ready, base));
        // Nothing to submit: never, and no deadline.
        let empty = Held {
            running: 0,
            unsubmitted: 0,
            unsubmitted_since: Some(base),
        };
        assert_eq!(empty.hold_deadline(), None);
        assert!(!policy.should_submit(empty, base + Duration::from_secs(60)));
    }

    #[test]
    fn empty_leases_poll_steadily_then_double_up_to_the_caps() {
        let mut policy = Policy::new(1, None);
        let waits: Vec<Duration> = (0..IDLE_POLLS_BEFORE_BACKOFF + 9)
            .map(|_| {
                policy
                    .lease_answered(answer(2, 0, Duration::from_secs(5)))
                    .expect("a wait")
            })
            .collect();
        let steady = IDLE_POLLS_BEFORE_BACKOFF as usize + 1;
        assert!(waits[..steady].iter().all(|&wait| wait == FIRST_IDLE_POLL));
        assert_eq!(
            waits[steady..],
            [
                ms(20),
                ms(40),
                ms(80),
                ms(160),
                ms(320),
                ms(640),
                MAX_IDLE_POLL,
                MAX_IDLE_POLL
            ]
        );
        // The server's retry_after caps it lower, but never under a millisecond.
        assert_eq!(policy.lease_answered(answer(2, 0, ms(300))), Some(ms(300)));
        assert_eq!(
            policy.lease_answered(answer(2, 0, Duration::ZERO)),
            Some(ms(1))
        );
        // A lease that brings jobs starts the count again.
        policy.lease_answered(answer(2, 1, ms(100)));
        assert_eq!(
            policy.lease_answered(answer(2, 0, Duration::from_secs(5))),
            Some(FIRST_IDLE_POLL)
        );
    }

    #[test]
    fn a_long_poll_the_server_held_is_asked_again_at_once() {
        let mut policy = Policy::new(1, None);
        for _ in 0..30 {
            policy.lease_answered(answer(2, 0, Duration::from_secs(5)));
        }
        let long_poll = |round_trip| LeaseAnswer {
            round_trip,
            long_poll: LONG_POLL,
            ..answer(2, 0, Duration::from_secs(5))
        };
        assert_eq!(policy.lease_answered(long_poll(LONG_POLL / 2)), None);
        // And the idle count starts again.
        assert_eq!(
            policy.lease_answered(answer(2, 0, Duration::from_secs(5))),
            Some(FIRST_IDLE_POLL)
        );
        // A server that answered a long poll at once did not hold it: a short poll.
        assert_eq!(
            policy.lease_answered(long_poll(LONG_POLL / 2 - ms(1))),
            Some(FIRST_IDLE_POLL)
        );
    }

    #[test]
    fn backoff_doubles_from_the_minimum_and_caps_at_the_maximum() {
        let mut backoff = Backoff::default();
        let delays: Vec<Duration> = (0..10).map(|_| backoff.next_delay(1.0)).collect();
        assert_eq!(
            delays,
            [
                ms(100),
                ms(200),
                ms(400),
                ms(800),
                ms(1600),
                ms(3200),
                ms(6400),
                BACKOFF_MAX,
                BACKOFF_MAX,
                BACKOFF_MAX
            ]
        );
        // Many failures later it is still capped.
        for _ in 0..100 {
            backoff.next_delay(1.0);
        }
        assert_eq!(backoff.next_delay(1.0), BACKOFF_MAX);
        // The jitter scales the capped wait.
        assert_eq!(backoff.next_delay(1.2), BACKOFF_MAX.mul_f64(1.2));
        backoff.reset();
        assert_eq!(backoff.next_delay(BACKOFF_JITTER.start), ms(75));
        assert_eq!(backoff.next_delay(1.0), ms(200));
    }
}
