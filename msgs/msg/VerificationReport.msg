# Counts of one verification round over D.
MessageId id
uint64 policy_version
uint32 round
float32 eta
uint32 queries
uint32 robust_by_bounds
uint32 robust_by_smt
uint32 genuine
uint32 benign
uint32 float_artifacts
uint32 unknown
float64 wall_seconds
