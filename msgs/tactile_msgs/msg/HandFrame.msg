# One normalised hand frame: the input vector of the MS-CNN, built by pairing one XELA
# tactile message (xela_server_ros2/msg/SensStream) with the newest joint state.

# stamp: the frame stamp (receive time of the tactile message when live, the bag log time
# when replaying). frame_id: empty unless configured.
std_msgs/Header header

# Name of the hand frame layout the data follows, e.g. "allegro-uskin".
string layout

# Hash of the layout file, so a consumer can check it uses the same layout.
string layout_hash

# The 880 values in the layout's order: indices 0..864 are the 18 x 16 x 3 hand map in
# channel-major order (c*288 + row*16 + col), taxel values normalised to raw / 65535;
# indices 864..880 are the 16 joint angles in canonical order (index, middle, little,
# thumb; j0-j3 each), normalised to (q - lower) / (upper - lower), not clamped.
# Padding cells hold 0.0.
float32[] data
