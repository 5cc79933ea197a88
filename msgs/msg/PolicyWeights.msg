# The policy network, versioned (published RELIABLE + TRANSIENT_LOCAL, depth 1).
MessageId id
uint64 version
uint32[] layer_sizes     # [inputs, hidden..., outputs]
float32[] input_offset   # normalised input = (x - offset) * scale
float32[] input_scale
float32[] parameters     # per layer: weights row-major (outputs, inputs), then biases
string info_json         # provenance, as in the policy file header
