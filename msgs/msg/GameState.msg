# The complete state of one Pong game (core/src/pong/mod.rs documents the physics).
# Field units: the field is width x height (default 1 x 1); speeds are per tick.
float32 ball_x
float32 ball_y       # 0 is the agent's paddle line
float32 ball_vx
float32 ball_vy      # negative: toward the agent
float32 paddle_x
float32 opponent_x
uint32 step          # ticks since the serve
