# A missed serve, for diagnosis (Algorithm 2). Each failure is diagnosed by exactly one
# diagnoser: the one whose index equals trajectory_id modulo the number of diagnosers.
MessageId id
Trajectory trajectory
