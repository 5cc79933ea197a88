# One tick of a batch of games, from pong_sim to policy_actor.
MessageId id
uint64 batch_step        # ticks of this batch so far; the matching ActionBatch echoes it
uint64 policy_version    # version of the weights the simulator last saw
uint32[] env_ids         # one per game
GameState[] states       # one per game, the state before this tick's action
