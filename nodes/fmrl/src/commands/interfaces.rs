//! `fmrl interfaces`: the pong_msgs message types as the Rust side defines them (like
//! `ros2 interface show`), for users and for the schema check against the `.msg` files; and
//! with `--parameters`, every node's declared parameters, asked of the node binaries
//! themselves (`fmrl_node::node::DESCRIBE_PARAMETERS`), as the table ARCHITECTURE.md holds;
//! with `--topics`, which node publishes and subscribes to which topic and offers which
//! service (`fmrl_node::topics::ENDPOINTS` and `SERVICES`), also as ARCHITECTURE.md holds it.

use anyhow::Context as _;
use clap::Args;

use super::launch::NODE_BINARIES;
use super::print_json;

/// Arguments of `fmrl interfaces`.
#[derive(Args)]
pub struct InterfacesArgs {
    /// Print one JSON array (of message schemas, or of the nodes' parameters).
    #[arg(long)]
    pub json: bool,
    /// The nodes' declared parameters instead of the message types: a Markdown table, or with
    /// `--json` each node's description.
    #[arg(long, conflicts_with = "topics")]
    pub parameters: bool,
    /// Each node's topics and services instead of the message types: a Markdown table, or
    /// with `--json` one object per node and topic or service.
    #[arg(long)]
    pub topics: bool,
}

/// Each node's parameter description, from its binary beside `fmrl`.
pub fn node_parameters() -> anyhow::Result<Vec<serde_json::Value>> {
    let dir = super::launch::binaries_dir(&NODE_BINARIES)?;
    NODE_BINARIES
        .iter()
        .map(|node| {
            let out = std::process::Command::new(dir.join(node))
                .arg(fmrl_node::node::DESCRIBE_PARAMETERS)
                .output()
                .with_context(|| format!("cannot run {node}"))?;
            anyhow::ensure!(
                out.status.success(),
                "{node} {} failed: {}",
                fmrl_node::node::DESCRIBE_PARAMETERS,
                String::from_utf8_lossy(&out.stderr)
            );
            serde_json::from_slice(&out.stdout)
                .with_context(|| format!("{node} printed no parameter description"))
        })
        .collect()
}

/// The parameter table: one row per node and parameter.
pub fn parameter_table(nodes: &[serde_json::Value]) -> String {
    let mut t =
        String::from("| node | parameter | type | default | accepts | while running | meaning |\n");
    t.push_str("|---|---|---|---|---|---|---|\n");
    for node in nodes {
        let name = node["node"].as_str().unwrap_or("?");
        for p in node["parameters"].as_array().into_iter().flatten() {
            let cell = |k: &str| p[k].as_str().unwrap_or("").replace('|', "\\|");
            let live = if p["live"].as_bool() == Some(true) { "takes effect" } else { "refused" };
            t.push_str(&format!(
                "| {name} | `{}` | {} | `{}` | {} | {live} | {} |\n",
                cell("name"),
                cell("type"),
                cell("default"),
                cell("accepts"),
                cell("description")
            ));
        }
    }
    t
}

/// One JSON object per node and topic it publishes or subscribes to, then per service it
/// offers.
fn endpoint_rows() -> Vec<serde_json::Value> {
    let topics = fmrl_node::topics::endpoint_rows().map(|(node, direction, t)| {
        serde_json::json!({
            "node": node,
            "topic": t.name,
            "direction": direction,
            "type": t.ros_type(),
            "qos": pong_msgs::qos::profile_name(&t.qos),
        })
    });
    let services = fmrl_node::topics::SERVICES.iter().map(|s| {
        serde_json::json!({
            "node": s.node,
            "service": format!("~/{}", s.name),
            "direction": "serves",
            "type": s.ros_type(),
            "qos": pong_msgs::qos::profile_name(&pong_msgs::qos::SERVICES),
            "description": s.description,
        })
    });
    topics.chain(services).collect()
}

/// Runs `fmrl interfaces`.
pub fn run(args: InterfacesArgs) -> anyhow::Result<()> {
    if args.parameters {
        let nodes = node_parameters()?;
        if args.json {
            return print_json(&nodes);
        }
        print!("{}", parameter_table(&nodes));
        return Ok(());
    }
    if args.topics {
        if args.json {
            return print_json(&endpoint_rows());
        }
        print!("{}", fmrl_node::topics::endpoint_table());
        return Ok(());
    }
    let schema = pong_msgs::schema();
    if args.json {
        return print_json(&schema);
    }
    for message in schema {
        println!("{}/msg/{}", pong_msgs::PACKAGE, message.name);
        for c in &message.constants {
            println!("  {} {}={}", c.ros_type, c.name, c.value);
        }
        for f in &message.fields {
            println!("  {} {}", f.ros_type, f.name);
        }
    }
    Ok(())
}
