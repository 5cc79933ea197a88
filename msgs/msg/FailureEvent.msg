# A missed serve, for diagnosis (Algorithm 2). With N diagnosers, diagnoser k (0-based) takes
# the failures whose trajectory id (producer, sequence) the shared rule of fmrl-core
# (`sharing::owner`) assigns to k, so each failure is diagnosed exactly once.
MessageId id
Trajectory trajectory
