# The learner's phase and progress.
string REINFORCE="reinforce"
string DAGGER="dagger"
string VERIFY="verify"
string DONE="done"
MessageId id
string phase
uint64 policy_version
uint64 labels
uint64 env_steps
float64 validation_miss_rate
string detail
