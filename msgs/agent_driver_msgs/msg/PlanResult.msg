# The planner's answer for one frame: always published, once per frame.
std_msgs/Header header

string SOURCE_LLM="llm"
string SOURCE_EMBEDDED="embedded"
string SOURCE_FALLBACK="fallback"
string SOURCE_REFLECTED="reflected"

# 6 waypoints at 0.5 s .. 3.0 s in base_link (x forward, y left)
geometry_msgs/Point[] waypoints
# the same waypoints in the text-layer frame the LLM sees (paper: x right, y forward)
geometry_msgs/Point[] text_frame_waypoints
# the motion plan before self-reflection changed it (equal to waypoints when it did not)
geometry_msgs/Point[] waypoints_before_reflection
# one of the 31 plans, e.g. "move_forward with a constant speed"
string driving_plan
string source
# why this source: empty for a normal LLM or embedded plan, the failure otherwise
string reason
bool collision_before_reflection
bool collision_after_reflection
StageLatency[] latencies
uint32 llm_calls
uint32 prompt_tokens
uint32 completion_tokens
uint32 invalid_outputs
# the safety cascade (docs/planner.md): which candidate went out ...
string CANDIDATE_PROPOSAL="proposal"
string CANDIDATE_REFLECTED="reflected"
string CANDIDATE_BRAKING="braking"
string CANDIDATE_EMBEDDED="embedded"
string CANDIDATE_COMFORTABLE_STOP="comfortable_stop"
string CANDIDATE_EMERGENCY_STOP="emergency_stop"
string safety_candidate
# ... and how the cascade ended: the proposal was clear; it was flagged and the
# candidate is the first clear one; every candidate was flagged and the candidate is the
# least bad (its first collision latest); self-reflection was off and nothing was checked
uint8 SAFETY_PROPOSAL_CLEAR=0
uint8 SAFETY_REPLACED=1
uint8 SAFETY_ALL_FLAGGED=2
uint8 SAFETY_UNCHECKED=3
uint8 safety_outcome
