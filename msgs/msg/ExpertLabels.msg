# The result of diagnosing one failure (a missed serve or a genuine counterexample): its labels
# (none if unavoidable) and the search cost. Exactly one diagnoser answers each failure.
MessageId id
MessageId failure        # id of the diagnosed Trajectory or Counterexample message
uint64 failure_id        # trajectory id, or the counterexample's query index
uint64 policy_version    # the policy that failed, and the one diagnosed
uint8 source             # Provenance.ROLLOUT or Provenance.COUNTEREXAMPLE
bool unavoidable
ExpertLabel[] labels
uint64 sim_steps
uint64 rollouts
uint64 smt_checks
float64 wall_seconds
