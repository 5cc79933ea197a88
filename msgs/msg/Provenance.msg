# Where an expert label came from.
uint8 ROLLOUT=0
uint8 COUNTEREXAMPLE=1
uint64 failure_id
uint32 step              # tick of the failed trajectory
uint8 alternative        # the action the search forced
uint32 depth             # ticks between the corrected segment's start and the failure
uint64 policy_version    # the diagnosed policy
uint8 source             # ROLLOUT or COUNTEREXAMPLE
