//! The trial threads and their queue: `threads` plain std threads take jobs from a shared queue
//! (a mutex and a condition variable, held only while pushing or popping, never across an
//! `.await`), run each with the [`Executor`] and leave the result in the queue with the trial's
//! duration. A thread wakes the network task (a signal on a tokio channel) only when the jobs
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

use crate::execute::ExecuteError;

/// The number of cores available to this process (1 if unknown): the default size of every
/// pool of trial threads (the worker's, the CLI's foraging and re-evaluation runs).
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A function that runs one job (the real one is [`crate::execute()`]; tests may inject another).
pub type Executor = Arc<dyn Fn(&Job) -> Result<JobResult, ExecuteError> + Send + Sync>;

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
    /// Starts `threads` trial threads running jobs with `executor`; each sends on `wake` when the
    /// unfinished jobs fall to the wake threshold (0 until [`Pool::wake_at`] sets it).
    pub fn start(
        threads: usize,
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
                .spawn(move || trial_thread(&queue, &*executor, &wake))?;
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
    executor: &(dyn Fn(&Job) -> Result<JobResult, ExecuteError> + Send + Sync),
    wake: &mpsc::UnboundedSender<()>,
) {
    loop {
        let mut waited_since = None;
        let job = {
            let mut state = queue.lock();
            loop {
                if let Some(job) = state.jobs.pop_front() {
                    break job;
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
        let outcome = executor(&job);
        tracing::trace!(
            job_id = job.job_id,
            ms = started.elapsed().as_secs_f64() * 1000.0,
            "ran job"
        );
        let elapsed = started.elapsed();
        let wake_task = {
            let mut state = queue.lock();
            state.finished.push(Done {
                job,
                outcome,
                elapsed,
            });
            state.first_finished_at.get_or_insert_with(Instant::now);
            state.unfinished = state.unfinished.saturating_sub(1);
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
        let executor: Executor = Arc::new(|job: &Job| {
            Ok(JobResult {
                job_id: job.job_id,
                ..JobResult::default()
            })
        });
        let (wake_tx, mut wake_rx) = mpsc::unbounded_channel();
        let mut pool = Pool::start(1, executor, wake_tx).expect("a thread");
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
