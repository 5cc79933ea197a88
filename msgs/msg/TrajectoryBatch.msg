# The serves one simulator finished in one step. A DDS sample costs far more than its bytes, so
# a step's serves travel together: one sample per step instead of one per serve.
MessageId id
uint64 batch_step
Trajectory[] trajectories  # each keeps its own id: the learner de-duplicates per serve
