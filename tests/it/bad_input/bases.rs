//! The base inputs the corpus mutates: scenarios, a DH table, a URDF, a CSV sample file.

#[allow(unused_imports)]
use super::*;

/// Scenario A: continuous, offset start, adaptive λ, servo drives, limit overrides.
pub(super) const BASE_A: &str = r#"[robot]
preset = "kr30-3-transport"
tool = { xyz = [0.0, 0.0, 0.1], rpy = [0.0, 0.0, 0.0] }
lock = { a4 = 0.1 }
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
[initial]
offset = [0.0, 0.0, 0.8]
qd = [0.0, 0.0, 0.0]
[controller]
xi = 0.8
period = 0.0
lambda = { mode = "adaptive", min = 3.0, max = 21.0, rate = 80.0, initial = 12.0 }
sigma_threshold = 0.02
max_damping = 0.05
max_error = 0.5
phi_angular_weight = 0.2
[drive]
model = "servo2"
T = [0.018, 0.018, 0.018]
zeta = 0.55
[limits]
speed = [2.0, 2.0, 2.0]
accel = [8.0, 8.0, 8.0]
position = [[-3.0, 3.0], [-2.0, 0.6], [-2.0, 2.7]]
[sim]
duration = 0.5
step = 0.0002
trace_every = 0.01
settle_threshold = 0.01
rms_from = 0.1
"#;

/// Scenario B: discrete, a 6-D pose task from a given q, fixed λ.
pub(super) const BASE_B: &str = r#"[robot]
preset = "kr30-3"
[target]
position = ["1.2", "0.1*t", "1.0"]
rpy = ["0", "pi/2", "0"]
[initial]
q = [0.0, -1.2, 1.4, 0.0, 0.6, 0.0]
rpy_offset = [0.0, 0.0, 0.0]
[controller]
period = 0.004
delay = 1
velocity = "difference"
lambda = { mode = "fixed", value = 12.0 }
[sim]
duration = 0.5
step = 0.0005
"#;

/// Scenario C: the measured-target mode (camera measurements, Kalman estimator).
pub(super) const BASE_C: &str = r#"[robot]
preset = "kr30-3-transport"
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
[measurement]
rate = 30.0
latency = 0.05
jitter = 0.01
noise_pos = 0.001
noise_rot = 0.001
seed = 1
dropouts = [{ start = 0.2, duration = 0.1 }]
drop_probability = 0.1
start = 0.0
[estimator]
kind = "kalman"
q = 0.001
q_rot = 0.025
gate_chi2 = 16.27
timeout = 0.2
hold = 0.8
reinit_after = 5
reacquire_blend = 0.5
[initial]
offset = [0.0, 0.0, 0.8]
[controller]
period = 0.004
lambda = { mode = "fixed", value = 12.0 }
stop_decel = 2.0
[sim]
duration = 0.5
"#;

/// Scenario D: the target on a conveyor belt.
pub(super) const BASE_D: &str = r#"[robot]
preset = "kr30-3-transport"
[target]
position = ["1.3", "-0.4", "0.3"]
[conveyor]
direction = [0.0, 1.0, 0.0]
speed = { mean = 0.25, amplitude = 0.05, frequency = 0.5 }
encoder_resolution = 1e-5
encoder_rate = 1000.0
encoder_latency = 0.002
trigger_time = 0.2
camera_latency = 0.05
noise_pos = 0.001
seed = 7
[initial]
offset = [0.0, 0.0, 0.3]
[controller]
period = 0.004
lambda = { mode = "fixed", value = 12.0 }
[sim]
duration = 0.5
step = 0.0004
"#;

/// A DH table (standard convention).
pub(super) const BASE_DH: &str = r#"name = "dh3"
convention = "standard"
[[joint]]
name = "a1"
theta = 0.0
d = 0.4
a = 0.1
alpha = 1.5707963
sign = 1.0
limits = [-3.0, 3.0]
max_speed = 2.0
max_accel = 10.0
[[joint]]
name = "a2"
theta = 0.0
d = 0.0
a = 0.5
alpha = 0.0
sign = 1.0
limits = [-2.0, 2.0]
max_speed = 2.0
max_accel = 10.0
[[joint]]
name = "a3"
theta = 0.0
d = 0.0
a = 0.4
alpha = 0.0
sign = -1.0
limits = [-2.0, 2.0]
max_speed = 2.0
max_accel = 10.0
[tool]
xyz = [0.0, 0.0, 0.1]
rpy = [0.0, 0.0, 0.0]
"#;

/// A three-joint URDF (one element per line).
pub(super) const BASE_URDF: &str = r#"<?xml version="1.0"?>
<robot name="r3">
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="tip"/>
  <joint name="j1" type="revolute">
    <parent link="base"/>
    <child link="l1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="100"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="2" effort="100"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="l2"/>
    <child link="tip"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="2" effort="100"/>
  </joint>
</robot>
"#;

/// Target samples.
pub(super) const BASE_CSV: &str = "t,x,y,z\n0.0,1.0,0.0,0.5\n0.1,1.01,0.0,0.5\n0.2,1.02,0.0,0.5\n0.3,1.03,0.0,0.5\n0.4,1.04,0.0,0.5\n";

/// The scenario that reads the sample file.
pub(super) const CSV_SCENARIO: &str = "[robot]\npreset = \"kr30-3-transport\"\n[target]\ncsv = \"law.csv\"\n[initial]\noffset = [0.0, 0.0, 0.8]\n[sim]\nduration = 0.5\n";
