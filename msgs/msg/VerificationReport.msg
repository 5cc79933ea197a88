# Counts of one verifier's share of a verification round over D. With `workers` verifiers,
# worker k answers the queries i with i mod workers == k; the learner waits for every share.
MessageId id
uint64 policy_version
uint32 round
uint32 worker
uint32 workers
float32 eta
uint32[] query_indices   # the queries of this share, every one answered
uint32 queries
uint32 robust_by_bounds
uint32 robust_by_smt
uint32 genuine
uint32 benign
uint32 float_artifacts
uint32 unknown
float64 wall_seconds
