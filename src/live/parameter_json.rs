//! The one conversion between config values (TOML) and the protocol's parameter values (JSON
//! with an optional `type`): a float is a number of type `float64`, an array of numbers one of
//! type `float64_array`, an integer, a boolean and a string are themselves, a table is an
//! object and any other array an array of converted values. The way back follows the `type`
//! the client gives (`float64`, `float64_array`: floats, even for integral numbers) and
//! otherwise the JSON (integral numbers are integers); `byte_array` and unset values have no
//! config value and are refused, naming the key.

use serde_json::Value;

use super::ParameterValue;

/// The protocol's type of a float.
pub const FLOAT64: &str = "float64";
/// The protocol's type of an array of floats.
pub const FLOAT64_ARRAY: &str = "float64_array";
/// The protocol's type of base64 bytes (no config key takes them).
pub const BYTE_ARRAY: &str = "byte_array";

/// `value` of config key `name` as a parameter.
pub fn parameter_of(name: &str, value: &toml::Value) -> ParameterValue {
    let type_hint = match value {
        toml::Value::Float(_) => Some(FLOAT64),
        toml::Value::Array(items)
            if !items.is_empty()
                && items
                    .iter()
                    .all(|v| matches!(v, toml::Value::Float(_) | toml::Value::Integer(_))) =>
        {
            Some(FLOAT64_ARRAY)
        }
        _ => None,
    };
    ParameterValue {
        name: name.to_owned(),
        value: json_of(value),
        type_hint: type_hint.map(str::to_owned),
    }
}

fn json_of(value: &toml::Value) -> Value {
    match value {
        toml::Value::String(s) => Value::from(s.as_str()),
        toml::Value::Integer(i) => Value::from(*i),
        // JSON has no NaN or infinity; a config never holds them (validated finite).
        toml::Value::Float(f) => {
            serde_json::Number::from_f64(*f).map_or(Value::Null, Value::Number)
        }
        toml::Value::Boolean(b) => Value::from(*b),
        toml::Value::Datetime(d) => Value::from(d.to_string()),
        toml::Value::Array(items) => Value::Array(items.iter().map(json_of).collect()),
        toml::Value::Table(t) => Value::Object(
            t.iter()
                .map(|(k, v)| (k.clone(), json_of(v)))
                .collect::<serde_json::Map<_, _>>(),
        ),
    }
}

/// The config value a client's parameter asks for, or why it is not one (the message starts
/// with the key).
pub fn config_value_of(p: &ParameterValue) -> Result<toml::Value, String> {
    let name = &p.name;
    match p.type_hint.as_deref() {
        Some(FLOAT64) => match p.value.as_f64() {
            Some(f) => Ok(toml::Value::Float(f)),
            None => Err(format!(
                "{name}: type float64 but the value {} is not a number",
                p.value
            )),
        },
        Some(FLOAT64_ARRAY) => {
            let items = p.value.as_array().ok_or_else(|| {
                format!(
                    "{name}: type float64_array but the value {} is not an array",
                    p.value
                )
            })?;
            items
                .iter()
                .map(|v| {
                    v.as_f64().map(toml::Value::Float).ok_or_else(|| {
                        format!("{name}: type float64_array but {v} is not a number")
                    })
                })
                .collect::<Result<Vec<_>, _>>()
                .map(toml::Value::Array)
        }
        Some(BYTE_ARRAY) => Err(format!("{name}: no halc parameter takes a byte_array")),
        Some(other) => Err(format!(
            "{name}: unknown parameter type {other:?} (float64, float64_array or none)"
        )),
        None => toml_of(&p.value).map_err(|why| format!("{name}: {why}")),
    }
}

fn toml_of(value: &Value) -> Result<toml::Value, String> {
    Ok(match value {
        Value::Null => {
            return Err("no value: a parameter of the running controller cannot be unset".into())
        }
        Value::Bool(b) => toml::Value::Boolean(*b),
        Value::Number(n) => match n.as_i64() {
            Some(i) => toml::Value::Integer(i),
            None => toml::Value::Float(n.as_f64().ok_or_else(|| format!("{n} is not a number"))?),
        },
        Value::String(s) => toml::Value::String(s.clone()),
        Value::Array(items) => {
            toml::Value::Array(items.iter().map(toml_of).collect::<Result<_, _>>()?)
        }
        Value::Object(map) => toml::Value::Table(
            map.iter()
                .map(|(k, v)| Ok((k.clone(), toml_of(v)?)))
                .collect::<Result<toml::Table, String>>()?,
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn param(value: Value, type_hint: Option<&str>) -> ParameterValue {
        ParameterValue {
            name: "controller.k".into(),
            value,
            type_hint: type_hint.map(str::to_owned),
        }
    }

    #[test]
    fn config_values_become_typed_parameters_and_back() {
        let k: toml::Value = toml::Value::Array(vec![3.0.into(), 3.5.into()]);
        let p = parameter_of("controller.k", &k);
        assert_eq!(
            (p.value.clone(), p.type_hint.as_deref()),
            (json!([3.0, 3.5]), Some(FLOAT64_ARRAY))
        );
        assert_eq!(config_value_of(&p).unwrap(), k);
        let beta = parameter_of("controller.beta", &toml::Value::Float(0.5));
        assert_eq!(beta.type_hint.as_deref(), Some(FLOAT64));
        let table: toml::Value = toml::from_str::<toml::Table>("a = 1\nb = \"x\"")
            .unwrap()
            .into();
        let p = parameter_of("controller.k_a", &table);
        assert_eq!(
            (p.value.clone(), p.type_hint.clone()),
            (json!({"a": 1, "b": "x"}), None)
        );
        assert_eq!(config_value_of(&p).unwrap(), table);
    }

    #[test]
    fn types_given_by_the_client_are_followed_and_bad_ones_name_the_key() {
        assert_eq!(
            config_value_of(&param(json!([3, 4]), Some(FLOAT64_ARRAY))).unwrap(),
            toml::Value::Array(vec![3.0.into(), 4.0.into()])
        );
        assert_eq!(
            config_value_of(&param(json!(3), Some(FLOAT64))).unwrap(),
            toml::Value::Float(3.0)
        );
        assert_eq!(
            config_value_of(&param(json!(3), None)).unwrap(),
            toml::Value::Integer(3)
        );
        for (value, hint, says) in [
            (json!("x"), Some(FLOAT64), "not a number"),
            (json!([1, "x"]), Some(FLOAT64_ARRAY), "not a number"),
            (json!(1), Some(FLOAT64_ARRAY), "not an array"),
            (json!("QUJD"), Some(BYTE_ARRAY), "byte_array"),
            (json!(1), Some("int8"), "unknown parameter type"),
            (Value::Null, None, "cannot be unset"),
            (json!([null]), None, "cannot be unset"),
        ] {
            let e = config_value_of(&param(value, hint)).unwrap_err();
            assert!(e.starts_with("controller.k: ") && e.contains(says), "{e}");
        }
    }
}
