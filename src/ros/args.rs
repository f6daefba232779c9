//! ROS 2's command-line arguments (`--ros-args -r from:=to -p name:=value`) and the
//! environment (`ROS_DOMAIN_ID`), as rcl reads them: the node's name and namespace, topic
//! remapping, and parameters.

use super::RosError;
use ros2_client::parameters::ParameterValue;

/// What `--ros-args` and the environment set.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RosArgs {
    /// `-r __node:=name`.
    pub node_name: Option<String>,
    /// `-r __ns:=/namespace`.
    pub namespace: Option<String>,
    /// `-r from:=to`, in order.
    pub remaps: Vec<(String, String)>,
    /// `-r node:from:=to`: (node, from, to), for the node of that name only.
    pub node_remaps: Vec<(String, String, String)>,
    /// `-p name:=value`, in order (a later one wins).
    pub params: Vec<(String, ParameterValue)>,
    /// `ROS_DOMAIN_ID` (0 when unset).
    pub domain_id: u16,
    /// `--params-file` contents: (node pattern, parameter, value), in order.
    pub params_files: Vec<Vec<(String, String, ParameterValue)>>,
}

/// The parameters of a ROS 2 parameters file (YAML, as `ros2 launch` writes one): under each
/// node pattern (`/**`, a node name, or `/ns/name`), its `ros__parameters`, nested keys joined
/// by dots. Scalars and flow lists (`[a, b]`) are read; anything else is named as an error.
pub fn parse_params_file(text: &str) -> Result<Vec<(String, String, ParameterValue)>, String> {
    let mut out = Vec::new();
    let mut stack: Vec<(usize, String)> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let content = match line.find(" #") {
            Some(i) => &line[..i],
            None if line.trim_start().starts_with('#') => "",
            None => line,
        };
        if content.trim().is_empty() || content.trim() == "---" {
            continue;
        }
        let indent = content.len() - content.trim_start().len();
        let item = content.trim();
        if item.starts_with("- ") {
            return Err(format!(
                "line {}: block lists are not read; write the list as [a, b]",
                n + 1
            ));
        }
        let Some((key, value)) = item.split_once(':') else {
            return Err(format!("line {}: expected `key: value`", n + 1));
        };
        let key = key.trim().trim_matches('"').trim_matches('\'').to_string();
        while stack.last().is_some_and(|(i, _)| *i >= indent) {
            stack.pop();
        }
        let value = value.trim();
        if value.is_empty() {
            stack.push((indent, key));
            continue;
        }
        // node pattern, then `ros__parameters`, then the (nested) name
        let path: Vec<&str> = stack.iter().map(|(_, k)| k.as_str()).collect();
        if let [node, "ros__parameters", rest @ ..] = path.as_slice() {
            let mut name: Vec<&str> = rest.to_vec();
            name.push(&key);
            out.push((node.to_string(), name.join("."), parse_value(value)));
        }
    }
    Ok(out)
}

/// A parameter value as rcl reads one from the command line (YAML scalars): `true`/`false`,
/// integers, floats, `[a, b]` arrays of one kind, else a string.
pub fn parse_value(text: &str) -> ParameterValue {
    let t = text.trim();
    if let Some(inner) = t.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
        let items: Vec<ParameterValue> = inner
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(parse_value)
            .collect();
        // one kind for all the items, else strings (integers among doubles count as doubles)
        let bools: Option<Vec<bool>> = items
            .iter()
            .map(|v| match v {
                ParameterValue::Boolean(b) => Some(*b),
                _ => None,
            })
            .collect();
        if let Some(b) = bools {
            return ParameterValue::BooleanArray(b);
        }
        let ints: Option<Vec<i64>> = items
            .iter()
            .map(|v| match v {
                ParameterValue::Integer(i) => Some(*i),
                _ => None,
            })
            .collect();
        if let Some(i) = ints {
            return ParameterValue::IntegerArray(i);
        }
        let doubles: Option<Vec<f64>> = items
            .iter()
            .map(|v| match v {
                ParameterValue::Integer(i) => Some(*i as f64),
                ParameterValue::Double(d) => Some(*d),
                _ => None,
            })
            .collect();
        if let Some(d) = doubles {
            return ParameterValue::DoubleArray(d);
        }
        return ParameterValue::StringArray(
            inner
                .split(',')
                .map(|s| s.trim().trim_matches('"').trim_matches('\'').to_string())
                .filter(|s| !s.is_empty())
                .collect(),
        );
    }
    match t {
        "true" | "True" | "TRUE" => return ParameterValue::Boolean(true),
        "false" | "False" | "FALSE" => return ParameterValue::Boolean(false),
        _ => {}
    }
    if let Ok(i) = t.parse::<i64>() {
        return ParameterValue::Integer(i);
    }
    if let Ok(d) = t.parse::<f64>() {
        if d.is_finite() {
            return ParameterValue::Double(d);
        }
    }
    ParameterValue::String(t.trim_matches('"').trim_matches('\'').to_string())
}

fn split_assign<'a>(flag: &str, arg: Option<&'a String>) -> Result<(&'a str, &'a str), RosError> {
    let arg = arg.ok_or_else(|| RosError::Args {
        why: format!("{flag} needs an argument `name:=value`"),
    })?;
    arg.split_once(":=").ok_or_else(|| RosError::Args {
        why: format!("{flag} {arg}: expected `name:=value`"),
    })
}

impl RosArgs {
    /// Reads the arguments after `--ros-args` (up to a `--`), and `ROS_DOMAIN_ID` from `env`.
    pub fn parse(args: &[String], domain_env: Option<&str>) -> Result<Self, RosError> {
        let mut out = RosArgs::default();
        if let Some(d) = domain_env.map(str::trim).filter(|d| !d.is_empty()) {
            out.domain_id =
                d.parse::<u16>()
                    .ok()
                    .filter(|&d| d <= 232)
                    .ok_or_else(|| RosError::Args {
                        why: format!("ROS_DOMAIN_ID={d}: expected a number from 0 to 232"),
                    })?;
        }
        let mut it = args.iter().skip_while(|a| *a == "--ros-args").peekable();
        while let Some(a) = it.next() {
            match a.as_str() {
                "--ros-args" => {}
                "--" => break,
                "-r" | "--remap" => {
                    let (from, to) = split_assign(a, it.next())?;
                    // `node:from:=to` applies to the node of that name only (kept with its
                    // prefix, matched once the node's name is known)
                    if let Some((node, rest)) = from.split_once(':') {
                        out.node_remaps.push((node.to_string(), rest.to_string(), to.to_string()));
                        continue;
                    }
                    match from {
                        "__node" | "__name" => out.node_name = Some(to.to_string()),
                        "__ns" => out.namespace = Some(to.to_string()),
                        _ => out.remaps.push((from.to_string(), to.to_string())),
                    }
                }
                "-p" | "--param" => {
                    let (name, value) = split_assign(a, it.next())?;
                    out.params.push((name.to_string(), parse_value(value)));
                }
                "--log-level" | "--enclave" | "-e" => {
                    it.next();
                    tracing::info!("{a} is not used by terramem (use RUST_LOG for its logs)");
                }
                "--params-file" => {
                    let path = it.next().ok_or_else(|| RosError::Args {
                        why: "--params-file needs a file".into(),
                    })?;
                    let text = std::fs::read_to_string(path).map_err(|e| RosError::Args {
                        why: format!("--params-file {path}: {e}"),
                    })?;
                    out.params_files
                        .push(parse_params_file(&text).map_err(|why| RosError::Args {
                            why: format!("--params-file {path}: {why}"),
                        })?);
                }
                "--disable-rosout-logs" | "--disable-stdout-logs" | "--enable-stdout-logs"
                | "--enable-rosout-logs" | "--disable-external-lib-logs" => {}
                other => {
                    return Err(RosError::Args {
                        why: format!(
                            "unknown ROS argument `{other}` (read: -r from:=to, -p name:=value, -r __node:=name, -r __ns:=/ns)"
                        ),
                    })
                }
            }
        }
        // a node-specific rule names this node only: `__node`/`__ns` are read when the node's
        // own default name matches (see [`RosArgs::for_node`])
        if let Some(ns) = &out.namespace {
            if !ns.starts_with('/') {
                out.namespace = Some(format!("/{ns}"));
            }
        }
        Ok(out)
    }

    /// These arguments for the node whose default name is `default_name`: the node-specific
    /// rules (`name:from:=to`) that name it join the others, the rest are dropped; the
    /// parameters files' entries for this node (`/**`, its name or its full name) come before
    /// the `-p` ones, which win.
    pub fn for_node(&self, default_name: &str) -> RosArgs {
        let mut out = self.clone();
        out.node_remaps.clear();
        out.params_files.clear();
        for (node, from, to) in &self.node_remaps {
            if node != default_name {
                continue;
            }
            match from.as_str() {
                "__node" | "__name" => out.node_name = Some(to.clone()),
                "__ns" => {
                    out.namespace = Some(if to.starts_with('/') {
                        to.clone()
                    } else {
                        format!("/{to}")
                    })
                }
                _ => out.remaps.push((from.clone(), to.clone())),
            }
        }
        let name = out
            .node_name
            .clone()
            .unwrap_or_else(|| default_name.to_string());
        let full = format!("{}/{name}", out.namespace().trim_end_matches('/'));
        let mut from_files = Vec::new();
        for file in &self.params_files {
            for (node, key, value) in file {
                let node = node.trim_start_matches('/');
                if node == "**" || node == name || node == full.trim_start_matches('/') {
                    from_files.push((key.clone(), value.clone()));
                }
            }
        }
        from_files.append(&mut out.params);
        out.params = from_files;
        out
    }

    /// The namespace (`/` when none was given).
    pub fn namespace(&self) -> &str {
        self.namespace.as_deref().unwrap_or("/")
    }

    /// A topic's name after expansion (`~/x` is under the node, a relative name under the
    /// namespace) and remapping (the first rule that matches the expanded name).
    pub fn resolve(&self, node_name: &str, name: &str) -> String {
        let expand = |n: &str| -> String {
            let ns = self.namespace().trim_end_matches('/');
            if let Some(rest) = n.strip_prefix("~/") {
                format!("{ns}/{node_name}/{rest}")
            } else if n.starts_with('/') {
                n.to_string()
            } else {
                format!("{ns}/{n}")
            }
        };
        let full = expand(name);
        for (from, to) in &self.remaps {
            if expand(from) == full {
                return expand(to);
            }
        }
        full
    }

    /// The last `-p` value of `name`.
    pub fn param(&self, name: &str) -> Option<&ParameterValue> {
        self.params
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v)
    }
}

/// A parameter as a number, with the name in the error.
pub fn as_f64(name: &str, v: &ParameterValue) -> Result<f64, RosError> {
    match v {
        ParameterValue::Double(d) => Ok(*d),
        ParameterValue::Integer(i) => Ok(*i as f64),
        other => Err(RosError::Args {
            why: format!("parameter {name}: expected a number, got {other:?}"),
        }),
    }
}

/// A parameter as a boolean, with the name in the error.
pub fn as_bool(name: &str, v: &ParameterValue) -> Result<bool, RosError> {
    match v {
        ParameterValue::Boolean(b) => Ok(*b),
        other => Err(RosError::Args {
            why: format!("parameter {name}: expected true or false, got {other:?}"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn reads_names_remaps_and_params() {
        let a = RosArgs::parse(
            &args("--ros-args -r __node:=terrain -r __ns:=robot1 -r /camera/image_raw:=/cam/img -r odom:=/wheel/odom -p use_sim_time:=true -p cost_weight_friction:=0.5 -p n:=3 -p s:=hello"),
            Some("42"),
        )
        .unwrap();
        assert_eq!(a.node_name.as_deref(), Some("terrain"));
        assert_eq!(a.namespace(), "/robot1");
        assert_eq!(a.domain_id, 42);
        assert_eq!(
            a.param("use_sim_time"),
            Some(&ParameterValue::Boolean(true))
        );
        assert_eq!(
            a.param("cost_weight_friction"),
            Some(&ParameterValue::Double(0.5))
        );
        assert_eq!(a.param("n"), Some(&ParameterValue::Integer(3)));
        assert_eq!(a.param("s"), Some(&ParameterValue::String("hello".into())));
        assert_eq!(a.resolve("terrain", "/camera/image_raw"), "/cam/img");
        // relative names live in the namespace, and so do their remaps
        assert_eq!(a.resolve("terrain", "odom"), "/wheel/odom");
        assert_eq!(a.resolve("terrain", "~/costmap"), "/robot1/terrain/costmap");
        assert_eq!(a.resolve("terrain", "/tf"), "/tf");
        // a rule for another node is not ours
        let a = RosArgs::parse(
            &args("--ros-args -r camera:image:=/x -r terramem:odom:=/o"),
            None,
        )
        .unwrap()
        .for_node("terramem");
        assert_eq!(a.resolve("terramem", "/image"), "/image");
        assert_eq!(a.resolve("terramem", "/odom"), "/o");
    }

    #[test]
    fn refuses_what_it_cannot_read() {
        let e = RosArgs::parse(&args("--ros-args -p x"), None).unwrap_err();
        assert!(e.to_string().contains("name:=value"), "{e}");
        let e = RosArgs::parse(&args("--ros-args --bogus"), None).unwrap_err();
        assert!(e.to_string().contains("unknown ROS argument"), "{e}");
        let e = RosArgs::parse(&[], Some("999")).unwrap_err();
        assert!(e.to_string().contains("ROS_DOMAIN_ID"), "{e}");
    }

    #[test]
    fn parameters_files_as_launch_writes_them() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("p.yaml");
        std::fs::write(
            &f,
            "/**:\n  ros__parameters:\n    use_sim_time: true\n# a comment\nterramem:\n  ros__parameters:\n    cost_weight_friction: 0.25  # less\n    nested:\n      k: [1, 2]\nother_node:\n  ros__parameters:\n    cost_weight_friction: 9.0\n",
        )
        .unwrap();
        let a = RosArgs::parse(
            &[
                "--ros-args".into(),
                "--params-file".into(),
                f.display().to_string(),
                "-p".into(),
                "overlay_every:=2".into(),
            ],
            None,
        )
        .unwrap()
        .for_node("terramem");
        assert_eq!(
            a.param("use_sim_time"),
            Some(&ParameterValue::Boolean(true))
        );
        assert_eq!(
            a.param("cost_weight_friction"),
            Some(&ParameterValue::Double(0.25))
        );
        assert_eq!(
            a.param("nested.k"),
            Some(&ParameterValue::IntegerArray(vec![1, 2]))
        );
        assert_eq!(a.param("overlay_every"), Some(&ParameterValue::Integer(2)));
        assert!(parse_params_file("a:\n  - x\n")
            .unwrap_err()
            .contains("line 2"));
    }

    #[test]
    fn values_are_read_as_yaml_scalars() {
        assert_eq!(
            parse_value("[0.4, 0.3, 1]"),
            ParameterValue::DoubleArray(vec![0.4, 0.3, 1.0])
        );
        assert_eq!(
            parse_value("[1, 2]"),
            ParameterValue::IntegerArray(vec![1, 2])
        );
        assert_eq!(parse_value("1e-3"), ParameterValue::Double(1e-3));
        assert_eq!(parse_value("'x'"), ParameterValue::String("x".into()));
    }
}
