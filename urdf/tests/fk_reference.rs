//! FK against the reference poses of `docs/spec/robot.md` section 4 (0.05 mm, 0.01 deg).
// The reference configurations are written as docs/spec/robot.md gives them (3.14 is the SRDF value, not pi).
#![allow(clippy::approx_constant)]

use urdf::kinematics::na;
use urdf::links;
use urdf::{ArmFrame, ArmKinematics, Pose, RobotModel};

const POS_TOL_M: f64 = 0.05e-3;
const ROT_TOL_DEG: f64 = 0.01;

struct Reference {
    name: &'static str,
    q: [f64; 7],
    ee_position: [f64; 3],
    ee_quaternion: [f64; 4],
    tool_position: [f64; 3],
}

const REFERENCES: [Reference; 6] = [
    Reference {
        name: "zero",
        q: [0.0; 7],
        ee_position: [0.000000, -0.024860, 1.187385],
        ee_quaternion: [0.000004, 0.0, 0.0, 1.000000],
        tool_position: [0.000000, -0.024860, 1.307385],
    },
    Reference {
        name: "home (SRDF)",
        q: [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57],
        ee_position: [0.456100, 0.001987, 0.434190],
        ee_quaternion: [0.499719, 0.499883, 0.500886, 0.499512],
        tool_position: [0.576100, 0.002172, 0.434285],
    },
    Reference {
        name: "home (factory degrees)",
        q: [
            0.0,
            0.26179939,
            3.14159265,
            -2.26892803,
            0.0,
            0.95993109,
            1.57079633,
        ],
        ee_position: [0.456665, 0.001347, 0.433724],
        ee_quaternion: [0.500001, 0.499999, 0.500001, 0.499999],
        tool_position: [0.576665, 0.001346, 0.433724],
    },
    Reference {
        name: "retract (SRDF)",
        q: [0.0, -0.35, 3.14, -2.54, 0.0, -0.87, 1.57],
        ee_position: [0.125347, 0.001558, 0.330705],
        ee_quaternion: [0.706264, 0.706772, 0.028680, 0.028999],
        tool_position: [0.135127, 0.001508, 0.211104],
    },
    Reference {
        name: "retract (exact degrees)",
        q: [
            0.0,
            -0.34906585,
            3.14159265,
            -2.54818071,
            0.0,
            -0.87266463,
            1.57079633,
        ],
        ee_position: [0.122095, 0.001346, 0.328372],
        ee_quaternion: [0.706677, 0.706675, 0.024678, 0.024678],
        tool_position: [0.130466, 0.001346, 0.208664],
    },
    Reference {
        name: "test_A",
        q: [0.5, 0.3, -0.8, 1.2, 0.4, -0.9, 2.0],
        ee_position: [0.483154, 0.035810, 0.876114],
        ee_quaternion: [-0.265317, 0.034597, -0.764589, 0.586356],
        tool_position: [0.536709, 0.066799, 0.978933],
    },
];

fn assert_pose(name: &str, got: &Pose, position: [f64; 3], quaternion: [f64; 4]) {
    let want = Pose {
        position,
        quaternion,
    };
    let d = got.distance_to(&want);
    let a = got.rotation_angle_to(&want).to_degrees();
    assert!(
        d <= POS_TOL_M,
        "{name}: position {:?} is {:.4} mm from {:?}",
        got.position,
        d * 1e3,
        position
    );
    assert!(
        a <= ROT_TOL_DEG,
        "{name}: orientation {:?} is {a:.5} deg from {:?}",
        got.quaternion,
        quaternion
    );
    assert!(got.quaternion[3] >= 0.0, "{name}: w must be >= 0");
}

#[test]
fn end_effector_link_matches_every_reference_pose() {
    let fk = ArmKinematics::new(&RobotModel::tidybot(), ArmFrame::EndEffector).unwrap();
    for r in &REFERENCES {
        assert_pose(r.name, &fk.fk(&r.q), r.ee_position, r.ee_quaternion);
    }
}

#[test]
fn tool_frame_matches_every_reference_pose() {
    // The TCP has the flange's orientation, 0.120 m further along its z axis.
    let fk = ArmKinematics::new(&RobotModel::tidybot(), ArmFrame::Tool).unwrap();
    for r in &REFERENCES {
        assert_pose(r.name, &fk.fk(&r.q), r.tool_position, r.ee_quaternion);
    }
}

#[test]
fn reference_poses_are_not_met_by_a_wrong_configuration() {
    // Guards the test itself: a perturbed joint must break the match.
    let fk = ArmKinematics::new(&RobotModel::tidybot(), ArmFrame::Tool).unwrap();
    let r = &REFERENCES[5];
    let mut q = r.q;
    q[6] += 0.01;
    let got = fk.fk(&q);
    let want = Pose {
        position: r.tool_position,
        quaternion: r.ee_quaternion,
    };
    assert!(got.rotation_angle_to(&want).to_degrees() > ROT_TOL_DEG);
}

#[test]
fn arm_chain_has_the_seven_gen3_joints_in_order() {
    let fk = ArmKinematics::new(&RobotModel::tidybot(), ArmFrame::Tool).unwrap();
    let names: Vec<String> = fk.chain().iter_joints().map(|j| j.name.clone()).collect();
    assert_eq!(names, urdf::ARM_JOINTS.map(String::from).to_vec());
}

#[test]
fn joint_limits_follow_the_kinova_model() {
    let fk = ArmKinematics::new(&RobotModel::tidybot(), ArmFrame::Tool).unwrap();
    let limits: Vec<Option<(f64, f64)>> = fk
        .chain()
        .iter_joints()
        .map(|j| j.limits.map(|r| (r.min, r.max)))
        .collect();
    let expected = [
        None,
        Some((-2.24, 2.24)),
        None,
        Some((-2.57, 2.57)),
        None,
        Some((-2.09, 2.09)),
        None,
    ];
    assert_eq!(limits, expected);
}

fn link_pose(chain: &k::Chain<f64>, link: &str) -> na::Isometry3<f64> {
    chain.update_transforms();
    chain
        .find_link(link)
        .unwrap_or_else(|| panic!("{link} in the model"))
        .world_transform()
        .unwrap()
}

#[test]
fn arm_is_mounted_on_the_base_and_follows_the_base_pose() {
    let model = RobotModel::tidybot();
    let chain = model.full_chain();
    // Joint order of the full chain: base x, y, theta, then the arm.
    let names: Vec<String> = chain.iter_joints().map(|j| j.name.clone()).collect();
    assert_eq!(&names[..3], &urdf::BASE_JOINTS.map(String::from));
    let home = REFERENCES[2].q;
    let (bx, by, bt) = (1.2, -0.4, 0.7);
    let mut q = vec![bx, by, bt];
    q.extend_from_slice(&home);
    chain.set_joint_positions_unchecked(&q);

    let mount = link_pose(&chain, links::ARM_BASE);
    let base = na::Isometry3::new(na::Vector3::new(bx, by, 0.0), na::Vector3::z() * bt);
    let expected_mount = base * na::Translation3::new(0.0, 0.0, 0.335);
    assert!((mount.translation.vector - expected_mount.translation.vector).norm() < 1e-12);

    // The tool in odom is the base pose composed with the arm's own FK.
    let tool_world = link_pose(&chain, links::TOOL);
    let fk = ArmKinematics::new(&model, ArmFrame::Tool).unwrap();
    let tool_arm = fk.fk(&home).to_isometry();
    let expected = expected_mount * tool_arm;
    assert!((tool_world.translation.vector - expected.translation.vector).norm() < 1e-9);
    assert!(tool_world.rotation.angle_to(&expected.rotation) < 1e-9);
}

#[test]
fn cameras_look_where_the_robot_works() {
    let chain = RobotModel::tidybot().full_chain();
    let mut q = vec![0.0; 3];
    q.extend_from_slice(&REFERENCES[2].q);
    chain.set_joint_positions_unchecked(&q);

    // Base camera: at (0.2525, 0, 0.335), optical axis forward and 45 degrees down, image right = robot's right.
    let cam = link_pose(&chain, links::BASE_CAMERA);
    assert!((cam.translation.vector - na::Vector3::new(0.2525, 0.0, 0.335)).norm() < 1e-12);
    let forward = cam.rotation * na::Vector3::z();
    let h = std::f64::consts::FRAC_1_SQRT_2;
    assert!(
        (forward - na::Vector3::new(h, 0.0, -h)).norm() < 1e-9,
        "{forward:?}"
    );
    let right = cam.rotation * na::Vector3::x();
    assert!(
        (right - na::Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-9,
        "{right:?}"
    );

    // Wrist camera: optical axis along the gripper's approach axis (tool z).
    let wrist = link_pose(&chain, links::WRIST_CAMERA);
    let tool = link_pose(&chain, links::TOOL);
    let wrist_axis = wrist.rotation * na::Vector3::z();
    let approach = tool.rotation * na::Vector3::z();
    assert!(
        (wrist_axis - approach).norm() < 1e-4,
        "{wrist_axis:?} vs {approach:?}"
    );
}

#[test]
fn subtree_of_an_unknown_link_is_an_error() {
    let err = RobotModel::tidybot().subtree("no_such_link").unwrap_err();
    assert!(err.to_string().contains("no_such_link"));
}

#[test]
fn malformed_urdf_is_a_clear_error() {
    let err = RobotModel::from_urdf_str("<robot name='x'><link name=").unwrap_err();
    assert!(err.to_string().starts_with("cannot parse the URDF"));
}
