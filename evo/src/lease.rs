//! The lease share: how many pending jobs one lease hands a worker, from the counts the store
//! reads at the moment of the lease. Pure arithmetic; which jobs (the oldest pending, by job id)
//! and the lease itself are the store's.
//!
//! [choice] Guided self-scheduling (Polychronopoulos and Kuck 1987). A lone worker gets what it
//! asks for. While other workers are live, a worker gets no more than its guided share: half of
//! its part (by threads) of the jobs not yet done in the open generations, rounded up, and at
//! least a job per thread, minus what it already holds. While a generation has plenty of jobs
//! left the share is larger than any batch; towards its end it halves with every lease, so the
//! last jobs go out one or two at a time to whichever worker is free, and the workers finish the
//! generation together although each keeps a large batch in hand (few calls) and although they
//! run at different speeds. A worker holding nothing always gets a job if one is pending; an
//! unknown worker (no threads) gets none.

/// What a lease's share is computed from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LeaseDemand {
    /// Jobs the worker asks for (the coordinator's per-lease maximum already applied).
    pub asked: u64,
    /// The worker's threads; 0 for a worker that is not registered.
    pub threads: u64,
    /// The threads of every live worker (seen within a lease time), this one included.
    pub live_threads: u64,
    /// Jobs not yet done in the open generations of every run.
    pub open_jobs: u64,
    /// Jobs the worker holds now.
    pub held: u64,
}

/// The most jobs one lease hands the worker (fewer when fewer are pending).
pub fn lease_share(demand: &LeaseDemand) -> u64 {
    let live = demand.live_threads.max(1);
    if live <= demand.threads {
        return demand.asked;
    }
    let guided = (demand.open_jobs * demand.threads).div_ceil(2 * live);
    demand
        .asked
        .min(guided.max(demand.threads).saturating_sub(demand.held))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demand(threads: u64, live_threads: u64, open_jobs: u64, held: u64) -> LeaseDemand {
        LeaseDemand {
            asked: 100,
            threads,
            live_threads,
            open_jobs,
            held,
        }
    }

    #[test]
    fn a_lone_worker_gets_what_it_asks_for() {
        assert_eq!(lease_share(&demand(2, 2, 10, 0)), 100);
        // However little is open, and however much it holds.
        assert_eq!(lease_share(&demand(2, 2, 0, 50)), 100);
        // Live threads below its own (the worker was not seen within a lease time).
        assert_eq!(lease_share(&demand(4, 0, 10, 0)), 100);
    }

    #[test]
    fn several_workers_share_the_open_jobs_by_threads() {
        // Half of 1000 × 2/4, rounded up.
        assert_eq!(lease_share(&demand(2, 4, 1000, 0)), 100);
        assert_eq!(lease_share(&demand(2, 4, 100, 0)), 25);
        assert_eq!(lease_share(&demand(2, 4, 101, 0)), 26);
        // Minus what it holds.
        assert_eq!(lease_share(&demand(2, 4, 100, 20)), 5);
        assert_eq!(lease_share(&demand(2, 4, 100, 30)), 0);
        // One thread of three: ceil(90 / 6).
        assert_eq!(lease_share(&demand(1, 3, 90, 0)), 15);
    }

    #[test]
    fn the_share_halves_towards_the_end_of_a_generation_but_keeps_a_job_per_thread() {
        assert_eq!(lease_share(&demand(2, 4, 8, 0)), 2);
        assert_eq!(lease_share(&demand(2, 4, 3, 0)), 2);
        assert_eq!(lease_share(&demand(2, 4, 1, 0)), 2);
        assert_eq!(lease_share(&demand(2, 4, 1, 1)), 1);
        assert_eq!(lease_share(&demand(1, 2, 1, 0)), 1);
    }

    #[test]
    fn nothing_open_or_asked_gives_a_job_per_thread_at_most() {
        assert_eq!(lease_share(&demand(3, 6, 0, 0)), 3);
        assert_eq!(lease_share(&demand(3, 6, 0, 3)), 0);
        let asked_one = LeaseDemand {
            asked: 1,
            ..demand(3, 6, 1000, 0)
        };
        assert_eq!(lease_share(&asked_one), 1);
        let asked_none = LeaseDemand {
            asked: 0,
            ..demand(3, 6, 1000, 0)
        };
        assert_eq!(lease_share(&asked_none), 0);
    }

    #[test]
    fn an_unknown_worker_gets_nothing() {
        assert_eq!(lease_share(&demand(0, 4, 1000, 0)), 0);
        assert_eq!(lease_share(&demand(0, 0, 1000, 0)), 0);
    }

    /// The share as the store computed it in SQL before it became this function, on every
    /// combination of small counts (SQLite's integer division truncates, as here).
    #[test]
    fn the_share_is_the_stores_former_sql_expression() {
        for asked in 0..6_i64 {
            for mine in 0..5_i64 {
                for live_sum in 0..9_i64 {
                    for open in 0..40_i64 {
                        for held in 0..6_i64 {
                            let live = live_sum.max(1);
                            let sql = if live <= mine {
                                asked
                            } else {
                                asked.min(0.max(
                                    ((open * mine + 2 * live - 1) / (2 * live)).max(mine) - held,
                                ))
                            };
                            let share = lease_share(&LeaseDemand {
                                asked: asked as u64,
                                threads: mine as u64,
                                live_threads: live_sum as u64,
                                open_jobs: open as u64,
                                held: held as u64,
                            });
                            assert_eq!(
                                share as i64, sql,
                                "{asked} {mine} {live_sum} {open} {held}"
                            );
                        }
                    }
                }
            }
        }
    }
}
