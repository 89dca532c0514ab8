//! `evolve-cli status`: the server's runs (the run table), each active run's evaluation rate and
//! live workers, the server's live workers and its evaluation rate over the last minute.

use crate::{
    remote::{ConnectionArgs, client_config, runtime, server_status},
    run_table::{print_runs, printable},
};

/// Entry point of `status`.
pub fn run(args: ConnectionArgs) -> anyhow::Result<()> {
    let config = client_config(&args.client)?;
    let status = runtime()?.block_on(server_status(&config))?;
    println!("server {}", config.server);
    println!();
    print_runs(&status.runs);
    if !status.run_activity.is_empty() {
        println!();
        println!("runs at work (results accepted over the last minute, workers on each):");
        println!(
            "  {:>6} {:>14} {:>12}",
            "run", "evaluations/s", "live workers"
        );
        for activity in &status.run_activity {
            println!(
                "  {:>6} {:>14.1} {:>12}",
                activity.run_id, activity.evaluations_per_second, activity.live_workers
            );
        }
    }
    println!();
    let now_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64);
    println!("live workers: {}", status.workers.len());
    if !status.workers.is_empty() {
        println!(
            "  {:<38} {:<20} {:>7} {:>6} {:>10} {:>10}",
            "worker", "host", "threads", "held", "done", "last seen"
        );
    }
    for worker in &status.workers {
        let ago = (now_ms - worker.last_seen_unix_ms).max(0) as f64 / 1000.0;
        println!(
            "  {:<38} {:<20} {:>7} {:>6} {:>10} {:>9.1}s",
            worker.worker_id,
            printable(&worker.hostname),
            worker.threads,
            worker.jobs_held,
            worker.jobs_done,
            ago
        );
    }
    println!(
        "evaluations/s (last minute): {:.1}",
        status.evaluations_per_second
    );
    Ok(())
}
