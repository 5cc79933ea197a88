# The expert dataset D a verification round checks, from the learner to the verifiers
# (published RELIABLE + TRANSIENT_LOCAL, depth 1). Query i is the pair labels[i].
MessageId id
uint64 policy_version    # the policy to verify against D
uint32 round             # verification round, from 1
ExpertLabel[] labels
