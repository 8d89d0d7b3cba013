"""Published numbers of the UR5e and the Robotiq 2F-85, and the names the robot stage gives its parts.

Plain constants, shared by the stage writer (``robot_usd``), the loader (``assets``) and the environment.
Values are the manufacturers' data sheets unless a comment says otherwise.
"""

import math

# UR5e published dynamics (Universal Robots, "DH parameters for calculations of kinematics and dynamics", as
# expressed in the ROS URDF link frames by Universal_Robots_ROS2_Description/config/ur5e/physical_parameters.yaml).
# Per link: mass [kg], centre of mass [m] in the link frame, the roll-pitch-yaw [rad] of the frame in which the
# inertia tensor is given, and the tensor (ixx, ixy, ixz, iyy, iyz, izz) [kg·m²] about the centre of mass.
UR5E_LINK_DYNAMICS = {
    # The base is not part of UR's published set; 4.0 kg is the ROS description's value (the base is fixed).
    "base_link": (4.0, (0.0, 0.0, 0.025), (0.0, 0.0, 0.0), (0.0044333, 0.0, 0.0, 0.0044333, 0.0, 0.0072)),
    "shoulder_link": (
        3.761,
        (0.0, -0.00193, -0.02561),
        (math.pi / 2, 0.0, 0.0),
        (0.00700210, 0.00000073, -0.00001053, 0.00648091, 0.00049994, 0.00657286),
    ),
    "upper_arm_link": (
        8.058,
        (-0.2125, 0.0, 0.11336),
        (0.0, 0.0, 0.0),
        (0.01505885, -0.00005400, 0.00000563, 0.33388086, -0.00000181, 0.33247207),
    ),
    "forearm_link": (
        2.846,
        (-0.2422, 0.0, 0.0265),
        (0.0, 0.0, 0.0),
        (0.00399632, -0.00001365, 0.00137272, 0.07879254, -0.00000660, 0.07848510),
    ),
    "wrist_1_link": (
        1.37,
        (0.0, -0.01634, -0.0018),
        (math.pi / 2, 0.0, 0.0),
        (0.00165491, -0.00000282, -0.00000438, 0.00135962, 0.00010157, 0.00126279),
    ),
    "wrist_2_link": (
        1.3,
        (0.0, 0.01634, -0.0018),
        (-math.pi / 2, 0.0, 0.0),
        (0.00135617, -0.00000274, 0.00000444, 0.00127827, -0.00005048, 0.00096614),
    ),
    "wrist_3_link": (
        0.365,
        (0.0, 0.0, -0.001159),
        (0.0, 0.0, 0.0),
        (0.00018694, 0.00000006, -0.00000017, 0.00018908, -0.00000092, 0.00025756),
    ),
}
UR5E_ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
UR5E_JOINT_RANGE_DEG = 360.0
"""UR5e working range of every joint [deg], symmetric about zero (UR5e data sheet)."""
UR5E_JOINT_TORQUE_LIMIT = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
"""Maximum joint torques [N·m], base to wrist 3 (UR5e data sheet: size 3 and size 1 joints)."""
UR5E_JOINT_ARMATURE = (0.5, 0.5, 0.5, 0.1, 0.1, 0.1)
"""Reflected rotor inertia of each joint's drive [kg·m²] — an estimate, UR does not publish it: harmonic drives of
ratio ~100 behind frameless motors of ~5·10⁻⁵ (size 3) and ~10⁻⁵ kg·m² (size 1). Without it a 28 N·m wrist torque
accelerates the 0.365 kg wrist 3 at ~10⁵ rad/s², which no UR5e does."""
UR5E_JOINT_SPEED_DEG = 180.0
"""Maximum joint speed of every joint [deg/s] (UR5e data sheet)."""

ROBOTIQ_STROKE = 0.085
"""Distance between the pads when fully open [m] (2F-85 data sheet)."""
ROBOTIQ_GRIP_FORCE = 235.0
"""Default grip force each jaw presses with once stalled [N]."""
ROBOTIQ_GRIP_FORCE_RANGE = (20.0, 235.0)
"""Range of the 2F-85's adjustable grip force [N]."""
ROBOTIQ_MASS = 0.925
"""Mass of the whole gripper [kg] (2F-85 data sheet), coupling included."""
CONTACT_GAP = 0.01
"""Distance at which the colliders start generating contacts [m]. Newton's default (0.1 m) makes an arm resting
near a table fill MuJoCo's per-world contact buffer with pairs that are far apart; 10 mm covers 5 steps of 1 m/s
motion at 500 Hz."""
GRIPPER_SPEED = 0.15
"""Speed at which a gripper command moves the finger targets [m/s]: the 2F-85's top speed (20–150 mm/s)."""
GRIPPER_JOINTS = ("left_finger_joint", "right_finger_joint")
"""The two finger joints of the 2F-85, each 0 (open) to 42.5 mm (closed), driven by the same target."""
SITES = ("tool0", "ft_sensor", "tcp", "wrist_camera", "ee_lidar")
"""Reference frames the robot stage carries as sites."""
