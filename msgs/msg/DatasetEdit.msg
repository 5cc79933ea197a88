# A change to D other than new labels: Algorithm 3 removes a pair whose counterexample is benign.
uint8 REMOVE_STATE=0
MessageId id
MessageId counterexample # the Counterexample message that caused the edit
uint64 policy_version
uint8 kind
GameState state
string reason
