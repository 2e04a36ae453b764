//! `swarmstep sweep --set PATH=V1,V2,…`: a parameter grid over a scenario config, addressed by
//! the config's JSON paths (`brain.delta_vd`, `robots[0].x`, `arena.width`). The grid is the
//! product of every `--set`, in the order given (the last one varies fastest). Every cell's
//! config is rebuilt through serde and validated, so a bad path or value is refused naming it
//! before anything runs.

use serde_json::Value;
use swarmstep_proto::ScenarioConfig;

/// Why a `--set` was refused.
#[derive(Debug, thiserror::Error)]
pub enum GridError {
    #[error("--set {0:?}: want PATH=V1,V2,… (e.g. brain.delta_vd=1.2,1.8,2.4)")]
    Syntax(String),
    #[error("--set {path}: {message}")]
    Path { path: String, message: String },
    #[error("--set {path}={value}: {message}")]
    Value {
        path: String,
        value: String,
        message: String,
    },
    #[error("--set {0} is given twice; list all its values in one --set")]
    Repeated(String),
}

/// One axis of the grid: a config path and the values it takes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Axis {
    pub path: String,
    pub values: Vec<Value>,
}

/// One step of a path: a field of an object or an entry of a list.
#[derive(Debug, Clone, PartialEq)]
enum Step {
    Key(String),
    Index(usize),
}

fn parse_path(path: &str) -> Result<Vec<Step>, GridError> {
    let bad = |message: &str| GridError::Path {
        path: path.to_string(),
        message: message.to_string(),
    };
    let mut steps = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty() {
            return Err(bad(
                "empty field name (paths look like brain.delta_vd or robots[0].x)",
            ));
        }
        steps.push(Step::Key(key.to_string()));
        while !rest.is_empty() {
            let close = rest
                .find(']')
                .filter(|_| rest.starts_with('['))
                .ok_or_else(|| bad("an index is written [N]"))?;
            let n = rest[1..close]
                .parse::<usize>()
                .map_err(|_| bad("an index is a whole number, as in robots[0]"))?;
            steps.push(Step::Index(n));
            rest = &rest[close + 1..];
        }
    }
    Ok(steps)
}

/// Split `V1,V2,…` at the commas outside brackets, braces and quotes; each value is JSON if it
/// parses as JSON, else a string (so `paper,balanced` needs no quotes).
fn parse_values(text: &str) -> Vec<Value> {
    let mut parts = Vec::new();
    let (mut depth, mut quoted, mut start) = (0i32, false, 0usize);
    let bytes = text.as_bytes();
    for (i, &b) in bytes.iter().enumerate() {
        match b {
            b'"' if i == 0 || bytes[i - 1] != b'\\' => quoted = !quoted,
            b'[' | b'{' if !quoted => depth += 1,
            b']' | b'}' if !quoted => depth -= 1,
            b',' if !quoted && depth == 0 => {
                parts.push(&text[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&text[start..]);
    parts
        .into_iter()
        .map(|p| {
            let p = p.trim();
            serde_json::from_str(p).unwrap_or_else(|_| Value::String(p.to_string()))
        })
        .collect()
}

/// Parse one `--set PATH=V1,V2,…`.
pub fn parse_axis(arg: &str) -> Result<Axis, GridError> {
    let (path, values) = arg
        .split_once('=')
        .ok_or_else(|| GridError::Syntax(arg.to_string()))?;
    let path = path.trim();
    if path.is_empty() || values.trim().is_empty() {
        return Err(GridError::Syntax(arg.to_string()));
    }
    parse_path(path)?;
    let values = parse_values(values);
    if values.iter().any(|v| v.as_str() == Some("")) {
        return Err(GridError::Syntax(arg.to_string()));
    }
    Ok(Axis {
        path: path.to_string(),
        values,
    })
}

/// Parse every `--set`, refusing a path given twice.
pub fn parse_axes(args: &[String]) -> Result<Vec<Axis>, GridError> {
    let mut axes: Vec<Axis> = Vec::new();
    for a in args {
        let axis = parse_axis(a)?;
        if axes.iter().any(|x| x.path == axis.path) {
            return Err(GridError::Repeated(axis.path));
        }
        axes.push(axis);
    }
    Ok(axes)
}

/// The value at `path` inside `root`, for writing.
fn slot<'a>(root: &'a mut Value, path: &str) -> Result<&'a mut Value, GridError> {
    let mut here = root;
    let mut at = String::new();
    for step in parse_path(path)? {
        let bad = |message: String| GridError::Path {
            path: path.to_string(),
            message,
        };
        here = match step {
            Step::Key(k) => {
                let Value::Object(map) = here else {
                    return Err(bad(format!("{at} is not an object, it has no field {k:?}")));
                };
                if !map.contains_key(&k) {
                    let fields: Vec<&str> = map.keys().map(String::as_str).collect();
                    let within = if at.is_empty() { "the config" } else { &at };
                    return Err(bad(format!(
                        "{within} has no field {k:?}; its fields are {}",
                        fields.join(", ")
                    )));
                }
                at = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                map.get_mut(&k)
                    .unwrap_or_else(|| unreachable!("checked just above"))
            }
            Step::Index(i) => {
                let Value::Array(list) = here else {
                    return Err(bad(format!("{at} is not a list, it has no entry [{i}]")));
                };
                let n = list.len();
                if i >= n {
                    return Err(bad(format!("{at} has {n} entries, [{i}] is out of range")));
                }
                at = format!("{at}[{i}]");
                &mut list[i]
            }
        };
    }
    Ok(here)
}

/// Check every axis against `base` (each path exists, each value gives a valid config on its
/// own), so a mistake is reported before any run starts.
pub fn check(base: &ScenarioConfig, axes: &[Axis]) -> Result<(), GridError> {
    for axis in axes {
        for v in &axis.values {
            apply(base, &[(axis.path.as_str(), v)])?;
        }
    }
    Ok(())
}

/// `base` with each `(path, value)` set, rebuilt and validated.
pub fn apply(base: &ScenarioConfig, set: &[(&str, &Value)]) -> Result<ScenarioConfig, GridError> {
    let mut root = serde_json::to_value(base).map_err(|e| GridError::Path {
        path: String::new(),
        message: format!("the base config does not serialise: {e}"),
    })?;
    for (path, value) in set {
        *slot(&mut root, path)? = (*value).clone();
    }
    let value_error = |message: String| {
        let (path, value) = set.last().map_or((String::new(), String::new()), |(p, v)| {
            (p.to_string(), v.to_string())
        });
        GridError::Value {
            path,
            value,
            message,
        }
    };
    let cfg: ScenarioConfig = serde_path_to_error::deserialize(root).map_err(|e| {
        let at = e.path().to_string();
        value_error(format!("{at}: {}", e.into_inner()))
    })?;
    swarmstep_proto::validate(&cfg).map_err(|e| value_error(e.to_string()))?;
    Ok(cfg)
}

/// Every cell of the product of `axes`, as the index of each axis's value (the last axis
/// varies fastest). No axes: one cell, the base config.
pub fn cells(axes: &[Axis]) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new()];
    for axis in axes {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                (0..axis.values.len()).map(move |i| {
                    let mut c = prefix.clone();
                    c.push(i);
                    c
                })
            })
            .collect();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> ScenarioConfig {
        crate::presets::get("paper-sim1").expect("preset")
    }

    #[test]
    fn paths_reach_any_field() {
        let a = parse_axis("brain.delta_vd=1.2,1.8, 2.4").expect("axis");
        assert_eq!(
            a.values,
            vec![1.2.into(), 1.8.into(), 2.4.into()] as Vec<Value>
        );
        let c = apply(&base(), &[("brain.delta_vd", &a.values[0])]).expect("valid");
        assert_eq!(c.brain.delta_vd, 1.2);
        let c = apply(&base(), &[("robots[1].x", &Value::from(0.4))]).expect("valid");
        assert_eq!(c.robots[1].x, 0.4);
        let c = apply(&base(), &[("arena.width", &Value::from(3.5))]).expect("valid");
        assert_eq!(c.arena.width, 3.5);
        // Strings need no quotes; JSON values keep their type.
        let a = parse_axis("brain.stdp_gate=always,target_sensor").expect("axis");
        assert_eq!(a.values[0], Value::from("always"));
        let a = parse_axis(
            r#"brain.cs_weights="naive",{"explicit":{"to_visln":[1,2,3],"to_visrn":[3,2,1]}}"#,
        )
        .expect("axis");
        assert_eq!(a.values.len(), 2);
        apply(&base(), &[("brain.cs_weights", &a.values[1])]).expect("explicit weights");
    }

    #[test]
    fn bad_paths_and_values_name_the_path() {
        let e = apply(&base(), &[("brain.delta_vdd", &Value::from(1))]).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("--set brain.delta_vdd:"), "{msg}");
        assert!(
            msg.contains("no field \"delta_vdd\"") && msg.contains("delta_vd"),
            "{msg}"
        );
        let e = apply(&base(), &[("robots[7].x", &Value::from(1))]).unwrap_err();
        assert!(e.to_string().contains("robots has 2 entries, [7]"), "{e}");
        let e = apply(&base(), &[("brain.delta_vd", &Value::from("abc"))]).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--set brain.delta_vd=\"abc\": brain.delta_vd: invalid type"),
            "{e}"
        );
        let e = apply(&base(), &[("arena.width", &Value::from(-1))]).unwrap_err();
        assert!(e.to_string().contains("arena.width"), "{e}");
        assert!(parse_axis("brain.delta_vd").is_err());
        assert!(parse_axis("brain.delta_vd=").is_err());
        assert!(parse_axis("robots[x].y=1").is_err());
        let twice = ["a.b=1".to_string(), "a.b=2".to_string()];
        assert!(matches!(parse_axes(&twice), Err(GridError::Repeated(_))));
        let axes = parse_axes(&["brain.i_ina=12,25".to_string()]).expect("parses");
        let e = check(&base(), &axes).unwrap_err();
        assert!(e.to_string().contains("brain.i_ina"), "{e}");
    }

    #[test]
    fn the_grid_is_the_product() {
        let axes = parse_axes(&["a.b=1,2".to_string(), "c=x,y,z".to_string()]).expect("axes");
        let c = cells(&axes);
        assert_eq!(c.len(), 6);
        assert_eq!(c[0], vec![0, 0]);
        assert_eq!(c[1], vec![0, 1]);
        assert_eq!(c[5], vec![1, 2]);
        assert_eq!(cells(&[]), vec![Vec::<usize>::new()]);
    }
}
