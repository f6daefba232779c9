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
    /// `-p name:=value`, in order (a later one wins).
    pub params: Vec<(String, ParameterValue)>,
    /// `ROS_DOMAIN_ID` (0 when unset).
    pub domain_id: u16,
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
        if items
            .iter()
            .all(|v| matches!(v, ParameterValue::Boolean(_)))
        {
            return ParameterValue::BooleanArray(
                items
                    .iter()
                    .filter_map(|v| match v {
                        ParameterValue::Boolean(b) => Some(*b),
                        _ => None,
                    })
                    .collect(),
            );
        }
        if items
            .iter()
            .all(|v| matches!(v, ParameterValue::Integer(_)))
        {
            return ParameterValue::IntegerArray(
                items
                    .iter()
                    .filter_map(|v| match v {
                        ParameterValue::Integer(i) => Some(*i),
                        _ => None,
                    })
                    .collect(),
            );
        }
        if items
            .iter()
            .all(|v| matches!(v, ParameterValue::Integer(_) | ParameterValue::Double(_)))
        {
            return ParameterValue::DoubleArray(
                items
                    .iter()
                    .filter_map(|v| match v {
                        ParameterValue::Integer(i) => Some(*i as f64),
                        ParameterValue::Double(d) => Some(*d),
                        _ => None,
                    })
                    .collect(),
            );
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
                    // `node:__node:=x` applies to one node of a process: we have one
                    let from = from.rsplit_once(':').map_or(from, |(_, f)| f);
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
                    return Err(RosError::Args {
                        why: "--params-file is not read: give each parameter with -p name:=value"
                            .into(),
                    })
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
        if let Some(ns) = &out.namespace {
            if !ns.starts_with('/') {
                out.namespace = Some(format!("/{ns}"));
            }
        }
        Ok(out)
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
