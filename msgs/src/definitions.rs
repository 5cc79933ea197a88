//! Message definitions as text, for recorders: the `.msg` files of pong_msgs (embedded
//! verbatim) and definitions of the standard types the view uses (written from their Rust
//! mirrors, field for field), and the `ros2msg` schema of a type with its dependencies inlined
//! the way rosbag2 writes them (a line of 80 `=`, then `MSG: pkg/Type`, each dependency once,
//! depth first, in sorted order).

use std::collections::BTreeSet;

use crate::view;

macro_rules! embedded {
    ($($name:literal),* $(,)?) => {
        /// The `.msg` text of a pong_msgs type, by type name.
        pub fn pong_msg(name: &str) -> Option<&'static str> {
            match name {
                $($name => Some(include_str!(concat!("../msg/", $name, ".msg"))),)*
                _ => None,
            }
        }
    };
}

embedded!(
    "MessageId",
    "GameState",
    "StateBatch",
    "ActionBatch",
    "Trajectory",
    "TrajectoryBatch",
    "FailureEvent",
    "PolicyWeights",
    "Provenance",
    "ExpertLabel",
    "ExpertLabels",
    "Dataset",
    "DatasetEdit",
    "Counterexample",
    "VerificationReport",
    "PipelineStatus",
    "CertificationRequest",
    "CertificationTask",
    "CertifiedBox",
    "CertificationResult",
);

/// The definition text of `package/Type` (`pkg/msg/Type` is accepted too).
pub fn definition(full_name: &str) -> Option<String> {
    let (package, name) = split(full_name)?;
    if package == crate::PACKAGE {
        return pong_msg(name).map(str::to_string);
    }
    let s = view::schema().into_iter().find(|s| s.package == package && s.name == name)?;
    let mut text = String::new();
    for c in &s.constants {
        let value =
            if c.ros_type == "string" { format!("\"{}\"", c.value) } else { c.value.clone() };
        text.push_str(&format!("{} {}={}\n", c.ros_type, c.name, value));
    }
    for f in &s.fields {
        text.push_str(&format!("{} {}\n", f.ros_type, f.name));
    }
    Some(text)
}

fn split(full_name: &str) -> Option<(&str, &str)> {
    let mut parts = full_name.split('/');
    let package = parts.next()?;
    let mut name = parts.next()?;
    if name == "msg" {
        name = parts.next()?;
    }
    (parts.next().is_none() && !package.is_empty() && !name.is_empty()).then_some((package, name))
}

const PRIMITIVES: [&str; 17] = [
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring", "time", "duration",
];

/// The non-primitive types a definition's fields name, as `pkg/Type` (bare names resolve in
/// `package`).
fn dependencies(text: &str, package: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let Some(ty) = line.split_whitespace().next() else { continue };
        if line.split_whitespace().nth(1).is_some_and(|name| name.contains('=')) {
            continue; // a constant: `uint8 LEFT=0`
        }
        let base = ty.split('[').next().unwrap_or(ty);
        let base = base.split("<=").next().unwrap_or(base);
        if PRIMITIVES.contains(&base) {
            continue;
        }
        let full = if base.contains('/') {
            base.replace("/msg/", "/")
        } else {
            format!("{package}/{base}")
        };
        out.insert(full);
    }
    out
}

/// The `ros2msg` schema data of `pkg/msg/Type`: its definition, then every dependency.
pub fn ros2msg_schema(full_name: &str) -> Option<String> {
    let (package, name) = split(full_name)?;
    let root = definition(&format!("{package}/{name}"))?;
    let mut text = root.clone();
    let mut seen = BTreeSet::new();
    fn visit(
        text: &mut String,
        seen: &mut BTreeSet<String>,
        def: &str,
        package: &str,
    ) -> Option<()> {
        for dep in dependencies(def, package) {
            if !seen.insert(dep.clone()) {
                continue;
            }
            let body = definition(&dep)?;
            text.push('\n');
            text.push_str(&"=".repeat(80));
            text.push_str(&format!("\nMSG: {dep}\n{body}"));
            let dep_package = dep.split('/').next().unwrap_or(package).to_string();
            visit(text, seen, &body, &dep_package)?;
        }
        Some(())
    }
    visit(&mut text, &mut seen, &root, package)?;
    Some(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_inline_every_dependency_once() {
        let s = ros2msg_schema("pong_msgs/msg/FailureEvent").unwrap();
        assert!(s.starts_with(pong_msg("FailureEvent").unwrap()));
        for dep in ["pong_msgs/MessageId", "pong_msgs/Trajectory", "pong_msgs/GameState"] {
            assert_eq!(s.matches(&format!("MSG: {dep}\n")).count(), 1, "{dep} in\n{s}");
        }
        let m = ros2msg_schema("visualization_msgs/msg/MarkerArray").unwrap();
        for dep in [
            "visualization_msgs/Marker",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Pose",
        ] {
            assert_eq!(m.matches(&format!("MSG: {dep}\n")).count(), 1, "{dep} in\n{m}");
        }
        assert!(ros2msg_schema("pong_msgs/msg/Nothing").is_none());
        assert!(ros2msg_schema("nonsense").is_none());
    }

    #[test]
    fn every_pong_type_has_an_embedded_definition() {
        for s in crate::schema() {
            assert!(pong_msg(s.name).is_some(), "{} is not embedded", s.name);
            assert!(ros2msg_schema(&format!("pong_msgs/msg/{}", s.name)).is_some());
        }
    }
}
