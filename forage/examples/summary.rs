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
}
