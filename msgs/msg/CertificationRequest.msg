# A verifier asks the learner for a box of the serve space to certify. It asks while it has
# none and again after each result; a request from a verifier that holds a task is answered
# with that task again, so a lost answer costs one request period.
MessageId id
uint64 policy_version   # the newest policy version whose weights the verifier holds
