# One action chunk from the policy server on <robot>/policy/chunk.
# Action k is due at header.stamp + (k - (n_obs_steps - 1)) * dt on the robot clock; the executor plays the
# actions whose due time has not passed.
# Action layout (action_dim 13): base x, y, theta (odom); arm position x, y, z (base_link); arm rotation as the
# first two rows of R (r11 r12 r13 r21 r22 r23); gripper 0..1.

std_msgs/Header header      # stamp: newest observation used
uint32 n_obs_steps
float64 dt                  # seconds between actions
uint32 horizon              # rows (16)
uint32 action_dim           # columns (13)
float32[] actions           # row-major horizon x action_dim, unnormalised
float64 inference_latency_s
string model_id
