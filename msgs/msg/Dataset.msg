# The queries of a verification round, from the learner to the verifiers (published RELIABLE +
# TRANSIENT_LOCAL, depth 1): the pairs of D, less those whose counterexamples were benign in
# an earlier round (they stay in D). Query i is the pair labels[i].
MessageId id
uint64 policy_version    # the policy to verify against D
uint32 round             # verification round, from 1
ExpertLabel[] labels
