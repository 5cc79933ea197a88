# A verifier's answer to a CertificationTask: a partition of the task's box. The learner takes
# the first valid answer to each task; open boxes become deeper tasks.
MessageId id
uint64 policy_version
uint64 task_id
CertifiedBox[] boxes
uint64 boxes_tried
uint64 bound_passes
float64 wall_seconds
