# A change to D other than new labels: Algorithm 3 removes a pair whose counterexample is benign.
uint8 REMOVE_STATE=0
MessageId id
uint8 kind
GameState state
string reason
