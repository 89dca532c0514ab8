//! Compares the reference configuration (whose cylinder-seek is brain's trained network) with
//! variants over seeds 0..20: the hand-built cylinder seeker, and SPEC's ungated persistence.
use forage::{ForagingConfig, PersistenceRule, summary_over_seeds};

fn main() {
    let seeds: Vec<u64> = (0..20).collect();
    let reference = ForagingConfig::reference();
    let mut hand = reference.clone();
    hand.cylinder_seek = forage::reference_controllers::hand_cylinder_seeker();
    for level in [0.1, 0.15, 0.2, 0.3] {
        let mut c = reference.clone();
        c.clean_loser_min = level;
        let s = summary_over_seeds(&c, &seeds, 2);
        println!(
            "clean-selection share with losers above {level}: {:.3}",
            s.mean_clean_selection_fraction
        );
    }
    let mut spec = reference.clone();
    spec.persistence_rule = PersistenceRule::Spec;
    for (name, config) in [
        ("reference", reference),
        ("hand-built cylinder seeker", hand),
        ("SPEC persistence", spec),
    ] {
        let s = summary_over_seeds(&config, &seeds, 2);
        println!(
            "{name}: deposited {:.2}, >=3 in {}/20, last {:.1} s, switches {:.1}, none {:.3}, clean {:.3}, fitness {:.3}",
            s.mean_deposited,
            s.runs_with_three_or_more,
            s.mean_last_deposit_seconds,
            s.mean_switches,
            s.mean_none_fraction,
            s.mean_clean_selection_fraction,
            s.mean_fitness
        );
    }
}
