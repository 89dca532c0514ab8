//! The trial threads and their queue: `threads` plain std threads take jobs from a shared queue
//! (a mutex and a condition variable, held only while pushing or popping, never across an
//! `.await`), run them with the [`Executor`] and leave the results in the queue with the
//! trials' duration. A thread takes the next job together with the queued jobs right behind it
//! that run with it in one world ([`run_together`]: fitness trials of the same behaviour and
//! length), up to an even share of the queue and the worker's `trials_together` (by default
//! [`MAX_JOBS_PER_TAKE`]; [`jobs_to_take`]); any other job it takes alone. A thread wakes the network task (a signal on a tokio channel) only when the jobs
//! left unfinished fall to the threshold the task set (so the last job always wakes it);
//! otherwise the task collects the results when it chooses, with the moment the first of them
//! was left. A batch of results costs the task a wake-up or two instead of one each (each is a
//! context switch on the cores the trials need).
//!
//! Not a policy (how many jobs to hold, when to submit: `crate::policy`) and no networking
//! ([`mod@crate::run`]).

use std::{
    collections::VecDeque,
    sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError},
    time::{Duration, Instant},
};

use proto::v1::{Job, JobResult};
use tokio::sync::mpsc;

use crate::execute::{ExecuteError, run_together};

/// The number of cores available to this process (1 if unknown): the default size of every
/// pool of trial threads (the worker's, the CLI's foraging and re-evaluation runs).
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Runs jobs and returns their results in the same order.
pub type RunJobs = dyn Fn(&[Job]) -> Vec<Result<JobResult, ExecuteError>> + Send + Sync;

/// The function the trial threads run jobs with (the real one is [`crate::execute_all`]; tests
/// may inject another, e.g. through [`one_at_a_time`]).
pub type Executor = Arc<RunJobs>;

/// An [`Executor`] that runs each job with `run`, one after the other.
pub fn one_at_a_time(
    run: impl Fn(&Job) -> Result<JobResult, ExecuteError> + Send + Sync + 'static,
) -> Executor {
    Arc::new(move |jobs: &[Job]| jobs.iter().map(&run).collect())
}

/// The most jobs a thread takes from the queue at once by default: the batch size of
/// [`sim::trial::TRIALS_PER_BATCH`]. `--trials-together` (`WorkerConfig::trials_together`) sets
/// another.
pub const MAX_JOBS_PER_TAKE: usize = sim::trial::TRIALS_PER_BATCH;

/// How many of `queued` (≥ 1) jobs a thread takes, with `threads` threads sharing them: an even
/// share rounded up, at least 1 and at most `cap`, so no thread takes work another would have
/// started at once.
pub fn jobs_to_take(queued: usize, threads: usize, cap: usize) -> usize {
    queued.div_ceil(threads.max(1)).clamp(1, cap.max(1))
}

/// A finished job on its way back from a thread.
pub(crate) struct Done {
    pub job: Job,
    pub outcome: Result<JobResult, ExecuteError>,
    /// How long the trial took.
    pub elapsed: Duration,
}

/// The results the threads left since the network task last took them.
pub(crate) struct Finished {
    /// In the order the threads finished them.
    pub done: Vec<Done>,
    /// When the first of them was left (`None`: there are none).
    pub first_at: Option<Instant>,
}

/// The trial threads and their queue.
pub(crate) struct Pool {
    queue: Arc<Queue>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

#[derive(Default)]
struct Queue {
    state: Mutex<QueueState>,
    ready: Condvar,
}

#[derive(Default)]
struct QueueState {
    jobs: VecDeque<Job>,
    closed: bool,
    /// Results the network task has not collected yet.
    finished: Vec<Done>,
    /// When the first of `finished` was left.
    first_finished_at: Option<Instant>,
    /// Jobs pushed and neither finished nor taken back (queued or running).
    unfinished: usize,
    /// A thread wakes the network task when `unfinished` falls to this or below.
    wake_at: usize,
}

impl Queue {
    fn lock(&self) -> MutexGuard<'_, QueueState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Pool {
    /// Starts `threads` trial threads running jobs with `executor`, taking up to `together` of
    /// them at once; each sends on `wake` when the unfinished jobs fall to the wake threshold (0
    /// until [`Pool::wake_at`] sets it).
    pub fn start(
        threads: usize,
        together: usize,
        executor: Executor,
        wake: mpsc::UnboundedSender<()>,
    ) -> std::io::Result<Pool> {
        let queue = Arc::new(Queue::default());
        let mut handles = Vec::with_capacity(threads);
        for index in 0..threads {
            let queue = Arc::clone(&queue);
            let executor = Arc::clone(&executor);
            let wake = wake.clone();
            let handle = std::thread::Builder::new()
                .name(format!("trial-{index}"))
                .spawn(move || trial_thread(&queue, threads, together, &*executor, &wake))?;
            handles.push(handle);
        }
        Ok(Pool {
            queue,
            threads: handles,
        })
    }

    /// Queues `jobs` behind those already queued.
    pub fn push(&self, jobs: Vec<Job>) {
        let mut state = self.queue.lock();
        state.unfinished += jobs.len();
        state.jobs.extend(jobs);
        drop(state);
        self.queue.ready.notify_all();
    }

    /// Keeps the queued jobs for which `keep` holds; returns the others.
    pub fn retain(&self, keep: impl Fn(&Job) -> bool) -> Vec<Job> {
        let mut state = self.queue.lock();
        let (kept, dropped): (VecDeque<Job>, VecDeque<Job>) = std::mem::take(&mut state.jobs)
            .into_iter()
            .partition(|job| keep(job));
        state.jobs = kept;
        state.unfinished -= dropped.len();
        dropped.into()
    }

    /// Takes every queued job out.
    pub fn drain(&self) -> Vec<Job> {
        let mut state = self.queue.lock();
        let jobs: Vec<Job> = state.jobs.drain(..).collect();
        state.unfinished -= jobs.len();
        jobs
    }

    /// Takes the results the threads have left since the last call, and when the first of
    /// them was left.
    pub fn take_finished(&self) -> Finished {
        let mut state = self.queue.lock();
        Finished {
            done: std::mem::take(&mut state.finished),
            first_at: state.first_finished_at.take(),
        }
    }

    /// Sets how few unfinished jobs (queued or running) make a thread wake the network task.
    pub fn wake_at(&self, unfinished: usize) {
        self.queue.lock().wake_at = unfinished;
    }

    /// Lets the threads finish the queue and exit (the process does not wait for them).
    pub fn close(&mut self) {
        self.queue.lock().closed = true;
        self.queue.ready.notify_all();
        for handle in self.threads.drain(..) {
            if handle.is_finished() {
                let _ = handle.join();
            }
        }
    }
}

fn trial_thread(
    queue: &Queue,
    threads: usize,
    together: usize,
    executor: &RunJobs,
    wake: &mpsc::UnboundedSender<()>,
) {
    loop {
        let mut waited_since = None;
        let jobs: Vec<Job> = {
            let mut state = queue.lock();
            loop {
                let share = jobs_to_take(state.jobs.len(), threads, together);
                if let Some(first) = state.jobs.pop_front() {
                    let mut jobs = vec![first];
                    while jobs.len() < share
                        && state
                            .jobs
                            .front()
                            .is_some_and(|next| run_together(&jobs[0], next))
                    {
                        jobs.extend(state.jobs.pop_front());
                    }
                    break jobs;
                }
                if state.closed {
                    return;
                }
                waited_since.get_or_insert_with(Instant::now);
                state = queue
                    .ready
                    .wait(state)
                    .unwrap_or_else(PoisonError::into_inner);
            }
        };
        if let Some(since) = waited_since {
            tracing::debug!(
                ms = since.elapsed().as_secs_f64() * 1000.0,
                "trial thread waited for a job"
            );
        }
        let started = Instant::now();
        let outcomes = executor(&jobs);
        let elapsed = started.elapsed();
        tracing::trace!(
            jobs = jobs.len(),
            ms = elapsed.as_secs_f64() * 1000.0,
            "ran jobs"
        );
        // Each job's share of the time the jobs took together.
        let each = elapsed / u32::try_from(jobs.len()).unwrap_or(u32::MAX).max(1);
        let count = jobs.len();
        let wake_task = {
            let mut state = queue.lock();
            let mut outcomes = outcomes.into_iter();
            for job in jobs {
                let job_id = job.job_id;
                let outcome = outcomes.next().unwrap_or_else(|| {
                    Err(ExecuteError::InvalidTrial {
                        job_id,
                        reason: "the executor returned no result for it".to_owned(),
                    })
                });
                state.finished.push(Done {
                    job,
                    outcome,
                    elapsed: each,
                });
            }
            state.first_finished_at.get_or_insert_with(Instant::now);
            state.unfinished = state.unfinished.saturating_sub(count);
            state.unfinished <= state.wake_at
        };
        if wake_task && wake.send(()).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jobs(count: i64) -> Vec<Job> {
        (1..=count)
            .map(|job_id| Job {
                job_id,
                ..Job::default()
            })
            .collect()
    }

    /// Runs `count` instant jobs on one thread with the wake threshold at `wake_at`; returns
    /// the wake-ups and the results left in the queue.
    async fn wakes_for(count: i64, wake_at: usize) -> (usize, Finished) {
        let executor = one_at_a_time(|job: &Job| {
            Ok(JobResult {
                job_id: job.job_id,
                ..JobResult::default()
            })
        });
        let (wake_tx, mut wake_rx) = mpsc::unbounded_channel();
        let mut pool = Pool::start(1, MAX_JOBS_PER_TAKE, executor, wake_tx).expect("a thread");
        pool.wake_at(wake_at);
        pool.push(jobs(count));
        // Closed: the thread runs the queue out, then exits and drops its end of the channel.
        pool.close();
        let mut wakes = 0;
        while tokio::time::timeout(Duration::from_secs(10), wake_rx.recv())
            .await
            .expect("the thread runs the queue out")
            .is_some()
        {
            wakes += 1;
        }
        (wakes, pool.take_finished())
    }

    #[tokio::test]
    async fn trial_threads_wake_the_network_task_only_at_the_threshold() {
        // Ten results, threshold 3: the jobs left after each are 9, 8, ..., 0, so exactly the
        // last four wake the task (one wake-up per result would be ten).
        let (wakes, finished) = wakes_for(10, 3).await;
        assert_eq!(wakes, 4);
        let ids: Vec<i64> = finished.done.iter().map(|done| done.job.job_id).collect();
        assert_eq!(ids, (1..=10).collect::<Vec<_>>());
        assert!(
            finished.first_at.is_some(),
            "the queue records when the first result was left"
        );
        // Threshold 0: only the last job wakes it, and every result is still collected.
        let (wakes, finished) = wakes_for(25, 0).await;
        assert_eq!(wakes, 1);
        assert_eq!(finished.done.len(), 25);
    }

    #[tokio::test]
    async fn a_thread_takes_the_fitness_trials_that_run_together() {
        use proto::v1::{FitnessTrial, ForagingTrial, job::Task};
        let fitness = |job_id, behaviour: proto::v1::Behaviour, control_steps| Job {
            job_id,
            task: Some(Task::FitnessTrial(FitnessTrial {
                behaviour: behaviour as i32,
                weights: Vec::new(),
                control_steps,
            })),
            ..Job::default()
        };
        use proto::v1::Behaviour::{CornerSeek, WallSeek};
        let mut queued: Vec<Job> = (1..=10).map(|id| fitness(id, WallSeek, 300)).collect();
        queued.push(fitness(11, WallSeek, 600));
        queued.push(fitness(12, CornerSeek, 600));
        queued.push(fitness(13, CornerSeek, 600));
        queued.push(Job {
            job_id: 14,
            task: Some(Task::ForagingTrial(ForagingTrial::default())),
            ..Job::default()
        });
        queued.push(fitness(15, CornerSeek, 600));
        let takes = Arc::new(Mutex::new(Vec::new()));
        let recorded = Arc::clone(&takes);
        let executor: Executor = Arc::new(move |jobs: &[Job]| {
            recorded
                .lock()
                .unwrap()
                .push(jobs.iter().map(|job| job.job_id).collect::<Vec<_>>());
            jobs.iter()
                .map(|job| {
                    Ok(JobResult {
                        job_id: job.job_id,
                        ..JobResult::default()
                    })
                })
                .collect()
        });
        let (wake_tx, mut wake_rx) = mpsc::unbounded_channel();
        let mut pool = Pool::start(1, MAX_JOBS_PER_TAKE, executor, wake_tx).expect("a thread");
        pool.push(queued);
        pool.close();
        while wake_rx.recv().await.is_some() {}
        let ids: Vec<i64> = pool
            .take_finished()
            .done
            .iter()
            .map(|d| d.job.job_id)
            .collect();
        assert_eq!(ids, (1..=15).collect::<Vec<_>>(), "every result, in order");
        // At most eight at once; a change of length, of behaviour or a foraging trial starts a
        // new take.
        assert_eq!(
            *takes.lock().unwrap(),
            vec![
                (1..=8).collect::<Vec<i64>>(),
                vec![9, 10],
                vec![11],
                vec![12, 13],
                vec![14],
                vec![15]
            ]
        );
    }

    #[test]
    fn threads_take_an_even_share_of_the_queue_up_to_the_cap() {
        let cap = MAX_JOBS_PER_TAKE;
        assert_eq!(jobs_to_take(1, 2, cap), 1);
        assert_eq!(jobs_to_take(5, 2, cap), 3);
        assert_eq!(jobs_to_take(6, 2, cap), 3);
        assert_eq!(jobs_to_take(100, 2, cap), cap);
        assert_eq!(jobs_to_take(7, 1, cap), 7);
        assert_eq!(jobs_to_take(3, 8, cap), 1);
        assert_eq!(jobs_to_take(100, 2, 3), 3);
        // One at a time, and a cap of 0 counts as 1.
        assert_eq!(jobs_to_take(100, 2, 1), 1);
        assert_eq!(jobs_to_take(100, 2, 0), 1);
        // No threads counted (never the case) still takes what is queued.
        assert_eq!(jobs_to_take(2, 0, cap), 2);
    }

    #[test]
    fn jobs_taken_back_no_longer_count_as_unfinished() {
        // A pool without threads: nothing runs, so only pushes and take-backs count.
        let pool = Pool {
            queue: Arc::new(Queue::default()),
            threads: Vec::new(),
        };
        pool.push(jobs(6));
        assert_eq!(pool.retain(|job| job.job_id % 2 == 0).len(), 3);
        assert_eq!(pool.queue.lock().unfinished, 3);
        assert_eq!(pool.drain().len(), 3);
        assert_eq!(pool.queue.lock().unfinished, 0);
    }
}
