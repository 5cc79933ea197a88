//! `std_srvs/srv/Trigger`, the standard "do it now" service (ROS 2 Kilted, common_interfaces
//! 5.5; the `.srv` file of the PyPI wheel `ros-std-srvs`): rclpy and `ros2 service call` reach
//! fmrl's Trigger services with no fmrl-specific types. An rclpy client calling a node's
//! Trigger service proves the wire layout (`tests/interop/test_services.py`).

use serde::{Deserialize, Serialize};

/// The package and service type name, as ROS 2 tools write them.
pub const TRIGGER: (&str, &str) = ("std_srvs", "Trigger");

/// `std_srvs/srv/Trigger_Request`: no fields. ROS 2 serialises an empty structure as one
/// `uint8` named `structure_needs_at_least_one_member`, so the Rust side has it too.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TriggerRequest {
    structure_needs_at_least_one_member: u8,
}

/// `std_srvs/srv/Trigger_Response`: whether the action succeeded, and what it did or why not.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether the action succeeded.
    pub success: bool,
    /// What was done (e.g. the files written) or why it failed.
    pub message: String,
}

impl ros2_client::Message for TriggerRequest {}
impl ros2_client::Message for TriggerResponse {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_empty_request_is_one_octet_and_the_response_a_bool_then_a_string() {
        let request =
            cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&TriggerRequest::default()).unwrap();
        assert_eq!(request, [0]);
        let response = TriggerResponse { success: true, message: "ok".into() };
        let bytes = cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&response).unwrap();
        // bool, 3 octets of padding, string length 3 (with its NUL), "ok\0".
        assert_eq!(bytes, [1, 0, 0, 0, 3, 0, 0, 0, b'o', b'k', 0]);
    }
}
