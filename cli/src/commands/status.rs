//! `evolve-cli status`: the server's runs (the run table), its live workers and its evaluation
//! rate over the last minute.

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
