//! Helpers shared by the integration tests.

use std::path::PathBuf;

use pursuit_core::{ChainSpec, Model};

/// Path of a file under tests/data.
pub fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// Load a URDF test robot with a tip.
pub fn urdf_robot(rel: &str, tip: &str) -> Model {
    let spec = ChainSpec {
        tip: Some(tip.into()),
        ..ChainSpec::default()
    };
    Model::from_urdf_file(data(rel), &spec).expect("test URDF loads")
}

/// All example robots the property tests run on.
pub fn example_robots() -> Vec<Model> {
    vec![
        Model::preset("kr30-3").unwrap(),
        Model::preset("kr30-3-transport").unwrap(),
        urdf_robot("pinocchio/ur5_robot.urdf", "tool0"),
        urdf_robot("pinocchio/panda.urdf", "panda_hand_tcp"),
    ]
}

/// The example robots and the IRB 5400-style mimic chain (tests/data/irb5400_mimic.urdf, 6
/// columns from 7 moving joints), for the kinematic properties and the allocation counts.
pub fn example_robots_and_mimic() -> Vec<Model> {
    let mut v = example_robots();
    v.push(urdf_robot("irb5400_mimic.urdf", "tool0"));
    v
}

/// Path of the pursuit binary.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_pursuit")
}
