//! Plumbing shared by fmrl's ROS 2 nodes: the `--ros-args` conventions and the checked
//! conversions between pong_msgs messages and fmrl-core types. Node binaries stay thin: they
//! parse arguments here, convert messages here, and call `fmrl-core` for every decision.

pub mod certification;
pub mod civil;
pub mod convert;
pub mod game;
pub mod learning;
pub mod node;
pub mod parameters;
pub mod receive;
pub mod ros_args;
pub mod rosout;
pub mod security;
pub mod services;
pub mod topics;
pub mod view;
