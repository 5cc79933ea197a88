# The actions for one StateBatch, from policy_actor to pong_sim.
uint8 LEFT=0
uint8 STAY=1
uint8 RIGHT=2
MessageId id
uint64 batch_step        # the StateBatch this answers
uint64 policy_version    # version of the weights that chose the actions
uint32[] env_ids
uint8[] actions          # LEFT, STAY or RIGHT, one per game
