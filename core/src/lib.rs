//! fmrl-core: every algorithm of fmrl, pure and testable without a network.
//!
//! * [`pong`]: the deterministic Pong simulator, single and batched.
//! * [`bag`]: recording messages to MCAP in the rosbag2 layout, and reading bags back.
//! * [`controllers`]: reference controllers (`oracle`, `chase`, `random`) and the neural policy.
//! * [`policy`]: the ReLU network, backpropagation, Adam and the policy file format.
//! * [`reinforce`]: the policy-gradient baseline of the paper's section 6.
//! * [`eval`]: miss rates on streams of serves.
//! * [`trajectory`]: recorded serves, replay and the trajectory file format.
//! * [`smt`]: exact rationals and Z3 queries (program logic; later the network encoding).
//! * [`diagnosis`]: Algorithm 2, the backward search that turns a failure into expert labels.
//! * [`dagger`]: Algorithm 1, DAgger with the diagnosis expert.
//! * [`dataset`]: the expert dataset D, its aggregation rule and file format.
//! * [`delivery`]: (producer, sequence) identities, de-duplication, gaps and work sharing.
//! * [`pipeline`]: the learner's phases (REINFORCE, DAgger, verification) driven by messages.
//! * [`verify`]: bounds, attack and Z3 verification of pointwise robustness, and Algorithm 3.
//! * [`certify`]: the closed-loop certificate over the whole serve space, and its checker.
//! * [`export`]: ONNX, VNN-LIB and VNN-COMP result files for other tools.
//! * [`experiment`]: the sample-efficiency comparison of REINFORCE and DAgger.
//! * [`seeds`]: where every serve's seed comes from, keeping training and held-out serves apart.

pub mod bag;
pub mod certify;
pub mod controllers;
pub mod dagger;
pub mod dataset;
pub mod delivery;
pub mod diagnosis;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod files;
pub mod histogram;
pub mod pipeline;
pub mod policy;
pub mod pong;
pub mod reinforce;
pub mod seeds;
pub mod smt;
pub mod trajectory;
pub mod verify;
