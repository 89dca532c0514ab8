//! Probes the pickup sequence in front of a cylinder at several distances.
use forage::fixed_action::FixedActionPattern;
use sim::{CONTROL_STEP_SECONDS, Pose, Scenario, World};

fn main() {
    let scenario = Scenario::foraging();
    let c = scenario.cylinders[0];
    for d in [0.040, 0.045, 0.05, 0.052, 0.055] {
        let pose = Pose::new(c.x - d, c.y, 0.0);
        let mut world = World::with_start_pose(&scenario, pose, 1);
        let before = world.ir_readings();
        let mut pickup = FixedActionPattern::pickup(CONTROL_STEP_SECONDS);
        let mut picked = None;
        while !pickup.is_complete() {
            let (m, g) = pickup.step();
            let ev = world.step(m, g);
            if ev.picked_up.is_some() {
                picked = ev.picked_up;
            }
        }
        let cyl = world.cylinder(0).position;
        let p = world.pose();
        println!(
            "d={d}: {:?} picked={picked:?} held={:?} robot=({:.3},{:.3}) cyl=({:.3},{:.3}) dist={:.4} gripper={:?}",
            before,
            world.gripper().held,
            p.x,
            p.y,
            cyl[0],
            cyl[1],
            (cyl[0] - p.x).hypot(cyl[1] - p.y),
            world.gripper()
        );
    }
}
