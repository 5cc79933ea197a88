# A box of the serve space for one verifier to partition into certified, failing and open
# boxes. Boxes hold ball x0, vx, vy and paddle p0, in that order, as closed f32 intervals.
MessageId id
uint64 policy_version
uint64 task_id
string worker               # the producer name of the verifier it is for
float32[] lo                # 4 values: x0, vx, vy, p0
float32[] hi                # 4 values
uint32 depth                # cuts from the serve space
float64 time_limit_seconds  # what is not decided by then is returned open
