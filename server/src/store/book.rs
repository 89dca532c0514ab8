//! The lease book: the coordinator's open jobs in memory, pending (oldest first) or leased (a
//! worker, a random token and a deadline each), with what a lease hands out (seed, run, genome
//! weights). Leases live only here: a lease, a heartbeat, a hand-back or a lease running out
//! writes nothing to the database, and a restart voids every lease because a new process starts
//! with every open job pending. The database holds each job's row from the moment its generation
//! is written (state `pending`) and its result from the moment it is stored (state `done`, with
//! the token and worker of the lease it came under).
//!
//! **Invariants.** Every job in the book is `pending` in the database, and every job `pending` in
//! the database is in the book: the transaction that writes jobs hands them to the book once it
//! has committed ([`NewJobs`]; a rolled-back one hands over nothing), and a new process reads
//! them all in. Jobs are written with ids above every existing one, so the book never takes a
//! job at or below the largest id it has had (a job done and gone is not made pending again). A
//! job whose result is being stored is held aside ([`LeaseBook::hold_for_storing`]) until its
//! transaction commits (then it leaves the book) or rolls back (then its lease is back as it
//! was), so no lease hands it out meanwhile.

use std::{
    collections::{BTreeMap, BTreeSet, HashMap},
    sync::Arc,
};

use evo::{JobId, RunId};

/// An open job as a lease hands it out.
#[derive(Clone, Debug)]
pub(crate) struct OpenJob {
    pub run_id: RunId,
    pub generation: u32,
    pub seed: u64,
    /// The job belongs to its run's selection round.
    pub selection_round: bool,
    /// Its genome's weights, shared by the genome's trials.
    pub genes: Arc<Vec<f64>>,
}

/// Pending jobs a transaction wrote (or the store read at its start), for the book once the
/// transaction has committed: by id, and the largest id among them.
#[derive(Debug, Default)]
pub(crate) struct NewJobs {
    jobs: Vec<(i64, OpenJob)>,
    through: i64,
}

impl NewJobs {
    /// One more pending job.
    pub fn push(&mut self, job_id: i64, job: OpenJob) {
        self.through = self.through.max(job_id);
        self.jobs.push((job_id, job));
    }
}

/// A job's current lease.
#[derive(Clone, Debug)]
struct Lease {
    job: OpenJob,
    worker: String,
    token: String,
    deadline: i64,
}

/// How the book sees a submitted result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Standing {
    /// Leased to this worker under this token, and not expired.
    Current,
    /// In the book, but not under this worker's lease with this token, or expired.
    NotCurrent,
    /// Not in the book: done, or no such job.
    Absent,
}

/// The open jobs and their leases (see the module's documentation).
#[derive(Debug, Default)]
pub(crate) struct LeaseBook {
    pending: BTreeMap<i64, OpenJob>,
    leased: HashMap<i64, Lease>,
    /// Jobs whose results a transaction is storing, with the leases they came under.
    storing: HashMap<i64, Lease>,
    /// Leases held per worker (expired or not, as long as they are in the book).
    held_by: HashMap<String, u64>,
    /// The largest job id the book has had.
    loaded_through: i64,
}

impl LeaseBook {
    /// Adds the pending jobs a transaction wrote (or the store read at its start), once it has
    /// committed; a job at or below the largest id the book has had is left out.
    pub fn add_pending(&mut self, fresh: NewJobs) {
        // Every job the book holds (pending, leased or being stored) has an id at or below
        // `loaded_through`, so this one test keeps out every job it has had.
        for (id, job) in fresh.jobs {
            if id > self.loaded_through {
                self.pending.insert(id, job);
            }
        }
        self.loaded_through = self.loaded_through.max(fresh.through);
    }

    /// Leases up to `count` pending jobs, oldest first, to `worker` under `token` until
    /// `deadline`.
    pub fn lease(
        &mut self,
        worker: &str,
        count: u64,
        token: &str,
        deadline: i64,
    ) -> Vec<(JobId, OpenJob)> {
        let mut leased = Vec::new();
        while (leased.len() as u64) < count {
            let Some((id, job)) = self.pending.pop_first() else {
                break;
            };
            leased.push((JobId(id), job.clone()));
            self.leased.insert(
                id,
                Lease {
                    job,
                    worker: worker.to_owned(),
                    token: token.to_owned(),
                    deadline,
                },
            );
        }
        if !leased.is_empty() {
            *self.held_by.entry(worker.to_owned()).or_default() += leased.len() as u64;
        }
        leased
    }

    /// Jobs not yet done (pending or leased; those being stored are not counted).
    pub fn open_jobs(&self) -> u64 {
        (self.pending.len() + self.leased.len()) as u64
    }

    /// Jobs pending and jobs leased.
    pub fn counts(&self) -> (u64, u64) {
        (self.pending.len() as u64, self.leased.len() as u64)
    }

    /// Pending and leased jobs of every run that has any.
    pub fn counts_by_run(&self) -> BTreeMap<RunId, (u64, u64)> {
        let mut counts: BTreeMap<RunId, (u64, u64)> = BTreeMap::new();
        for job in self.pending.values() {
            counts.entry(job.run_id).or_default().0 += 1;
        }
        for lease in self.leased.values() {
            counts.entry(lease.job.run_id).or_default().1 += 1;
        }
        counts
    }

    /// The leases `worker` holds (expired or not).
    pub fn held(&self, worker: &str) -> u64 {
        self.held_by.get(worker).copied().unwrap_or(0)
    }

    /// The leases each worker holds whose deadline is at or after `now` (workers holding none
    /// are absent): one pass over the leases, whatever the number of workers asked about.
    pub fn held_unexpired_by_worker(&self, now: i64) -> HashMap<&str, u64> {
        let mut held: HashMap<&str, u64> = HashMap::with_capacity(self.held_by.len());
        for lease in self.leased.values().filter(|lease| lease.deadline >= now) {
            *held.entry(lease.worker.as_str()).or_default() += 1;
        }
        held
    }

    /// Every worker holding a lease, expired or not, in order.
    pub fn holders(&self) -> Vec<String> {
        let mut holders: Vec<String> = self
            .held_by
            .iter()
            .filter(|(_, held)| **held > 0)
            .map(|(worker, _)| worker.clone())
            .collect();
        holders.sort_unstable();
        holders
    }

    /// The (run, worker) pairs of the unexpired leases (deadline at or after `now`), in order.
    pub fn lease_holders(&self, now: i64) -> Vec<(RunId, String)> {
        // Distinct pairs first, so a worker's name is copied once per run, not once per lease.
        let pairs: BTreeSet<(RunId, &str)> = self
            .leased
            .values()
            .filter(|lease| lease.deadline >= now)
            .map(|lease| (lease.job.run_id, lease.worker.as_str()))
            .collect();
        pairs
            .into_iter()
            .map(|(run_id, worker)| (run_id, worker.to_owned()))
            .collect()
    }

    /// How the book sees a result for `job` under `token` from `worker` at `now`.
    pub fn standing(&self, job: JobId, worker: &str, token: &str, now: i64) -> Standing {
        match self.leased.get(&job.0) {
            Some(lease)
                if lease.worker == worker && lease.token == token && lease.deadline >= now =>
            {
                Standing::Current
            }
            Some(_) => Standing::NotCurrent,
            None if self.pending.contains_key(&job.0) || self.storing.contains_key(&job.0) => {
                Standing::NotCurrent
            }
            None => Standing::Absent,
        }
    }

    /// Sets the jobs aside while their results are stored (each must be [`Standing::Current`]);
    /// returns them, in order.
    pub fn hold_for_storing(&mut self, jobs: &[JobId]) -> Vec<OpenJob> {
        let mut held = Vec::with_capacity(jobs.len());
        for job in jobs {
            if let Some(lease) = self.leased.remove(&job.0) {
                self.release_hold(&lease.worker);
                held.push(lease.job.clone());
                self.storing.insert(job.0, lease);
            }
        }
        held
    }

    /// The jobs' results are stored: they leave the book.
    pub fn stored(&mut self, jobs: &[JobId]) {
        for job in jobs {
            self.storing.remove(&job.0);
        }
    }

    /// The jobs' results were not stored: their leases are back as they were.
    pub fn not_stored(&mut self, jobs: &[JobId]) {
        for job in jobs {
            if let Some(lease) = self.storing.remove(&job.0) {
                *self.held_by.entry(lease.worker.clone()).or_default() += 1;
                self.leased.insert(job.0, lease);
            }
        }
    }

    /// Extends `worker`'s unexpired leases (deadline at or after `now`) of the jobs it names to
    /// `deadline`; returns the ids of those it holds, in order.
    pub fn extend(&mut self, worker: &str, jobs: &[JobId], now: i64, deadline: i64) -> Vec<JobId> {
        let mut held = Vec::new();
        for job in jobs {
            if let Some(lease) = self.leased.get_mut(&job.0)
                && lease.worker == worker
                && lease.deadline >= now
            {
                lease.deadline = deadline;
                held.push(*job);
            }
        }
        held.sort_unstable();
        held.dedup();
        held
    }

    /// Hands back the jobs `worker` holds under the tokens named (`(job, token)` each); returns
    /// how many.
    pub fn release(&mut self, worker: &str, leases: &[(JobId, String)]) -> u32 {
        let mut released = 0;
        for (job, token) in leases {
            let matches = self
                .leased
                .get(&job.0)
                .is_some_and(|lease| lease.worker == worker && &lease.token == token);
            if matches {
                self.requeue(job.0);
                released += 1;
            }
        }
        released
    }

    /// Puts every lease whose deadline is before `now` back to pending; returns how many.
    pub fn requeue_expired(&mut self, now: i64) -> u64 {
        let expired: Vec<i64> = self
            .leased
            .iter()
            .filter(|(_, lease)| lease.deadline < now)
            .map(|(id, _)| *id)
            .collect();
        for id in &expired {
            self.requeue(*id);
        }
        expired.len() as u64
    }

    fn requeue(&mut self, id: i64) {
        if let Some(lease) = self.leased.remove(&id) {
            self.release_hold(&lease.worker);
            self.pending.insert(id, lease.job);
        }
    }

    fn release_hold(&mut self, worker: &str) {
        if let Some(held) = self.held_by.get_mut(worker) {
            *held = held.saturating_sub(1);
            if *held == 0 {
                self.held_by.remove(worker);
            }
        }
    }
}

/// The book as an engine shares it between its calls, behind a lock held only for in-memory
/// steps.
#[derive(Debug, Default)]
pub(crate) struct SharedBook {
    book: std::sync::Mutex<LeaseBook>,
}

impl SharedBook {
    /// The book, locked. No step of the book can panic halfway, so a lock poisoned by a panic
    /// elsewhere guards a consistent book.
    pub fn lock(&self) -> std::sync::MutexGuard<'_, LeaseBook> {
        self.book
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}
