# The simulator's view of the episode, on /episode_status (latched).
uint8 STATE_WAITING=0
uint8 STATE_RUNNING=1
uint8 STATE_SUCCESS=2
uint8 STATE_FAILED=3
uint8 state
uint32 step
uint32 time_limit
uint32 num_agents
uint32 agents_at_goal
string message
