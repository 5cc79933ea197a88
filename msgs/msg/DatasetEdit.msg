# A change to D other than new labels: a pair whose counterexample is benign leaves the
# verification queries (the paper's Algorithm 3 removes it from D; fmrl keeps it as a label).
uint8 REMOVE_STATE=0
MessageId id
MessageId counterexample # the Counterexample message that caused the edit
uint64 policy_version
uint8 kind
GameState state
string reason
