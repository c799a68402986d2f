# The simulator's view of the episode, on /episode_status (latched).
uint8 STATE_WAITING=0
uint8 STATE_RUNNING=1
uint8 STATE_SUCCESS=2
uint8 STATE_FAILED=3
# The episode this simulator runs (random unless given), the digests of its case
# (map, starts, goals) and of its map, and when this simulator started (Unix time,
# seconds): agents bind to one episode, and a second grid_sim on the domain is told
# apart by these.
string episode_id
string case_digest
string map_digest
float64 started_s
# The robots' sensor FOV (rows x cols): a model trained for another is refused.
uint16 fov_height
uint16 fov_width
# Who runs PIBT under the pibt shield: "central" (grid_sim) or "negotiated" (the
# robots, with PIBT's swap and hindrance as given), so every robot plays the same game.
string arbitration
bool swap
bool hindrance
uint8 state
uint32 step
uint32 time_limit
uint32 num_agents
uint32 agents_at_goal
string message
# HMAC-SHA256 over the fields above with the fleet key (empty without one).
uint8[] signature
