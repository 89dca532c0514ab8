//! Prints the IR readings the simulation produces in front of a cylinder, a wall and a corner.
use sim::{Pose, Scenario, World};

fn main() {
    let scenario = Scenario::foraging();
    let c = scenario.cylinders[0];
    println!("cylinder at {:?}", (c.x, c.y));
    // Robot facing +x towards cylinder 0 at distances from the robot centre.
    for d in [0.042, 0.045, 0.05, 0.055, 0.06, 0.065, 0.07, 0.075, 0.08] {
        for offset in [0.0, 0.01] {
            let pose = Pose::new(c.x - d, c.y + offset, 0.0);
            let world = World::with_start_pose(&scenario, pose, 1);
            println!("cyl d={d:.3} off={offset:.3}: {:?}", world.ir_readings());
        }
    }
    // Wall: the left wall x=0, robot facing -x.
    for d in [0.03, 0.035, 0.04, 0.045, 0.05, 0.055, 0.06, 0.07] {
        for angle in [0.0f64, 20.0, 45.0, 90.0] {
            let pose = Pose::new(d, 0.3, std::f64::consts::PI + angle.to_radians());
            let world = World::with_start_pose(&scenario, pose, 1);
            println!("wall d={d:.3} angle={angle}: {:?}", world.ir_readings());
        }
    }
    // Corner: lower-left, facing diagonally into it.
    for d in [0.04, 0.05, 0.06, 0.07, 0.08] {
        for angle in [225.0f64, 200.0, 180.0, 250.0, 270.0] {
            let pose = Pose::new(d, d, angle.to_radians());
            let world = World::with_start_pose(&scenario, pose, 1);
            println!("corner d={d:.3} heading={angle}: {:?}", world.ir_readings());
        }
    }
}
