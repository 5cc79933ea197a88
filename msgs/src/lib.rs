//! The Rust types of the `pong_msgs` ROS 2 interface package. The `.msg` files in `msg/` are
//! the source of truth; each type here mirrors one of them field for field and in order
//! (ros2-client serialises by serde field order), and [`schema`] describes the Rust side so a
//! test can compare it with the official parser's reading of the `.msg` files
//! (`tests/interop/test_msgs.py`).

pub mod definitions;
pub mod octets;
pub mod qos;
pub mod std_srvs;
pub mod view;

use serde::{Deserialize, Serialize};

/// The package name.
pub const PACKAGE: &str = "pong_msgs";

/// A field as the schema check sees it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct FieldSpec {
    /// Field name.
    pub name: &'static str,
    /// ROS type: `float32`, `uint8[]`, `GameState`, ...
    pub ros_type: String,
}

/// A constant as the schema check sees it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ConstSpec {
    /// Constant name.
    pub name: &'static str,
    /// ROS type of the constant.
    pub ros_type: &'static str,
    /// Its value as text.
    pub value: String,
}

/// The description of one message type.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct MessageSchema {
    /// Type name, e.g. `GameState`.
    pub name: &'static str,
    /// Fields in serialisation order.
    pub fields: Vec<FieldSpec>,
    /// Constants in declaration order.
    pub constants: Vec<ConstSpec>,
}

/// A Rust type with a ROS type name.
pub trait RosType {
    /// The type as written in a `.msg` file.
    fn ros_type() -> String;
}

macro_rules! primitive {
    ($($rust:ty => $ros:literal),*) => {
        $(impl RosType for $rust {
            fn ros_type() -> String {
                $ros.to_string()
            }
        })*
    };
}
primitive!(bool => "bool", u8 => "uint8", u32 => "uint32", u64 => "uint64", f32 => "float32", f64 => "float64", String => "string");

impl<T: RosType> RosType for Vec<T> {
    fn ros_type() -> String {
        format!("{}[]", T::ros_type())
    }
}

/// A message type of this package.
pub trait RosMessage {
    /// Type name within the package.
    const NAME: &'static str;
    /// The schema of the Rust type.
    fn schema() -> MessageSchema;
    /// The DDS type name ROS 2 uses, e.g. `pong_msgs::msg::dds_::GameState_`.
    fn dds_type_name() -> String {
        format!("{PACKAGE}::msg::dds_::{}_", Self::NAME)
    }
}

macro_rules! message {
    (
        $(#[$meta:meta])*
        $name:ident {
            consts { $($(#[$cmeta:meta])* $cname:ident : $cty:ty = $cval:expr => $cros:literal),* $(,)? }
            $($(#[$fmeta:meta])* $field:ident : $fty:ty),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
        pub struct $name {
            $($(#[$fmeta])* pub $field: $fty,)*
        }

        impl $name {
            $($(#[$cmeta])* pub const $cname: $cty = $cval;)*
        }

        impl RosType for $name {
            fn ros_type() -> String {
                stringify!($name).to_string()
            }
        }

        impl RosMessage for $name {
            const NAME: &'static str = stringify!($name);
            fn schema() -> MessageSchema {
                MessageSchema {
                    name: stringify!($name),
                    fields: vec![$(FieldSpec { name: stringify!($field), ros_type: <$fty as RosType>::ros_type() }),*],
                    constants: vec![$(ConstSpec { name: stringify!($cname), ros_type: $cros, value: $cval.to_string() }),*],
                }
            }
        }
    };
}

message! {
    /// Identity of a loss-sensitive message (producer, sequence).
    MessageId {
        consts {}
        /// Fully qualified name of the publishing node.
        producer: String,
        /// 0, 1, 2, ... per producer and topic.
        sequence: u64,
    }
}

message! {
    /// The complete state of one Pong game.
    GameState {
        consts {}
        /// Ball position, horizontal.
        ball_x: f32,
        /// Ball position, vertical (0 is the agent's line).
        ball_y: f32,
        /// Ball velocity, horizontal.
        ball_vx: f32,
        /// Ball velocity, vertical.
        ball_vy: f32,
        /// Agent's paddle centre.
        paddle_x: f32,
        /// Opponent's paddle centre.
        opponent_x: f32,
        /// Ticks since the serve.
        step: u32,
    }
}

message! {
    /// One tick of a batch of games.
    StateBatch {
        consts {}
        /// Message identity.
        id: MessageId,
        /// Ticks of this batch so far.
        batch_step: u64,
        /// Weights version the simulator last saw.
        policy_version: u64,
        /// One per game.
        env_ids: Vec<u32>,
        /// One per game.
        states: Vec<GameState>,
    }
}

message! {
    /// The actions for one StateBatch.
    ActionBatch {
        consts {
            /// Move left.
            LEFT: u8 = 0 => "uint8",
            /// Stay.
            STAY: u8 = 1 => "uint8",
            /// Move right.
            RIGHT: u8 = 2 => "uint8",
        }
        /// Message identity.
        id: MessageId,
        /// The StateBatch this answers.
        batch_step: u64,
        /// Version of the weights that chose the actions.
        policy_version: u64,
        /// One per game.
        env_ids: Vec<u32>,
        /// One per game.
        #[serde(with = "crate::octets")]
        actions: Vec<u8>,
    }
}

message! {
    /// A finished serve.
    Trajectory {
        consts {
            /// The serve was returned.
            RETURNED: u8 = 0 => "uint8",
            /// The serve was missed.
            MISSED: u8 = 1 => "uint8",
            /// The serve hit the tick limit.
            TRUNCATED: u8 = 2 => "uint8",
        }
        /// Message identity.
        id: MessageId,
        /// Trajectory identifier.
        trajectory_id: u64,
        /// Whether `serve_seed` is set.
        has_serve_seed: bool,
        /// Seed of the serve.
        serve_seed: u64,
        /// Policy version that acted.
        policy_version: u64,
        /// State before the first action.
        initial_state: GameState,
        /// One action per tick.
        #[serde(with = "crate::octets")]
        actions: Vec<u8>,
        /// How the serve ended.
        outcome: u8,
    }
}

message! {
    /// The serves one simulator finished in one step, in one sample.
    TrajectoryBatch {
        consts {}
        /// Message identity.
        id: MessageId,
        /// The simulator's step that finished them.
        batch_step: u64,
        /// The finished serves, each with its own id.
        trajectories: Vec<Trajectory>,
    }
}

message! {
    /// A missed serve, for diagnosis.
    FailureEvent {
        consts {}
        /// Message identity.
        id: MessageId,
        /// The failed serve.
        trajectory: Trajectory,
    }
}

message! {
    /// The policy network, versioned.
    PolicyWeights {
        consts {}
        /// Message identity.
        id: MessageId,
        /// Weights version.
        version: u64,
        /// `[inputs, hidden.., outputs]`.
        layer_sizes: Vec<u32>,
        /// Input normalisation offset.
        input_offset: Vec<f32>,
        /// Input normalisation scale.
        input_scale: Vec<f32>,
        /// Per layer: weights row-major, then biases.
        parameters: Vec<f32>,
        /// Provenance JSON.
        info_json: String,
    }
}

message! {
    /// Where an expert label came from.
    Provenance {
        consts {
            /// Diagnosis of a failed rollout.
            ROLLOUT: u8 = 0 => "uint8",
            /// Diagnosis of a counterexample.
            COUNTEREXAMPLE: u8 = 1 => "uint8",
        }
        /// Diagnosed failure.
        failure_id: u64,
        /// Tick of the failed trajectory.
        step: u32,
        /// Forced action.
        alternative: u8,
        /// Ticks between segment start and failure.
        depth: u32,
        /// Diagnosed policy version.
        policy_version: u64,
        /// ROLLOUT or COUNTEREXAMPLE.
        source: u8,
    }
}

message! {
    /// One expert label.
    ExpertLabel {
        consts {}
        /// The labelled state.
        state: GameState,
        /// The expert action.
        action: u8,
        /// Where it came from.
        provenance: Provenance,
    }
}

message! {
    /// The result of diagnosing one failure.
    ExpertLabels {
        consts {}
        /// Message identity.
        id: MessageId,
        /// Id of the diagnosed Trajectory or Counterexample message.
        failure: MessageId,
        /// Trajectory id, or the counterexample's query index.
        failure_id: u64,
        /// The policy that failed and was diagnosed.
        policy_version: u64,
        /// Provenance::ROLLOUT or Provenance::COUNTEREXAMPLE.
        source: u8,
        /// No correction found.
        unavoidable: bool,
        /// The labels.
        labels: Vec<ExpertLabel>,
        /// Simulator ticks of the search.
        sim_steps: u64,
        /// Rollouts of the search.
        rollouts: u64,
        /// Z3 checks of the search.
        smt_checks: u64,
        /// Wall time of the search.
        wall_seconds: f64,
    }
}

message! {
    /// The expert dataset a verification round checks.
    Dataset {
        consts {}
        /// Message identity.
        id: MessageId,
        /// The policy to verify against D.
        policy_version: u64,
        /// Verification round, from 1.
        round: u32,
        /// D; query i is labels[i].
        labels: Vec<ExpertLabel>,
    }
}

message! {
    /// A change to D other than new labels.
    DatasetEdit {
        consts {
            /// Remove every label with this state.
            REMOVE_STATE: u8 = 0 => "uint8",
        }
        /// Message identity.
        id: MessageId,
        /// The Counterexample message that caused the edit.
        counterexample: MessageId,
        /// The verified policy.
        policy_version: u64,
        /// The kind of edit.
        kind: u8,
        /// The state concerned.
        state: GameState,
        /// Why.
        reason: String,
    }
}

message! {
    /// A state near an expert pair where the policy acts differently.
    Counterexample {
        consts {
            /// The policy misses from the perturbed state.
            GENUINE: u8 = 0 => "uint8",
            /// The serve is still returned.
            BENIGN: u8 = 1 => "uint8",
            /// Only the exact-real network changes action.
            FLOAT_ARTIFACT: u8 = 2 => "uint8",
            /// Found by the attack.
            FOUND_BY_ATTACK: u8 = 0 => "uint8",
            /// Found in a Z3 model.
            FOUND_BY_SMT: u8 = 1 => "uint8",
        }
        /// Message identity.
        id: MessageId,
        /// Verified policy version.
        policy_version: u64,
        /// Verification round.
        round: u32,
        /// Index of the pair in D.
        query_index: u64,
        /// The expert state.
        expert_state: GameState,
        /// The expert action.
        expert_action: u8,
        /// The perturbed state.
        state: GameState,
        /// The deployed policy's action there.
        action: u8,
        /// Who found it.
        found_by: u8,
        /// GENUINE, BENIGN or FLOAT_ARTIFACT.
        counterexample_class: u8,
    }
}

message! {
    /// Counts of one verification round.
    VerificationReport {
        consts {}
        /// Message identity.
        id: MessageId,
        /// Verified policy version.
        policy_version: u64,
        /// Round number.
        round: u32,
        /// This verifier's index, from 0.
        worker: u32,
        /// Verifiers sharing the round.
        workers: u32,
        /// Box radius.
        eta: f32,
        /// The queries of this share.
        query_indices: Vec<u32>,
        /// Queries answered.
        queries: u32,
        /// Robust by bounds.
        robust_by_bounds: u32,
        /// Robust by Z3.
        robust_by_smt: u32,
        /// Genuine counterexamples.
        genuine: u32,
        /// Benign counterexamples.
        benign: u32,
        /// Float artifacts.
        float_artifacts: u32,
        /// Z3 gave up.
        unknown: u32,
        /// Wall time.
        wall_seconds: f64,
    }
}

message! {
    /// The learner's phase and progress.
    PipelineStatus {
        consts {
            /// REINFORCE warm-up.
            REINFORCE: &'static str = "reinforce" => "string",
            /// DAgger iterations.
            DAGGER: &'static str = "dagger" => "string",
            /// Verification and repair.
            VERIFY: &'static str = "verify" => "string",
            /// Certification over the serve space.
            CERTIFY: &'static str = "certify" => "string",
            /// Finished.
            DONE: &'static str = "done" => "string",
        }
        /// Message identity.
        id: MessageId,
        /// One of the phase constants.
        phase: String,
        /// Current weights version.
        policy_version: u64,
        /// DAgger iteration or verification round.
        iteration: u32,
        /// DAGGER: serves a simulator plays with one policy version at most.
        serves_per_version: u64,
        /// DAGGER: misses a simulator reports per policy version at most.
        failures_per_version: u32,
        /// |D|.
        labels: u64,
        /// Environment steps so far.
        env_steps: u64,
        /// Latest validation miss rate.
        validation_miss_rate: f64,
        /// Free text.
        detail: String,
    }
}

message! {
    /// A verifier asks for a box to certify.
    CertificationRequest {
        consts {}
        /// Message identity (its producer names the verifier).
        id: MessageId,
        /// The newest policy version whose weights the verifier holds.
        policy_version: u64,
    }
}

message! {
    /// A box of the serve space for one verifier.
    CertificationTask {
        consts {}
        /// Message identity.
        id: MessageId,
        /// The policy version to certify.
        policy_version: u64,
        /// The task's number within the certification of that version.
        task_id: u64,
        /// Producer name of the verifier it is for.
        worker: String,
        /// Lowest x0, vx, vy, p0.
        lo: Vec<f32>,
        /// Highest x0, vx, vy, p0.
        hi: Vec<f32>,
        /// Cuts from the serve space.
        depth: u32,
        /// Budget; what is not decided by then is returned open.
        time_limit_seconds: f64,
    }
}

message! {
    /// One box of a task's partition, with its evidence.
    CertifiedBox {
        consts {
            /// Every serve of the box is returned.
            CERTIFIED: u8 = 0 => "uint8",
            /// The box holds a missed serve.
            FAILING: u8 = 1 => "uint8",
            /// Not decided.
            OPEN: u8 = 2 => "uint8",
        }
        /// Lowest x0, vx, vy, p0.
        lo: Vec<f32>,
        /// Highest x0, vx, vy, p0.
        hi: Vec<f32>,
        /// CERTIFIED, FAILING or OPEN.
        status: u8,
        /// FAILING: a missed serve in the box.
        missed: Vec<f32>,
        /// Cuts from the task's box.
        depth: u32,
        /// CERTIFIED: the landing tick.
        landing_tick: u32,
        /// CERTIFIED: per tick, the possible actions as bits (1 Left, 2 Stay, 4 Right).
        #[serde(with = "crate::octets")]
        actions: Vec<u8>,
        /// CERTIFIED relationally: the landing map (sign, shift); else empty.
        anchor: Vec<f32>,
    }
}

message! {
    /// A verifier's partition of a task's box.
    CertificationResult {
        consts {}
        /// Message identity.
        id: MessageId,
        /// The certified policy version.
        policy_version: u64,
        /// The task answered.
        task_id: u64,
        /// The partition.
        boxes: Vec<CertifiedBox>,
        /// Proof attempts.
        boxes_tried: u64,
        /// Network bound evaluations.
        bound_passes: u64,
        /// Wall time of the task.
        wall_seconds: f64,
    }
}

/// Every message type of the package, in the order of `CMakeLists.txt`.
pub fn schema() -> Vec<MessageSchema> {
    vec![
        MessageId::schema(),
        GameState::schema(),
        StateBatch::schema(),
        ActionBatch::schema(),
        Trajectory::schema(),
        TrajectoryBatch::schema(),
        FailureEvent::schema(),
        PolicyWeights::schema(),
        Provenance::schema(),
        ExpertLabel::schema(),
        ExpertLabels::schema(),
        Dataset::schema(),
        DatasetEdit::schema(),
        Counterexample::schema(),
        VerificationReport::schema(),
        PipelineStatus::schema(),
        CertificationRequest::schema(),
        CertificationTask::schema(),
        CertifiedBox::schema(),
        CertificationResult::schema(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every `.msg` file has a Rust type, every Rust type a `.msg` file, and CMakeLists.txt
    /// lists them all. (Field-by-field agreement is checked against the official parser in
    /// tests/interop/test_msgs.py.)
    #[test]
    fn every_msg_file_has_a_rust_type_and_back() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/msg");
        let mut files: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().trim_end_matches(".msg").to_string())
            .collect();
        files.sort();
        let mut types: Vec<String> = schema().iter().map(|s| s.name.to_string()).collect();
        types.sort();
        assert_eq!(files, types);
        let cmake = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/CMakeLists.txt"))
            .unwrap();
        for t in &types {
            assert!(cmake.contains(&format!("\"msg/{t}.msg\"")), "{t} missing from CMakeLists.txt");
        }
    }

    #[test]
    fn dds_type_names_follow_ros2() {
        assert_eq!(GameState::dds_type_name(), "pong_msgs::msg::dds_::GameState_");
        assert_eq!(ActionBatch::schema().fields[4].ros_type, "uint8[]");
        assert_eq!(StateBatch::schema().fields[4].ros_type, "GameState[]");
    }
}
