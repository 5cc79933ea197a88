# A state near an expert pair where the policy acts differently. GENUINE ones are diagnosed
# (Algorithm 2 from the perturbed state), BENIGN ones remove their pair from D.
uint8 GENUINE=0
uint8 BENIGN=1
uint8 FLOAT_ARTIFACT=2
uint8 FOUND_BY_ATTACK=0
uint8 FOUND_BY_SMT=1
MessageId id
uint64 policy_version
uint32 round
uint64 query_index       # index of the pair in D
GameState expert_state
uint8 expert_action
GameState state          # the perturbed state
uint8 action             # the deployed policy's action there
uint8 found_by
uint8 counterexample_class
