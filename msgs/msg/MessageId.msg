# Identity of a loss-sensitive message: receivers de-duplicate on (producer, sequence) and
# detect gaps in each producer's sequence.
string producer   # fully qualified name of the publishing node, e.g. /fmrl/pong_sim
uint64 sequence   # 0, 1, 2, ... per producer and topic
