# A finished serve: enough to replay it bit for bit.
uint8 RETURNED=0
uint8 MISSED=1
uint8 TRUNCATED=2
MessageId id
uint64 trajectory_id
bool has_serve_seed
uint64 serve_seed
uint64 policy_version
GameState initial_state
uint8[] actions          # ActionBatch.LEFT / STAY / RIGHT, one per tick
uint8 outcome
