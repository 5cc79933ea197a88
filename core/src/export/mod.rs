//! Exports for other tools: the policy as ONNX, each verification query as VNN-LIB, and
//! verdicts in the VNN-COMP result format, so independent verifiers can check fmrl's answers.

pub mod onnx;
pub mod vnnlib;
