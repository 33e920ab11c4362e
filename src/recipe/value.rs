//! TOML values that remember where they were written: every value and every key carries a
//! [`Span`], so an error found after composition and interpolation still points at the text.

use super::sources::Span;
use std::collections::BTreeMap;

/// A TOML value. Tables are ordered by key, so iteration order never depends on the file.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    String(String),
    Integer(i64),
    Float(f64),
    Boolean(bool),
    /// A TOML date-time, kept as its RFC 3339 text.
    Datetime(String),
    Array(Vec<Item>),
    Table(Table),
}

/// A value and the span of its text.
#[derive(Clone, Debug, PartialEq)]
pub struct Item {
    pub value: Value,
    pub span: Span,
}

/// A key's span and its value.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub key_span: Span,
    pub item: Item,
}

/// A TOML table.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Table {
    pub entries: BTreeMap<String, Entry>,
}

impl Value {
    /// The TOML type name, for messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::String(_) => "string",
            Value::Integer(_) => "integer",
            Value::Float(_) => "float",
            Value::Boolean(_) => "boolean",
            Value::Datetime(_) => "datetime",
            Value::Array(_) => "array",
            Value::Table(_) => "table",
        }
    }

    /// The table, if this is one.
    pub fn as_table(&self) -> Option<&Table> {
        match self {
            Value::Table(table) => Some(table),
            _ => None,
        }
    }
}

impl Table {
    pub fn get(&self, key: &str) -> Option<&Entry> {
        self.entries.get(key)
    }

    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.entries.keys().map(String::as_str)
    }

    /// The entry at a dotted path (`a.b.c`), through nested tables.
    pub fn get_path(&self, path: &[String]) -> Option<&Entry> {
        let (first, rest) = path.split_first()?;
        let entry = self.entries.get(first)?;
        if rest.is_empty() {
            return Some(entry);
        }
        match &entry.item.value {
            Value::Table(table) => table.get_path(rest),
            _ => None,
        }
    }
}

/// Why a value cannot become JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct JsonError {
    pub span: Span,
    pub message: String,
}

impl Item {
    /// The value as JSON (the canonical form node parameters are hashed in). Non-finite floats
    /// have no JSON form and are refused: a parameter of NaN is never meaningful.
    pub fn to_json(&self) -> Result<serde_json::Value, JsonError> {
        Ok(match &self.value {
            Value::String(s) | Value::Datetime(s) => serde_json::Value::String(s.clone()),
            Value::Integer(i) => serde_json::Value::from(*i),
            Value::Float(x) => match serde_json::Number::from_f64(*x) {
                Some(n) => serde_json::Value::Number(n),
                None => {
                    return Err(JsonError {
                        span: self.span,
                        message: format!("the float `{x}` is not a finite number"),
                    });
                }
            },
            Value::Boolean(b) => serde_json::Value::Bool(*b),
            Value::Array(items) => {
                serde_json::Value::Array(items.iter().map(Item::to_json).collect::<Result<_, _>>()?)
            }
            Value::Table(table) => serde_json::Value::Object(table.to_json()?),
        })
    }

    /// The value from JSON, every part given `span` (for values produced by the tool itself).
    pub fn from_json(value: &serde_json::Value, span: Span) -> Item {
        let value = match value {
            serde_json::Value::Null => Value::String(String::new()),
            serde_json::Value::Bool(b) => Value::Boolean(*b),
            serde_json::Value::Number(n) => match n.as_i64() {
                Some(i) => Value::Integer(i),
                None => Value::Float(n.as_f64().unwrap_or(0.0)),
            },
            serde_json::Value::String(s) => Value::String(s.clone()),
            serde_json::Value::Array(items) => Value::Array(
                items
                    .iter()
                    .map(|item| Item::from_json(item, span))
                    .collect(),
            ),
            serde_json::Value::Object(map) => Value::Table(Table {
                entries: map
                    .iter()
                    .map(|(k, v)| {
                        (
                            k.clone(),
                            Entry {
                                key_span: span,
                                item: Item::from_json(v, span),
                            },
                        )
                    })
                    .collect(),
            }),
        };
        Item { value, span }
    }

    /// The span of the value at a serde path such as `row[2].set.n_real` inside this item,
    /// falling back to the deepest ancestor found (used to place serde's errors).
    pub fn span_at(&self, path: &[PathStep]) -> Span {
        let Some((first, rest)) = path.split_first() else {
            return self.span;
        };
        match (&self.value, first) {
            (Value::Table(table), PathStep::Key(key)) => match table.get(key) {
                Some(entry) if rest.is_empty() => entry.item.span,
                Some(entry) => entry.item.span_at(rest),
                None => self.span,
            },
            (Value::Array(items), PathStep::Index(i)) => match items.get(*i) {
                Some(item) => item.span_at(rest),
                None => self.span,
            },
            _ => self.span,
        }
    }
}

/// One step of a path into a value.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PathStep {
    Key(String),
    Index(usize),
}

/// The steps of a `serde_path_to_error` path.
pub fn path_steps(path: &serde_path_to_error::Path) -> Vec<PathStep> {
    use serde_path_to_error::Segment;
    path.iter()
        .filter_map(|segment| match segment {
            Segment::Seq { index } => Some(PathStep::Index(*index)),
            Segment::Map { key } => Some(PathStep::Key(key.clone())),
            Segment::Enum { variant } => Some(PathStep::Key(variant.clone())),
            Segment::Unknown => None,
        })
        .collect()
}

impl Table {
    /// The table as a JSON object (keys sorted).
    pub fn to_json(&self) -> Result<serde_json::Map<String, serde_json::Value>, JsonError> {
        self.entries
            .iter()
            .map(|(k, entry)| Ok((k.clone(), entry.item.to_json()?)))
            .collect()
    }
}
