//! The services a node offers a ROS user besides the parameter services: `std_srvs/srv/Trigger`
//! servers under the node's private namespace, declared in [`crate::topics::SERVICES`] and
//! named as rcl names services (`~/name`, then the service remap rules).

use pong_msgs::std_srvs::{TriggerRequest, TriggerResponse, TRIGGER};
use ros2_client::{Name, ServiceMapping, ServiceTypeName};

use crate::node::{StartError, Started};
use crate::topics::PipelineService;

/// A Trigger server.
pub type TriggerServer = ros2_client::Server<TriggerRequest, TriggerResponse>;

impl Started {
    /// The server of `service`, which must be one of this node's ([`crate::topics::SERVICES`]).
    pub fn trigger_server(
        &mut self,
        service: &PipelineService,
    ) -> Result<TriggerServer, StartError> {
        if service.node != self.default_name {
            let node = self.default_name.clone();
            return Err(StartError::UndeclaredService { node, service: service.name });
        }
        let node_name =
            self.ros_args.node_name.clone().unwrap_or_else(|| self.default_name.clone());
        let private = format!("~/{}", service.name);
        let resolved = self.ros_args.service_remapped(&private, self.node.namespace(), &node_name);
        let name = Name::parse(&resolved)
            .map_err(|source| StartError::Name { name: resolved.clone(), source })?;
        let kind = ServiceTypeName::new(TRIGGER.0, TRIGGER.1);
        let qos = pong_msgs::qos::SERVICES;
        self.node
            .create_server(ServiceMapping::Enhanced, &name, &kind, qos.clone(), qos)
            .map_err(|e| crate::node::dds("create a service", e))
    }
}

/// The response to a Trigger call: success with what was done, or failure with why.
pub fn trigger_response(outcome: Result<String, String>) -> TriggerResponse {
    match outcome {
        Ok(message) => TriggerResponse { success: true, message },
        Err(message) => TriggerResponse { success: false, message },
    }
}
