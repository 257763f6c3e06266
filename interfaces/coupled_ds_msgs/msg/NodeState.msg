# The state of one coupled_ds_ros node (target_node, ds_node, ik_node, grasp_controller), published on
# ~/state when it changes and once a second, reliable and transient-local (a late subscriber gets the
# current one). docs/design.md §3.4 says what each state means.

uint8 WAITING_FOR_TARGET=0
uint8 TRACKING=1
uint8 CONVERGED=2
uint8 GRASPING=3
uint8 GRASPED=4
uint8 STALE_INPUT=5
uint8 FAULT=6
uint8 HOLD=7
uint8 TARGET_OUT_OF_WORKSPACE=8
uint8 UNKNOWN=255           # a state name this message does not know

builtin_interfaces/Time stamp
uint8 state
string state_name          # the same state by name (what ~/status carries)
string reason              # why, in words ("" when there is nothing to say)

# Seconds since each input was last accepted (+inf: never), the inputs named in input_names.
string[] input_names
float64[] input_ages_s

# The gripper-close gate (ik_node and grasp_controller; has_grasp_gate false elsewhere): the TCP's errors
# to the grasp pose against their tolerances, the dwell so far, whether the target counts as at rest.
bool has_grasp_gate
float64 position_error_m
float64 position_tolerance_m
float64 orientation_error_rad
float64 orientation_tolerance_rad
float64 dwell_s
bool target_at_rest
bool gripper_busy
