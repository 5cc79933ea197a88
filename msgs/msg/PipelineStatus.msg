# The learner's phase and progress (published RELIABLE + TRANSIENT_LOCAL, depth 1).
string REINFORCE="reinforce"
string DAGGER="dagger"
string VERIFY="verify"
string CERTIFY="certify"
string DONE="done"
MessageId id
string phase
uint64 policy_version
uint32 iteration          # DAgger iteration or verification round (the last, when certifying)
uint64 serves_per_version # DAGGER: serves a simulator plays with one policy version at most
uint32 failures_per_version # DAGGER: misses a simulator reports per policy version at most
uint64 labels
uint64 env_steps
float64 validation_miss_rate
string detail
