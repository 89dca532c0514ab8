//! Prints the 20-seed summary of the reference configuration (seeds 0..20).
use forage::{ForagingConfig, summary_over_seeds};

fn main() {
    let config = ForagingConfig::reference();
    let seeds: Vec<u64> = (0..20).collect();
    let summary = summary_over_seeds(&config, &seeds, 2);
    println!("{}", summary.to_markdown());
    for r in &summary.per_seed {
        println!("{r:?}");
    }
    let expected = vec![2, 3, 0, 1, 2, 3, 4];
    let mut matching = 0;
    let mut elsewhere = 0;
    for &seed in &seeds {
        let mut run = config.clone();
        run.seed = seed;
        let report = forage::run_foraging(&run);
        elsewhere += report.releases_elsewhere;
        let Some(first) = report
            .events
            .iter()
            .find(|e| matches!(e.event, forage::ForagingEvent::Deposit { .. }))
        else {
            continue;
        };
        let mut sequence: Vec<usize> = Vec::new();
        for bout in forage::ethogram::bouts(&report.selections[..=first.step]) {
            if bout.row < 5 && sequence.last() != Some(&bout.row) {
                sequence.push(bout.row);
            }
        }
        if sequence == expected {
            matching += 1;
        } else {
            println!("seed {seed}: first cycle {sequence:?}");
        }
    }
    println!(
        "paper's order up to the first deposit: {matching} / {}",
        seeds.len()
    );
    println!("releases outside a corner, all runs: {elsewhere}");
}
