//! `fmrl interfaces`: the pong_msgs message types as the Rust side defines them (like
//! `ros2 interface show`), for users and for the schema check against the `.msg` files.

use clap::Args;

use super::print_json;

/// Arguments of `fmrl interfaces`.
#[derive(Args)]
pub struct InterfacesArgs {
    /// Print one JSON array of message schemas.
    #[arg(long)]
    pub json: bool,
}

/// Runs `fmrl interfaces`.
pub fn run(args: InterfacesArgs) -> anyhow::Result<()> {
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
