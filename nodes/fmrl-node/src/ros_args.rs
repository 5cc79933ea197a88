//! ROS 2 command-line arguments, as `rcl` reads them: everything between `--ros-args` and `--`
//! (or the end) is ROS's, the rest is the program's.
//!
//! Supported: `-p`/`--param name:=value` (the value read as YAML, as rcl does),
//! `--params-file FILE` (`node_name:` or `/**:` with `ros__parameters:`; a fully qualified
//! `/ns/node:` key, or the same nested by namespace, `ns:` `node:`, also matches),
//! `-r`/`--remap [node:]from:=to` including `__ns:=` and `__node:=` (names expanded to fully
//! qualified ones before they are compared, `rostopic://` and `rosservice://` schemes, a node
//! prefix matched against the name after `__node:=`), `-e`/`--enclave`,
//! `--log-level [logger:=]level` (the node's own logger by its name or its dotted
//! fully qualified name, or a library's by its crate, e.g. `rustdds:=debug`), and
//! `--enable-`/`--disable-rosout-logs` and `--enable-`/`--disable-stdout-logs`. Anything else
//! after `--ros-args` is an error, so a typo is not silently ignored; `--log-config-file` is
//! refused with what to use instead.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A parameter value, as ROS 2 types them.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    /// `bool`
    Bool(bool),
    /// `int64`
    Integer(i64),
    /// `double`
    Double(f64),
    /// `string`
    String(String),
    /// `bool[]`
    BoolArray(Vec<bool>),
    /// `int64[]`
    IntegerArray(Vec<i64>),
    /// `double[]`
    DoubleArray(Vec<f64>),
    /// `string[]`
    StringArray(Vec<String>),
}

impl ParamValue {
    /// The ROS 2 type name (`integer`, `double[]`, ...).
    pub fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "bool",
            ParamValue::Integer(_) => "integer",
            ParamValue::Double(_) => "double",
            ParamValue::String(_) => "string",
            ParamValue::BoolArray(_) => "bool[]",
            ParamValue::IntegerArray(_) => "integer[]",
            ParamValue::DoubleArray(_) => "double[]",
            ParamValue::StringArray(_) => "string[]",
        }
    }
}

impl std::fmt::Display for ParamValue {
    /// As in a parameters file: `3`, `0.5`, `true`, `text`, `[a, b]` (an empty string shows
    /// as `''`; a double that is an `f32`, such as a default taken from an `f32` setting, in
    /// `f32`'s shortest form).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        fn list<T: std::fmt::Display>(
            f: &mut std::fmt::Formatter<'_>,
            v: &[T],
        ) -> std::fmt::Result {
            let items: Vec<String> = v.iter().map(|x| x.to_string()).collect();
            write!(f, "[{}]", items.join(", "))
        }
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Double(d) if f64::from(*d as f32) == *d => write!(f, "{:?}", *d as f32),
            ParamValue::Double(d) => write!(f, "{d:?}"),
            ParamValue::String(s) if s.is_empty() => write!(f, "''"),
            ParamValue::String(s) => write!(f, "{s}"),
            ParamValue::BoolArray(v) => list(f, v),
            ParamValue::IntegerArray(v) => list(f, v),
            ParamValue::DoubleArray(v) => list(f, v),
            ParamValue::StringArray(v) => list(f, v),
        }
    }
}

/// What `--ros-args` said.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosArgs {
    /// Parameter overrides, later ones winning (files first, then `-p`, in order).
    pub params: BTreeMap<String, ParamValue>,
    /// Topic remappings `from -> to` that apply to this node (a `node:` prefix matched against
    /// its name after `__node:=`; `rosservice://` rules left out), in order: the first rule
    /// that matches a name wins, as in rcl. Names are as given; [`resolve`] expands them.
    pub remaps: Vec<(String, String)>,
    /// Service remappings, as [`Self::remaps`] for topics: rules without a scheme and
    /// `rosservice://` ones.
    pub service_remaps: Vec<(String, String)>,
    /// `--enclave`/`-e`: the security enclave (for DDS Security).
    pub enclave: Option<String>,
    /// `__ns:=` if given.
    pub namespace: Option<String>,
    /// `__node:=` if given.
    pub node_name: Option<String>,
    /// `--log-level` for this node's logger (or all loggers).
    pub log_level: Option<String>,
    /// `--log-level logger:=level` for other loggers (libraries, by crate name), in order.
    pub logger_levels: Vec<(String, String)>,
    /// `--disable-rosout-logs`: records go to stderr only.
    pub disable_rosout_logs: bool,
    /// `--disable-stdout-logs`: records go to `/rosout` only (rcl's name; fmrl logs to stderr).
    pub disable_stdout_logs: bool,
    /// Parameter files read, in order.
    pub params_files: Vec<PathBuf>,
}

/// A malformed ROS argument.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RosArgsError {
    /// The argument is not one ROS knows.
    #[error("unknown ROS argument '{0}' (supported: -p/--param, --params-file, -r/--remap, -e/--enclave, --log-level, --enable-/--disable-rosout-logs, --enable-/--disable-stdout-logs)")]
    Unknown(String),
    /// An argument rcl knows that fmrl does not support.
    #[error("{0}")]
    Unsupported(String),
    /// The option needs a value.
    #[error("'{0}' needs a value")]
    MissingValue(String),
    /// A `name:=value` pair is malformed.
    #[error("'{0}' is not of the form name:=value")]
    NotAssignment(String),
    /// A parameter value cannot be read.
    #[error("parameter '{name}': {reason}")]
    BadValue {
        /// The parameter.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A parameters file cannot be used.
    #[error("parameters file '{path}': {reason}")]
    ParamsFile {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// Splits `args` (without the program name) into the program's own arguments and the ROS
/// arguments, and parses the latter for the node named `node` (its default name).
pub fn split(args: &[String], node: &str) -> Result<(Vec<String>, RosArgs), RosArgsError> {
    let mut own = Vec::new();
    let mut ros = Vec::new();
    let mut in_ros = false;
    for arg in args {
        match arg.as_str() {
            "--ros-args" => in_ros = true,
            "--" if in_ros => in_ros = false,
            _ if in_ros => ros.push(arg.clone()),
            _ => own.push(arg.clone()),
        }
    }
    Ok((own, parse(&ros, node)?))
}

/// A remap rule's left side as `(node prefix, name)`: `node:from`, or `from`. A `://` scheme
/// (`rostopic://states`) is part of the name: the prefix ends at the colon before it.
fn split_rule(lhs: &str) -> (Option<&str>, &str) {
    let colon = match lhs.find("://") {
        Some(scheme) => lhs[..scheme].rfind(':'),
        None => lhs.find(':'),
    };
    match colon {
        Some(c) if c > 0 && c + 1 < lhs.len() => (Some(&lhs[..c]), &lhs[c + 1..]),
        _ => (None, lhs),
    }
}

/// The fully qualified form of a topic name as rcl expands it for a node named `node` in
/// `namespace`: absolute names stay, `~/x` is under the node, others under the namespace.
pub fn resolve(name: &str, namespace: &str, node: &str) -> String {
    let ns = namespace.trim_end_matches('/');
    if name.starts_with('/') {
        name.to_string()
    } else if let Some(private) = name.strip_prefix("~/") {
        format!("{ns}/{node}/{private}")
    } else if name == "~" {
        format!("{ns}/{node}")
    } else {
        format!("{ns}/{name}")
    }
}

impl RosArgs {
    /// The name `name` (relative to `namespace`, for the node `node`) becomes after the remap
    /// rules: the first rule whose fully qualified `from` equals the name's wins, and its `to`
    /// is expanded the same way; unmatched names are returned expanded.
    pub fn remapped(&self, name: &str, namespace: &str, node: &str) -> String {
        first_match(&self.remaps, name, namespace, node)
    }

    /// A service name after the service rules, as [`Self::remapped`] for topics.
    pub fn service_remapped(&self, name: &str, namespace: &str, node: &str) -> String {
        first_match(&self.service_remaps, name, namespace, node)
    }
}

/// `name`, fully qualified, after the first of `rules` that matches it.
fn first_match(rules: &[(String, String)], name: &str, namespace: &str, node: &str) -> String {
    let full = resolve(name, namespace, node);
    rules
        .iter()
        .find(|(from, _)| resolve(from, namespace, node) == full)
        .map_or(full, |(_, to)| resolve(to, namespace, node))
}

fn assignment(text: &str) -> Result<(&str, &str), RosArgsError> {
    text.split_once(":=").ok_or_else(|| RosArgsError::NotAssignment(text.to_string()))
}

/// Parses the arguments that follow `--ros-args`.
pub fn parse(args: &[String], node: &str) -> Result<RosArgs, RosArgsError> {
    let mut out = RosArgs::default();
    let mut rules: Vec<(Option<String>, String, String)> = Vec::new();
    let mut files = Vec::new();
    let mut overrides = Vec::new();
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let mut value =
            || it.next().cloned().ok_or_else(|| RosArgsError::MissingValue(arg.clone()));
        match arg.as_str() {
            "-p" | "--param" => {
                let text = value()?;
                let (name, v) = assignment(&text)?;
                overrides.push((name.to_string(), parse_value(name, v)?));
            }
            "--params-file" => files.push(PathBuf::from(value()?)),
            "-r" | "--remap" => {
                let text = value()?;
                let (lhs, to) = assignment(&text)?;
                let (target, from) = split_rule(lhs);
                match from {
                    // Matched against the node's own name, as rcl does.
                    "__ns" if target.is_none_or(|t| t == node) => {
                        out.namespace = Some(to.to_string())
                    }
                    "__node" | "__name" if target.is_none_or(|t| t == node) => {
                        out.node_name = Some(to.to_string())
                    }
                    "__ns" | "__node" | "__name" => {}
                    _ => rules.push((target.map(str::to_string), from.to_string(), to.to_string())),
                }
            }
            "-e" | "--enclave" => out.enclave = Some(value()?),
            "--log-config-file" => {
                return Err(RosArgsError::Unsupported(
                    "--log-config-file: fmrl's nodes log through tracing, not a logging \
                     backend configuration; use --log-level [logger:=]severity"
                        .into(),
                ))
            }
            "--log-level" => {
                let text = value()?;
                match text.split_once(":=") {
                    Some((logger, level)) => {
                        out.logger_levels.push((logger.to_string(), log_level(level)?))
                    }
                    None => out.log_level = Some(log_level(&text)?),
                }
            }
            "--disable-rosout-logs" => out.disable_rosout_logs = true,
            "--enable-rosout-logs" => out.disable_rosout_logs = false,
            "--disable-stdout-logs" => out.disable_stdout_logs = true,
            "--enable-stdout-logs" => out.disable_stdout_logs = false,
            other => return Err(RosArgsError::Unknown(other.to_string())),
        }
    }
    let name = out.node_name.clone().unwrap_or_else(|| node.to_string());
    // Topic rules with a node prefix apply to the node by its name after `__node:=`.
    for (target, from, to) in rules {
        if target.is_none_or(|t| t == name) {
            if let Some(from) = from.strip_prefix("rostopic://") {
                out.remaps.push((from.to_string(), to.trim_start_matches("rostopic://").into()));
            } else if let Some(from) = from.strip_prefix("rosservice://") {
                let to = to.trim_start_matches("rosservice://").into();
                out.service_remaps.push((from.to_string(), to));
            } else {
                out.remaps.push((from.clone(), to.clone()));
                out.service_remaps.push((from, to));
            }
        }
    }
    // The node's own logger, by its name or its dotted fully qualified name, as rcl names it.
    let namespace = out.namespace.clone().unwrap_or_default();
    let dotted = crate::rosout::logger_name(&format!("{}/{name}", namespace.trim_end_matches('/')));
    let (own, others): (Vec<_>, Vec<_>) = std::mem::take(&mut out.logger_levels)
        .into_iter()
        .partition(|(logger, _)| *logger == name || *logger == node || *logger == dotted);
    if let Some((_, level)) = own.into_iter().last() {
        out.log_level = Some(level);
    }
    out.logger_levels = others;
    for file in &files {
        for (k, v) in read_params_file(file, &name, out.namespace.as_deref())? {
            out.params.insert(k, v);
        }
    }
    out.params_files = files;
    for (k, v) in overrides {
        out.params.insert(k, v);
    }
    Ok(out)
}

/// A `--log-level` severity as rcl spells it (any case: debug, info, warn, error, fatal; `unset`
/// is refused, as fmrl has no logger hierarchy to inherit from), as a `tracing` level.
fn log_level(text: &str) -> Result<String, RosArgsError> {
    let level = match text.to_ascii_lowercase().as_str() {
        "debug" => "debug",
        "info" => "info",
        "warn" | "warning" => "warn",
        "error" | "fatal" => "error",
        _ => {
            return Err(RosArgsError::BadValue {
                name: "--log-level".into(),
                reason: format!("'{text}' is not a severity (debug, info, warn, error, fatal)"),
            })
        }
    };
    Ok(level.to_string())
}

/// Reads a parameter value the way rcl does: as a YAML scalar or flow sequence.
pub fn parse_value(name: &str, text: &str) -> Result<ParamValue, RosArgsError> {
    let yaml: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| {
        RosArgsError::BadValue { name: name.into(), reason: format!("not YAML: {e}") }
    })?;
    from_yaml(name, &yaml)
}

fn from_yaml(name: &str, v: &serde_yaml::Value) -> Result<ParamValue, RosArgsError> {
    use serde_yaml::Value as Y;
    let bad = |reason: &str| RosArgsError::BadValue { name: name.into(), reason: reason.into() };
    Ok(match v {
        Y::Bool(b) => ParamValue::Bool(*b),
        Y::Number(n) if n.is_i64() => ParamValue::Integer(n.as_i64().unwrap_or_default()),
        Y::Number(n) => ParamValue::Double(n.as_f64().ok_or_else(|| bad("number out of range"))?),
        Y::String(s) => ParamValue::String(s.clone()),
        Y::Null => ParamValue::String(String::new()),
        Y::Sequence(items) => {
            let values = items.iter().map(|i| from_yaml(name, i)).collect::<Result<Vec<_>, _>>()?;
            match values.first() {
                None => ParamValue::StringArray(Vec::new()),
                Some(ParamValue::Bool(_)) => ParamValue::BoolArray(
                    values
                        .iter()
                        .map(|v| {
                            if let ParamValue::Bool(b) = v {
                                Ok(*b)
                            } else {
                                Err(bad("mixed array"))
                            }
                        })
                        .collect::<Result<_, _>>()?,
                ),
                Some(ParamValue::Integer(_))
                    if values.iter().all(|v| matches!(v, ParamValue::Integer(_))) =>
                {
                    ParamValue::IntegerArray(
                        values
                            .iter()
                            .filter_map(|v| {
                                if let ParamValue::Integer(i) = v {
                                    Some(*i)
                                } else {
                                    None
                                }
                            })
                            .collect(),
                    )
                }
                Some(ParamValue::Integer(_) | ParamValue::Double(_)) => ParamValue::DoubleArray(
                    values
                        .iter()
                        .map(|v| match v {
                            ParamValue::Integer(i) => Ok(*i as f64),
                            ParamValue::Double(d) => Ok(*d),
                            _ => Err(bad("mixed array")),
                        })
                        .collect::<Result<_, _>>()?,
                ),
                Some(ParamValue::String(_)) => ParamValue::StringArray(
                    values
                        .iter()
                        .map(|v| {
                            if let ParamValue::String(s) = v {
                                Ok(s.clone())
                            } else {
                                Err(bad("mixed array"))
                            }
                        })
                        .collect::<Result<_, _>>()?,
                ),
                Some(_) => return Err(bad("nested arrays are not parameter values")),
            }
        }
        Y::Mapping(_) | Y::Tagged(_) => return Err(bad("maps are not parameter values")),
    })
}

/// The parameters a ROS 2 YAML parameters file gives the node `name` in `namespace`: entries
/// under wildcard keys that match its fully qualified name (`/**`, `/fmrl/diagnoser_*`; `*`
/// stands for any characters but `/`, `**` for any), then under `name`, then under its fully
/// qualified name, each in file order; later entries override earlier ones.
pub fn read_params_file(
    path: &Path,
    name: &str,
    namespace: Option<&str>,
) -> Result<BTreeMap<String, ParamValue>, RosArgsError> {
    let err =
        |reason: String| RosArgsError::ParamsFile { path: path.display().to_string(), reason };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let doc: serde_yaml::Value =
        serde_yaml::from_str(&text).map_err(|e| err(format!("not YAML: {e}")))?;
    let map = doc
        .as_mapping()
        .ok_or_else(|| err("the top level must map node names to ros__parameters".into()))?;
    let ns = namespace.unwrap_or("").trim_end_matches('/');
    let fqn = format!("{ns}/{name}");
    // Node keys, flat (`/fmrl/pair_0/pong_sim:`) or nested by namespace (`fmrl:` `pair_0:`
    // `pong_sim:`), each with its ros__parameters.
    let mut sections = Vec::new();
    node_sections(map, "", &mut sections).map_err(err)?;
    let matches = |key: &str, wild: bool| {
        let key = key.trim_start_matches('/');
        if wild {
            key.contains('*') && glob_matches(key, fqn.trim_start_matches('/'))
        } else {
            key == name || key == fqn.trim_start_matches('/')
        }
    };
    let mut out = BTreeMap::new();
    // Wildcards first, then the node's own keys, later keys winning, as rcl applies them.
    for wild in [true, false] {
        for (key, params) in &sections {
            if matches(key, wild) {
                flatten(params, "", &mut out).map_err(|e| err(e.to_string()))?;
            }
        }
    }
    Ok(out)
}

/// The `(node key, ros__parameters)` sections of a parameters file, nested keys joined by `/`.
fn node_sections<'a>(
    map: &'a serde_yaml::Mapping,
    prefix: &str,
    out: &mut Vec<(String, &'a serde_yaml::Mapping)>,
) -> Result<(), String> {
    for (k, v) in map {
        let key = k.as_str().ok_or_else(|| format!("the key {k:?} is not a node name"))?;
        let path = if prefix.is_empty() {
            key.to_string()
        } else {
            format!("{}/{}", prefix.trim_end_matches('/'), key.trim_start_matches('/'))
        };
        let inner = v.as_mapping().ok_or_else(|| format!("'{path}' has no ros__parameters map"))?;
        match inner.get("ros__parameters") {
            Some(params) => {
                let params = params
                    .as_mapping()
                    .ok_or_else(|| format!("'{path}' has no ros__parameters map"))?;
                out.push((path, params));
            }
            None => node_sections(inner, &path, out)?,
        }
    }
    Ok(())
}

/// Whether `text` matches the ROS 2 node-name pattern `pattern` (`*`: any characters but `/`,
/// `**`: any characters).
fn glob_matches(pattern: &str, text: &str) -> bool {
    glob_bytes(pattern.as_bytes(), text.as_bytes())
}

fn glob_bytes(p: &[u8], t: &[u8]) -> bool {
    if let Some(rest) = p.strip_prefix(b"**") {
        // `**/x` also matches `x` itself.
        if rest.strip_prefix(b"/").is_some_and(|after| glob_bytes(after, t)) {
            return true;
        }
        return (0..=t.len()).any(|i| glob_bytes(rest, &t[i..]));
    }
    if let Some(rest) = p.strip_prefix(b"*") {
        for i in 0..=t.len() {
            if glob_bytes(rest, &t[i..]) {
                return true;
            }
            if t.get(i) == Some(&b'/') {
                return false;
            }
        }
        return false;
    }
    match (p.first(), t.first()) {
        (None, None) => true,
        (Some(a), Some(b)) if a == b => glob_bytes(&p[1..], &t[1..]),
        _ => false,
    }
}

/// Nested maps become dotted names, as in ROS 2.
fn flatten(
    map: &serde_yaml::Mapping,
    prefix: &str,
    out: &mut BTreeMap<String, ParamValue>,
) -> Result<(), RosArgsError> {
    for (k, v) in map {
        let key = k.as_str().map(str::to_string).unwrap_or_else(|| format!("{k:?}"));
        let name = if prefix.is_empty() { key } else { format!("{prefix}.{key}") };
        match v {
            serde_yaml::Value::Mapping(inner) => flatten(inner, &name, out)?,
            other => {
                out.insert(name.clone(), from_yaml(&name, other)?);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(text: &str) -> Vec<String> {
        text.split_whitespace().map(str::to_string).collect()
    }

    #[test]
    fn splits_program_and_ros_arguments() {
        let (own, ros) =
            split(&args("--json --ros-args -p envs:=16 -r __ns:=/a -- --extra"), "pong_sim")
                .unwrap();
        assert_eq!(own, args("--json --extra"));
        assert_eq!(ros.params["envs"], ParamValue::Integer(16));
        assert_eq!(ros.namespace.as_deref(), Some("/a"));
    }

    #[test]
    fn reads_parameters_remaps_names_and_log_levels() {
        let ros = parse(
            &args("-p eta:=0.005 -p name:=fast -p on:=true -p dims:=[0,1] -p mix:=[1,2.5] -r states:=/other/states -r pong_sim:__node:=sim2 -r learner:__node:=nope --log-level debug"),
            "pong_sim",
        )
        .unwrap();
        assert_eq!(ros.params["eta"], ParamValue::Double(0.005));
        assert_eq!(ros.params["name"], ParamValue::String("fast".into()));
        assert_eq!(ros.params["on"], ParamValue::Bool(true));
        assert_eq!(ros.params["dims"], ParamValue::IntegerArray(vec![0, 1]));
        assert_eq!(ros.params["mix"], ParamValue::DoubleArray(vec![1.0, 2.5]));
        assert_eq!(ros.remaps, vec![("states".to_string(), "/other/states".to_string())]);
        assert_eq!(
            ros.node_name.as_deref(),
            Some("sim2"),
            "remaps aimed at other nodes are ignored"
        );
        assert_eq!(ros.log_level.as_deref(), Some("debug"));
        let other = parse(&args("--log-level learner:=warn"), "pong_sim").unwrap();
        assert_eq!(other.log_level, None);
        assert_eq!(other.logger_levels, vec![("learner".to_string(), "warn".to_string())]);
    }

    #[test]
    fn log_levels_name_loggers_as_rcl_does() {
        let ros = parse(
            &args("-r __ns:=/fmrl/pair_0 --log-level WARN --log-level fmrl.pair_0.pong_sim:=Debug --log-level rustdds:=info --disable-rosout-logs --disable-stdout-logs"),
            "pong_sim",
        )
        .unwrap();
        assert_eq!(ros.log_level.as_deref(), Some("debug"), "the dotted name is the node's");
        assert_eq!(ros.logger_levels, vec![("rustdds".to_string(), "info".to_string())]);
        assert!(ros.disable_rosout_logs && ros.disable_stdout_logs);
        let fatal = parse(&args("--log-level fatal --enable-rosout-logs"), "pong_sim").unwrap();
        assert_eq!(fatal.log_level.as_deref(), Some("error"));
        assert!(!fatal.disable_rosout_logs);
        let e = parse(&args("--log-level loud"), "pong_sim").unwrap_err();
        assert!(e.to_string().contains("'loud' is not a severity"), "{e}");
    }

    #[test]
    fn params_files_apply_wildcard_then_node_then_overrides() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.yaml");
        std::fs::write(
            &file,
            "/**:\n  ros__parameters:\n    envs: 8\n    seed: 1\npong_sim:\n  ros__parameters:\n    envs: 32\n    physics:\n      speed: 0.02\n",
        )
        .unwrap();
        let text = format!("--params-file {} -p seed:=5", file.display());
        let ros = parse(&args(&text), "pong_sim").unwrap();
        assert_eq!(ros.params["envs"], ParamValue::Integer(32));
        assert_eq!(ros.params["seed"], ParamValue::Integer(5));
        assert_eq!(ros.params["physics.speed"], ParamValue::Double(0.02));
    }

    #[test]
    fn node_name_wildcards_match_as_in_ros2() {
        assert!(glob_matches("**", "fmrl/diagnoser_0"));
        assert!(glob_matches("fmrl/diagnoser_*", "fmrl/diagnoser_1"));
        assert!(!glob_matches("fmrl/diagnoser_*", "fmrl/verifier_1"));
        assert!(!glob_matches("*", "fmrl/learner"), "* stops at /");
        assert!(glob_matches("**/pong_sim", "fmrl/pair_0/pong_sim"));
        assert!(glob_matches("**/pong_sim", "pong_sim"));
        assert!(!glob_matches("**/pong_sim", "fmrl/pong_simulator"));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.yaml");
        std::fs::write(
            &path,
            "/**:\n  ros__parameters:\n    a: 1\n/fmrl/diagnoser_*:\n  ros__parameters:\n    a: 2\n    b: 3\ndiagnoser_1:\n  ros__parameters:\n    b: 4\n",
        )
        .unwrap();
        let p = read_params_file(&path, "diagnoser_1", Some("/fmrl")).unwrap();
        assert_eq!(p["a"], ParamValue::Integer(2));
        assert_eq!(p["b"], ParamValue::Integer(4));
        let q = read_params_file(&path, "learner", Some("/fmrl")).unwrap();
        assert_eq!(q["a"], ParamValue::Integer(1));
        assert!(!q.contains_key("b"));
    }

    #[test]
    fn mistakes_are_errors() {
        assert_eq!(parse(&args("-p"), "n").unwrap_err(), RosArgsError::MissingValue("-p".into()));
        assert!(matches!(parse(&args("-p envs=16"), "n"), Err(RosArgsError::NotAssignment(_))));
        assert!(matches!(
            parse(&args("--disable-external-lib-logs"), "n"),
            Err(RosArgsError::Unknown(_))
        ));
        let e = parse(&args("--log-config-file log.conf"), "n").unwrap_err();
        assert!(e.to_string().contains("--log-level"), "{e}");
        assert!(matches!(parse(&args("-p x:={a: 1}"), "n"), Err(RosArgsError::BadValue { .. })));
        assert!(matches!(
            parse(&args("--params-file /no/such.yaml"), "n"),
            Err(RosArgsError::ParamsFile { .. })
        ));
    }

    /// rcl's remap grammar (rcl/src/remap.c, rcl_remap_topic_name and its tests): a rule's
    /// names are expanded to fully qualified names before they are compared; `node:` prefixes
    /// are matched against the node's name after `__node:=`; `rostopic://` rules apply to
    /// topics and `rosservice://` ones do not; the first matching rule wins.
    #[test]
    fn remap_rules_match_as_rcl_expands_them() {
        let ros = parse(
            &args("-r __node:=sim2 -r /fmrl/pair_0/states:=/other/states -r pong_sim:actions:=/a -r sim2:failures:=/f -r rostopic://view:=shown -r rosservice://trajectories:=/no -r ~/debug:=/d -r states:=/second -e /fmrl/pong_sim"),
            "pong_sim",
        )
        .unwrap();
        let (ns, node) = ("/fmrl/pair_0", "sim2");
        assert_eq!(ros.remapped("states", ns, node), "/other/states", "by its full name");
        assert_eq!(
            ros.remapped("actions", ns, node),
            "/fmrl/pair_0/actions",
            "not the name it had"
        );
        assert_eq!(ros.remapped("failures", ns, node), "/f", "the name after __node:=");
        assert_eq!(ros.remapped("view", ns, node), "/fmrl/pair_0/shown", "to is relative too");
        assert_eq!(ros.remapped("trajectories", ns, node), "/fmrl/pair_0/trajectories");
        assert_eq!(ros.service_remapped("trajectories", ns, node), "/no", "a service rule");
        assert_eq!(ros.service_remapped("states", ns, node), "/other/states", "rules of both");
        assert_eq!(ros.service_remapped("view", ns, node), "/fmrl/pair_0/view", "a topic rule");
        assert_eq!(ros.remapped("~/debug", ns, node), "/d");
        assert_eq!(ros.remapped("status", "/", node), "/status", "the root namespace");
        assert_eq!(ros.enclave.as_deref(), Some("/fmrl/pong_sim"));
        assert_eq!(ros.node_name.as_deref(), Some("sim2"));
        // __ns and __node rules with a prefix name the node by its own name.
        let other = parse(&args("-r learner:__ns:=/x -r pong_sim:__ns:=/y"), "pong_sim").unwrap();
        assert_eq!(other.namespace.as_deref(), Some("/y"));
    }

    #[test]
    fn params_files_may_nest_node_keys_by_namespace() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.yaml");
        std::fs::write(
            &file,
            "fmrl:\n  pair_0:\n    pong_sim:\n      ros__parameters:\n        envs: 8\n  '*':\n    ros__parameters:\n      seed: 3\n/fmrl/pair_1/pong_sim:\n  ros__parameters:\n    envs: 9\n",
        )
        .unwrap();
        let p = read_params_file(&file, "pong_sim", Some("/fmrl/pair_0")).unwrap();
        assert_eq!(p["envs"], ParamValue::Integer(8));
        assert!(!p.contains_key("seed"), "'/fmrl/*' does not reach into /fmrl/pair_0");
        let q = read_params_file(&file, "pong_sim", Some("/fmrl/pair_1")).unwrap();
        assert_eq!(q["envs"], ParamValue::Integer(9));
        let r = read_params_file(&file, "learner", Some("/fmrl")).unwrap();
        assert_eq!(r["seed"], ParamValue::Integer(3), "a nested wildcard");
    }
}
