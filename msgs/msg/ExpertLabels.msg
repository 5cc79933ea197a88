# The result of diagnosing one failure: its labels (none if unavoidable) and the search cost.
MessageId id
uint64 failure_id
bool unavoidable
ExpertLabel[] labels
uint64 sim_steps
uint64 rollouts
uint64 smt_checks
float64 wall_seconds
