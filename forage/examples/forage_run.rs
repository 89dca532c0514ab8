//! Runs one foraging trial with the reference networks and prints its bouts and Table 1.
use forage::reference_controllers::{wall_avoider, wall_follower};
use forage::{ForagingConfig, run_foraging};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let duration: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(180.0);
    let cylinder_seek = if std::env::var("BRAIN").is_err() {
        forage::reference_controllers::hand_cylinder_seeker()
    } else {
        brain::cylinder_seek::train_default().mlp
    };
    let mut config = ForagingConfig::new(wall_avoider(), wall_follower(), cylinder_seek);
    config.seed = seed;
    config.duration_seconds = duration;
    config.record_trace = true;
    let report = run_foraging(&config);
    let trace = report.trace.as_ref().unwrap();
    let names = ["CS", "PU", "WS", "CN", "DEP", "None"];
    for bout in forage::ethogram::bouts(&report.selections) {
        let s = &trace[bout.start_step];
        if bout.steps >= 15 || args.len() > 3 {
            println!(
                "{:7.2}s {:4} {:6.2}s  f={:.2} h={:.2} pos=({:.2},{:.2}) w{} c{} k{} g{}",
                s.time,
                names[bout.row],
                bout.steps as f64 / 150.0,
                s.fear,
                s.hunger,
                s.x,
                s.y,
                s.percepts.wall,
                s.percepts.cylinder,
                s.percepts.corner,
                s.percepts.gripper
            );
        }
    }
    if let Ok(range) = std::env::var("DETAIL") {
        let (a, b) = range.split_once('-').unwrap();
        let (a, b): (usize, usize) = (a.parse().unwrap(), b.parse().unwrap());
        for s in &trace[a..b] {
            println!(
                "{} sel={:?} ({:.3},{:.3},{:.2}) lr=({:.1},{:.1}) sal={:.2?} gpi={:.3?}",
                s.step, s.selected, s.x, s.y, s.heading, s.left, s.right, s.saliences, s.gpi
            );
        }
    }
    if std::env::var("PATH_EVERY").is_ok() {
        for s in trace.iter().step_by(150) {
            println!(
                "{:6.1} sel={:?} ({:.2},{:.2}) ir={:?} lr=({:.1},{:.1})",
                s.time,
                s.selected,
                s.x,
                s.y,
                [s.percepts.wall, s.percepts.cylinder],
                s.left,
                s.right
            );
        }
    }
    for e in &report.events {
        println!("{:7.2}s {:?}", e.time, e.event);
    }
    println!("{}", report.table1.to_markdown());
    println!(
        "deposited {} events {} pickups {} elsewhere {} switches {} none {:.3} clean {:.3} fitness {:.3}",
        report.cylinders_deposited,
        report.deposit_events,
        report.pickups,
        report.releases_elsewhere,
        report.behaviour_switches,
        report.none_fraction,
        report.clean_selection_fraction,
        report.fitness
    );
}
