//! Canonical JSON: object keys sorted, no whitespace, numbers as serde_json writes them
//! (shortest round-trip form). Keys and digests are computed over this text, so the same
//! parameters always hash the same, whatever order or layout they were written in.

use serde_json::Value;

/// The canonical text of a JSON value.
pub fn canonical_json(value: &Value) -> String {
    let mut out = Vec::new();
    write(value, &mut out);
    String::from_utf8(out).expect("canonical JSON is UTF-8")
}

/// Appends `text` as a JSON string literal (serde_json's escaping).
pub fn write_str(text: &str, out: &mut Vec<u8>) {
    serde_json::to_writer(&mut *out, text).expect("writing to a Vec cannot fail");
}

/// Appends the canonical text of `value`.
pub fn write(value: &Value, out: &mut Vec<u8>) {
    match value {
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            out.push(b'{');
            for (i, key) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(b',');
                }
                write_str(key, out);
                out.push(b':');
                write(&map[key], out);
            }
            out.push(b'}');
        }
        Value::Array(items) => {
            out.push(b'[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push(b',');
                }
                write(item, out);
            }
            out.push(b']');
        }
        scalar => serde_json::to_writer(&mut *out, scalar).expect("writing to a Vec cannot fail"),
    }
}

/// Canonical JSON, pretty-printed with sorted keys, for artifacts people read.
pub fn canonical_pretty(value: &Value) -> String {
    let sorted = sort_keys(value);
    let mut text = serde_json::to_string_pretty(&sorted).expect("JSON values serialize");
    text.push('\n');
    text
}

fn sort_keys(value: &Value) -> Value {
    match value {
        Value::Object(map) => {
            let mut entries: Vec<(&String, &Value)> = map.iter().collect();
            entries.sort_by(|a, b| a.0.cmp(b.0));
            let mut sorted = serde_json::Map::new();
            for (k, v) in entries {
                sorted.insert(k.clone(), sort_keys(v));
            }
            Value::Object(sorted)
        }
        Value::Array(items) => Value::Array(items.iter().map(sort_keys).collect()),
        other => other.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_order_does_not_matter() {
        let a: Value = serde_json::from_str(r#"{"b": [1, {"y": 2, "x": 1.5}], "a": "s"}"#).unwrap();
        let b: Value = serde_json::from_str(r#"{"a":"s","b":[1,{"x":1.5,"y":2}]}"#).unwrap();
        assert_eq!(canonical_json(&a), canonical_json(&b));
        assert_eq!(canonical_json(&a), r#"{"a":"s","b":[1,{"x":1.5,"y":2}]}"#);
    }

    #[test]
    fn scalars_and_keys_are_written_as_serde_json_writes_them() {
        let text = r#"{"é\"\n\u0001": [0.1, -0.0, 1e-7, 1e300, 18446744073709551615, -9223372036854775808, null, true, false, "\t\u2028"]}"#;
        let value: Value = serde_json::from_str(text).unwrap();
        let Value::Object(map) = &value else {
            unreachable!()
        };
        let (key, items) = map.iter().next().unwrap();
        let expected = format!(
            "{{{}:[{}]}}",
            Value::String(key.clone()),
            items
                .as_array()
                .unwrap()
                .iter()
                .map(Value::to_string)
                .collect::<Vec<_>>()
                .join(",")
        );
        assert_eq!(canonical_json(&value), expected);
    }
}
